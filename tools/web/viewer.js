// mocodec view: the page. Loads the scene from the server, plays every figure on one clock, and
// draws the stage, the timeline with the strip of key poses, and the error chart.
//
// Figures are pose sources (sources.js documents the interface); this file only asks them for
// poseAt(t), so a streamed motion plays here the same way as a decoded file.
//
// For tests and scripts: window.viewer has play(), pause(), seek(t), setCompare(mode) and
// state() -> {ready, playing, time, frame, framesDrawn, pending, loaded, errors}.

import { FileSource, fetchJSON } from "./sources.js";
import { Camera, COLOURS, clear, drawFigures, drawGrid, headOf, project } from "./stage.js";
import { LEFT, RIGHT, drawErrors, drawTimeline, tOf, timelineLayout } from "./charts.js";

const $ = (id) => document.getElementById(id);
const ORDER = { decoded: 0, source: 1, engine: 2, stream: 2 };  // left to right: the source flanked, as the paper showed it

const app = {
  scene: null, groups: [], sources: new Map(), pending: new Set(), failed: [],
  compare: "decode", group: 0, time: 0, playing: false, speed: 1, follow: true,
  camera: new Camera(), framesDrawn: 0, dirty: true, ready: false, last: null,
};

function visible(g) {
  return g.figures.filter((f) => f.kind === "source" || app.compare === "both"
    || (app.compare === "decode" ? f.kind === "decoded" : f.kind === "engine"))
    .sort((a, b) => ORDER[a.kind] - ORDER[b.kind]);
}

function colourOf(f, g) {
  if (f.kind === "decoded") return COLOURS.decoded[g.figures.filter((x) => x.kind === "decoded").indexOf(f) % COLOURS.decoded.length];
  return COLOURS[f.kind] || COLOURS.stream;
}

// One clock for every group; each group loops over its own frames (clips of different lengths
// play side by side), and the timeline shows the selected group's.
function duration(g = app.groups[app.group]) { return Math.max((g.frame_count - 1) / g.fps, 1e-6); }
function timeOf(g) { return Math.min(app.time % (g.frame_count / g.fps), duration(g)); }

// -- loading ---------------------------------------------------------------------------------------

// How a figure of the scene becomes a pose source, by its "source" field: another kind of source
// (a stream from `mocodec serve`) is one more entry here returning an object of the interface
// sources.js describes.
export const SOURCES = {
  file: async (f, g) => new FileSource(f, await fetchJSON(`api/figure/${f.id}.json`), g),
};

async function load(f, g) {
  if (app.sources.has(f.id) || app.pending.has(f.id)) return;
  app.pending.add(f.id);
  status();
  try {
    const make = SOURCES[f.source || "file"];
    if (!make) throw new Error(`no pose source of kind ${f.source}`);
    app.sources.set(f.id, await make(f, g));
  } catch (e) {
    app.failed.push(`${f.label}: ${e.message}`);
    console.error(`mocodec view: ${f.label}: ${e.message}`);
  } finally {
    app.pending.delete(f.id);
    status();
    legend();
    app.dirty = true;
  }
}

function loadVisible() {
  return Promise.all(app.groups.flatMap((g) => visible(g).map((f) => load(f, g))));
}

function status() {
  const s = $("status");
  const waiting = [...app.pending].map((id) => app.groups.flatMap((g) => g.figures).find((f) => f.id === id));
  if (app.failed.length) { s.textContent = app.failed.join("; "); s.className = "error"; return; }
  s.className = "";
  s.textContent = waiting.some((f) => f.kind === "engine") ? "finding glTF engine keys (a few seconds on a long clip)…"
    : waiting.length ? "loading…" : "";
}

function legend() {
  const ul = $("legend");
  ul.textContent = "";
  for (const g of [app.groups[app.group]]) {
    for (const f of visible(g)) {
      const src = app.sources.get(f.id);
      const li = document.createElement("li");
      const dot = document.createElement("span");
      dot.className = "dot";
      dot.style.background = colourOf(f, g);
      const b = document.createElement("b");
      b.textContent = f.label;
      const small = document.createElement("small");
      let text = src ? src.detail : f.detail;
      if (src && src.errors) text += ` · worst ${fmt(src.maxShell)} mm shell, ${fmt(src.maxPosition)} mm position`;
      small.textContent = text;
      li.append(dot, b, small);
      ul.append(li);
    }
  }
}

function fmt(v) { return v >= 1 ? v.toFixed(2) : v.toPrecision(3); }

// -- the stage -------------------------------------------------------------------------------------

// each visible figure's place: groups one after another along the first group's side axis, each
// turned about its centre so that it travels the way the first group does, the figures of a group
// side by side across that direction; all centred on 0
function placements() {
  const side0 = app.groups[0].side, gap = 0.4;
  const yaw0 = Math.atan2(app.groups[0].travel[0], app.groups[0].travel[1]);
  const widths = app.groups.map((g) => visible(g).length * g.spacing);
  const total = widths.reduce((a, b) => a + b, 0) + gap * (app.groups.length - 1);
  const out = [];
  let start = -total / 2;
  app.groups.forEach((g, gi) => {
    const figs = visible(g);
    const mid = start + widths[gi] / 2;
    const turn = yaw0 - Math.atan2(g.travel[0], g.travel[1]);
    figs.forEach((f, i) => {
      const s = mid + (i - (figs.length - 1) / 2) * g.spacing;
      out.push({ f, g, colour: colourOf(f, g), cos: Math.cos(turn), sin: Math.sin(turn), at: [side0[0] * s, -g.ground_y, side0[1] * s] });
    });
    start += widths[gi] + gap;
  });
  return out;
}

// a pose where its placement puts it (a new array)
function placed(p, pose) {
  const out = new Float32Array(pose.length);
  const [cx, cz] = p.g.centre;
  for (let i = 0; i < pose.length; i += 3) {
    const x = pose[i] - cx, z = pose[i + 2] - cz;
    out[i] = x * p.cos + z * p.sin + p.at[0];
    out[i + 1] = pose[i + 1] + p.at[1];
    out[i + 2] = -x * p.sin + z * p.cos + p.at[2];
  }
  return out;
}

// the camera that shows every figure: from the side the figures walk towards, turned a little
// (less for a long row, whose near end would grow; `turn` false keeps the user's angles), as near
// as keeps each figure's box (its spacing wide, a little deep, its height tall) inside the stage
// right of the legend
function fit(turn = true) {
  const places = placements();
  const g = app.groups[0];
  const height = Math.max(...app.groups.map((x) => x.height));
  const canvas = $("stage");
  const w = Math.max(1, canvas.clientWidth), h = Math.max(1, canvas.clientHeight);
  const c = app.camera;
  if (turn) {
    c.yaw = Math.atan2(g.travel[0], g.travel[1]) + 0.5 * Math.min(1, 3 / places.length);
    c.pitch = 0.3;
  }
  c.target = [0, height * 0.48, 0];
  const [sx, sz] = g.side, [tx, tz] = g.travel;
  const corners = places.flatMap((p) => [-1, 1].flatMap((a) => [-1, 1].flatMap((b) => [0, p.g.height + 0.2].map((y) => [
    p.at[0] + a * (p.g.spacing / 2) * sx + b * 0.3 * tx, y, p.at[2] + a * (p.g.spacing / 2) * sz + b * 0.3 * tz]))));
  // the figures go right of the legend (the lens shifted to the middle of what is left)
  const m = 0.04 * Math.min(w, h);
  const box = canvas.getBoundingClientRect(), lg = $("legend").getBoundingClientRect();
  const left = Math.min(0.4 * w, Math.max(m, lg.right - box.left + m / 2));
  c.shift = (left + w - m) / 2 - w / 2;
  const inside = () => {
    const cam = c.frame(w, h);
    return corners.every((q) => { const s = project(cam, q); return s && s[0] >= left && s[0] <= w - m && s[1] >= m && s[1] <= h - m; });
  };
  // the nearest distance at which every corner is inside (bisection), then the lens shifted to
  // centre what is drawn (a turned row is larger at its near end), twice
  for (let round = 0; round < 3; round++) {
    let near = 0.5, far = 200;
    for (let i = 0; i < 40; i++) {
      c.distance = (near + far) / 2;
      if (inside()) far = c.distance; else near = c.distance;
    }
    c.distance = far;
    if (round === 2) break;
    const xs = corners.map((q) => project(c.frame(w, h), q)[0]);
    c.shift += (left + w - m) / 2 - (Math.min(...xs) + Math.max(...xs)) / 2;
  }
}

function drawStage() {
  const canvas = $("stage");
  const ctx = canvas.getContext("2d");
  const w = canvas.clientWidth, h = canvas.clientHeight;
  clear(ctx, w, h);
  const c = app.camera;
  const figures = [];
  const labels = [];
  const posed = [];
  for (const p of placements()) {
    const src = app.sources.get(p.f.id);
    const raw = src ? src.poseAt(timeOf(p.g)) : null;
    if (raw) posed.push({ p, pose: placed(p, raw) });
    else {
      labels.push({ at: [p.at[0], 1.0, p.at[2]], colour: p.colour,
                    text: app.pending.has(p.f.id) ? `${p.f.label}: computing…` : `${p.f.label}: not available` });
    }
  }
  // following: the camera follows the first group; the other groups keep abreast of it (each
  // moved along the direction of travel by what puts its source level with the first group's)
  const anchor = (g) => {
    const q = posed.find((x) => x.p.g === g && x.p.f.kind === "source") || posed.find((x) => x.p.g === g);
    return q ? [q.pose[3 * g.anchor], q.pose[3 * g.anchor + 2]] : null;
  };
  const lead = app.groups.map(anchor).find((a) => a);
  const t0 = app.groups[0].travel;
  const shift = new Map(app.groups.map((g) => {
    const a = anchor(g);
    const d = app.follow && a && lead ? (lead[0] - a[0]) * t0[0] + (lead[1] - a[1]) * t0[1] : 0;
    return [g, [d * t0[0], d * t0[1]]];
  }));
  for (const { p, pose } of posed) {
    const [dx, dz] = shift.get(p.g);
    let top = -Infinity;
    for (let i = 0; i < pose.length; i += 3) { pose[i] += dx; pose[i + 2] += dz; top = Math.max(top, pose[i + 1]); }
    const a = 3 * p.g.anchor;
    labels.push({ at: [pose[a], top + 0.16, pose[a + 2]], text: p.f.label.replace(/^source: .*/, "source"), colour: p.colour });
    figures.push({ pose, parents: p.g.bones, colour: p.colour, head: p.g.head, offset: [0, 0, 0], anchor: p.g.anchor });
  }
  // the camera's target: the middle of the figures' anchors
  let sx = 0, sz = 0;
  for (const { p, pose } of posed) { sx += pose[3 * p.g.anchor]; sz += pose[3 * p.g.anchor + 2]; }
  const height = Math.max(...app.groups.map((g) => g.height));
  if (app.follow && posed.length) c.target = [sx / posed.length, height * 0.48, sz / posed.length];
  const cam = c.frame(w, h);
  drawGrid(ctx, cam, c.target, Math.min(6, Math.max(2, c.distance * 0.8)));
  drawFigures(ctx, cam, figures);
  ctx.font = "600 13px system-ui, -apple-system, 'Segoe UI', 'DejaVu Sans', sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "bottom";
  ctx.lineJoin = "round";
  for (const l of labels) {
    const s = project(cam, l.at);
    if (!s) continue;
    ctx.lineWidth = 4;
    ctx.strokeStyle = "rgba(246,247,249,0.9)";
    ctx.strokeText(l.text, s[0], s[1]);
    ctx.fillStyle = l.colour;
    ctx.fillText(l.text, s[0], s[1]);
  }
  ctx.textAlign = "left";
}

// a key pose in a strip cell: the group's source (or its decoded motion) at `frame`
function drawPose(ctx, frame, cell) {
  const g = app.groups[app.group];
  const ref = g.figures.find((f) => f.kind === "source") || g.figures.find((f) => f.kind === "decoded");
  const src = ref && app.sources.get(ref.id);
  if (!src) return;
  const pose = src.poseAt(frame / g.fps);
  const c = new Camera();
  c.yaw = app.camera.yaw;
  c.pitch = Math.min(app.camera.pitch, 0.5);
  c.fov = app.camera.fov;
  c.target = [pose[3 * g.anchor], g.height * 0.47, pose[3 * g.anchor + 2]];
  c.distance = (g.height * 0.6) / Math.tan(c.fov / 2) / Math.min(1, cell.w / cell.h);
  ctx.save();
  ctx.translate(cell.x, cell.y);
  const cam = c.frame(cell.w, cell.h);
  drawFigures(ctx, cam, [{ pose, parents: g.bones, colour: COLOURS.source, head: g.head, offset: [0, -g.ground_y, 0], anchor: g.anchor }],
    { scale: 1.25 });
  ctx.restore();
}

// -- the timeline and the error chart --------------------------------------------------------------

function compared(g) {
  return visible(g).filter((f) => f.kind !== "source").map((f) => ({ f, src: app.sources.get(f.id), colour: colourOf(f, g) }))
    .filter((x) => x.src);
}

function timelineModel() {
  const g = app.groups[app.group];
  const rows = compared(g).map(({ f, src, colour }) => {
    const n = src.keys ? src.keys.length : 0;
    const label = src.keyCounts ? `glTF keys (${src.trackCount} tracks)` : `mocodec keys (${n} of ${g.frame_count})`;
    return { label, colour, keys: src.keys, keyCounts: src.keyCounts };
  });
  return { duration: duration(), fps: g.fps, frameCount: g.frame_count, time: timeOf(g), strip: g.strip, rows, drawPose };
}

// each chart's static layer is drawn once into an offscreen canvas, until what it shows changes
const layers = new Map();

function layered(id, key, drawLayer) {
  const canvas = $(id);
  const w = canvas.clientWidth, h = canvas.clientHeight;
  const dpr = window.devicePixelRatio || 1;
  let cache = layers.get(id);
  if (!cache || cache.key !== key) {
    const off = cache ? cache.canvas : document.createElement("canvas");
    off.width = canvas.width;
    off.height = canvas.height;
    const octx = off.getContext("2d");
    octx.setTransform(dpr, 0, 0, dpr, 0, 0);
    octx.fillStyle = "#ffffff";
    octx.fillRect(0, 0, w, h);
    drawLayer(octx, w, h, "static");
    cache = { key, canvas: off };
    layers.set(id, cache);
  }
  const ctx = canvas.getContext("2d");
  ctx.drawImage(cache.canvas, 0, 0, w, h);
  drawLayer(ctx, w, h, "dynamic");
}

function drawCharts() {
  const g = app.groups[app.group];
  const shown = compared(g);
  const key = JSON.stringify([app.group, $("stage").width, $("timeline").width, $("timeline").height, $("errors").height,
    shown.map((x) => x.f.id), app.sources.size, app.camera.yaw.toFixed(2), Math.min(app.camera.pitch, 0.5).toFixed(2)]);
  const tm = timelineModel();
  layered("timeline", key, (ctx, w, h, layer) => drawTimeline(ctx, w, h, tm, layer));
  const em = {
    duration: duration(), fps: g.fps, time: timeOf(g), bound: g.bound_mm, names: g.names,
    series: shown.filter((x) => x.src.errors).map(({ f, src, colour }) => ({ label: f.label, kind: f.kind, colour, errors: src.errors })),
  };
  layered("errors", key, (ctx, w, h, layer) => drawErrors(ctx, w, h, em, layer));
}

function ctxOf(id) { return $(id).getContext("2d"); }
function sizeOf(id) { return [$(id).clientWidth, $(id).clientHeight]; }

// -- the clock -------------------------------------------------------------------------------------

function frameOf(g) { return Math.min(Math.round(timeOf(g) * g.fps), g.frame_count - 1); }

function clock() {
  const g = app.groups[app.group];
  $("clock").textContent = `${timeOf(g).toFixed(3)} s · frame ${frameOf(g)} of ${g.frame_count} (${g.fps} Hz)`;
  $("play").textContent = app.playing ? "❚❚" : "▶";
}

function draw() {
  drawStage();
  drawCharts();
  clock();
  app.framesDrawn++;
  app.dirty = false;
}

function tick(now) {
  if (app.playing) {
    if (app.last !== null) {
      app.time += ((now - app.last) / 1000) * app.speed;
    }
    app.last = now;
    app.dirty = true;
  }
  if (app.dirty) draw();
  requestAnimationFrame(tick);
}

function play() { app.playing = true; app.last = null; app.dirty = true; }
function pause() { app.playing = false; app.dirty = true; }
function seek(t) { app.time = Math.min(Math.max(t, 0), duration()); app.dirty = true; }
function step(n) { const g = app.groups[app.group]; pause(); seek((frameOf(g) + n) / g.fps); }

async function setCompare(mode) {
  app.compare = mode;
  $("compare").value = mode;
  legend();
  fit(false);  // more or fewer figures: the same angles, the distance that shows them
  app.dirty = true;
  await loadVisible();
  legend();
  fit(false);
}

// -- input -----------------------------------------------------------------------------------------

function sizeCanvases() {
  const dpr = window.devicePixelRatio || 1;
  for (const id of ["stage", "timeline", "errors"]) {
    const c = $(id);
    const w = Math.round(c.clientWidth * dpr), h = Math.round(c.clientHeight * dpr);
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    c.getContext("2d").setTransform(dpr, 0, 0, dpr, 0, 0);
  }
  app.dirty = true;
}

function scrubber(id, cellsOf) {
  const canvas = $(id);
  let wasPlaying = false, dragging = false;
  const at = (e) => {
    const r = canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top];
  };
  canvas.addEventListener("pointerdown", (e) => {
    const [x, y] = at(e);
    const cell = cellsOf && cellsOf().find((c) => x >= c.x && x <= c.x + c.w && y >= c.y && y <= c.y + c.h);
    if (cell) { pause(); seek(cell.frame / app.groups[app.group].fps); return; }
    if (x < LEFT - 4) return;
    dragging = true;
    wasPlaying = app.playing;
    app.playing = false;
    canvas.setPointerCapture(e.pointerId);
    seek(tOf(x, duration(), canvas.clientWidth));
  });
  canvas.addEventListener("pointermove", (e) => { if (dragging) seek(tOf(at(e)[0], duration(), canvas.clientWidth)); });
  const end = () => { if (dragging) { dragging = false; if (wasPlaying) play(); } };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
}

function orbit() {
  const canvas = $("stage");
  let last = null;
  canvas.addEventListener("pointerdown", (e) => { last = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointermove", (e) => {
    if (!last) return;
    const c = app.camera;
    c.yaw -= (e.clientX - last[0]) * 0.008;
    c.pitch = Math.min(1.45, Math.max(-0.1, c.pitch + (e.clientY - last[1]) * 0.006));
    last = [e.clientX, e.clientY];
    app.dirty = true;
  });
  const end = () => { last = null; };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    app.camera.distance = Math.min(200, Math.max(0.3, app.camera.distance * Math.exp(e.deltaY * 0.001)));
    app.dirty = true;
  }, { passive: false });
  canvas.addEventListener("dblclick", () => { fit(); app.dirty = true; });
}

function controls() {
  $("play").addEventListener("click", () => (app.playing ? pause() : play()));
  $("back").addEventListener("click", () => step(-1));
  $("next").addEventListener("click", () => step(1));
  $("speed").addEventListener("change", (e) => { app.speed = Number(e.target.value); });
  $("compare").addEventListener("change", (e) => setCompare(e.target.value));
  $("follow").addEventListener("change", (e) => { app.follow = e.target.checked; app.dirty = true; });
  $("group").addEventListener("change", (e) => { app.group = Number(e.target.value); legend(); app.dirty = true; });
  window.addEventListener("keydown", (e) => {
    if (e.target.tagName === "SELECT" || e.target.tagName === "INPUT") return;
    if (e.key === " ") { e.preventDefault(); app.playing ? pause() : play(); }
    else if (e.key === "ArrowLeft") step(-1);
    else if (e.key === "ArrowRight") step(1);
    else if (e.key === "Home") seek(0);
  });
  new ResizeObserver(sizeCanvases).observe(document.body);
  orbit();
  scrubber("timeline", () => timelineLayout(timelineModel(), ...sizeOf("timeline")).cells);
  scrubber("errors", null);
}

async function main() {
  app.scene = await fetchJSON("api/scene.json");
  // bones to draw: every link but the loose ones (see the server's _layout)
  app.groups = app.scene.groups.map((g) => ({ ...g, head: headOf(g), bones: g.parents.map((p, i) => (g.loose.includes(i) ? -1 : p)) }));
  app.compare = app.scene.compare;
  $("compare").value = app.compare;
  $("title").textContent = app.groups.map((g) => g.title).join(" · ");
  document.title = `mocodec view: ${app.groups.map((g) => g.title).join(", ")}`;
  const notes = app.groups.flatMap((g) => g.notes);
  if (notes.length) { $("notes").textContent = notes.join(" "); $("notes").hidden = false; }
  if (app.groups.length > 1) {
    $("group-box").hidden = false;
    app.groups.forEach((g, i) => $("group").append(new Option(g.title, String(i))));
  }
  controls();
  sizeCanvases();
  legend();
  fit();
  await loadVisible();
  fit();  // again with the legend's final size
  app.dirty = true;
  app.ready = true;
  requestAnimationFrame(tick);
}

window.viewer = {
  play, pause, seek, setCompare,
  // the n-th pose of the strip: its frame and its box on the timeline canvas (CSS pixels)
  stripCell: (n) => timelineLayout(timelineModel(), ...sizeOf("timeline")).cells[n],
  state: () => ({
    ready: app.ready, playing: app.playing, time: app.groups.length ? timeOf(app.groups[app.group]) : 0, frame: app.groups.length ? frameOf(app.groups[app.group]) : 0,
    framesDrawn: app.framesDrawn, pending: app.pending.size, loaded: [...app.sources.keys()], errors: app.failed,
    compare: app.compare, speed: app.speed,
    camera: { yaw: app.camera.yaw, pitch: app.camera.pitch, distance: app.camera.distance },
  }),
  // the charts' time axis: x = left + t / duration * (width - left - right), CSS pixels
  axis: () => ({ left: LEFT, right: RIGHT, duration: duration() }),
};

main().catch((e) => {
  $("status").textContent = `the page could not start: ${e.message}`;
  $("status").className = "error";
  console.error(`mocodec view: ${e.stack || e}`);
});
