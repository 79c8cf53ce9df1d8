// The timeline (time axis, keyframe marks, key rows, the strip of key poses) and the per-frame
// error chart under it, on 2D canvases that share one time axis: x(t) = LEFT + t / duration * width.

export const LEFT = 168, RIGHT = 18;
const INK = "#1e293b", MUTED = "#64748b", RULE = "#cbd5e1", BOUND = "#dc2626", HEAD = "#0f172a";
const FONT = "12px system-ui, -apple-system, 'Segoe UI', 'DejaVu Sans', sans-serif";
const SMALL = "11px system-ui, -apple-system, 'Segoe UI', 'DejaVu Sans', sans-serif";

export function xOf(t, duration, w) { return LEFT + (duration > 0 ? t / duration : 0) * (w - LEFT - RIGHT); }
export function tOf(x, duration, w) { return Math.min(Math.max((x - LEFT) / (w - LEFT - RIGHT), 0), 1) * duration; }

function niceStep(span, target) {
  const raw = span / Math.max(1, target);
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function fmtMM(v) {
  if (v === 0) return "0";
  const a = Math.abs(v);
  return a >= 10 ? v.toFixed(0) : a >= 1 ? v.toFixed(1) : a >= 0.1 ? v.toFixed(2) : a >= 0.01 ? v.toFixed(3) : v.toPrecision(2);
}

function playhead(ctx, x, y0, y1) {
  ctx.strokeStyle = HEAD;
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  ctx.moveTo(x + 0.5, y0);
  ctx.lineTo(x + 0.5, y1);
  ctx.stroke();
}

// Layout of the timeline canvas: rows of marks, then the strip of key poses.
export function timelineLayout(m, w, h) {
  const axis = 20, keyRow = 16, row = 13, link = 16;
  const rowsTop = axis + keyRow;
  const stripTop = rowsTop + m.rows.length * row + link;
  const n = m.strip.length;
  const span = w - LEFT - RIGHT;
  const gap = 8;
  const cw = n ? Math.min(150, (span - gap * (n - 1)) / n) : 0;
  const total = n * cw + Math.max(0, n - 1) * gap;
  const x0 = LEFT + (span - total) / 2;
  const cells = m.strip.map((k, i) => ({ frame: k, x: x0 + i * (cw + gap), y: stripTop, w: cw, h: h - stripTop - 4 }));
  return { axis, keyRow, rowsTop, row, stripTop, cells };
}

// The charts draw in two layers: "static" (cached by the page until what it shows changes) and
// "dynamic" (drawn over it on every frame: the playhead and what depends on it).

// m: {duration, fps, frameCount, time, strip: [frame], rows: [{label, colour, keys, keyCounts}], drawPose(ctx, frame, cell)}
export function drawTimeline(ctx, w, h, m, layer) {
  const L = timelineLayout(m, w, h);
  if (layer === "dynamic") return timelineNow(ctx, L, w, m);
  ctx.font = SMALL;
  ctx.textBaseline = "middle";
  // time axis
  const step = niceStep(m.duration, Math.max(2, Math.floor((w - LEFT - RIGHT) / 90)));
  ctx.strokeStyle = RULE;
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(LEFT, L.axis - 0.5);
  ctx.lineTo(w - RIGHT, L.axis - 0.5);
  ctx.stroke();
  ctx.fillStyle = MUTED;
  ctx.textAlign = "center";
  for (let t = 0; t <= m.duration + 1e-9; t += step) {
    const x = xOf(t, m.duration, w);
    ctx.fillRect(Math.round(x), L.axis - 5, 1, 5);
    ctx.fillText(`${+t.toFixed(3)} s`, x, 8);
  }
  ctx.textAlign = "left";
  ctx.fillStyle = INK;
  ctx.font = FONT;
  ctx.fillText("timeline", 8, 8);
  ctx.font = SMALL;
  // the strip's keyframes: diamonds, linked to their poses below
  const ky = L.axis + L.keyRow / 2;
  ctx.fillStyle = MUTED;
  ctx.fillText(m.strip.length ? `keyframes (${m.strip.length})` : "", 8, ky);
  const fh = L.stripTop - L.row / 2;
  for (const cell of L.cells) {
    const x = xOf(cell.frame / m.fps, m.duration, w);
    ctx.strokeStyle = RULE;
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(x, ky);
    ctx.lineTo(x, fh);
    ctx.lineTo(cell.x + cell.w / 2, cell.y);
    ctx.stroke();
  }
  for (const cell of L.cells) {
    const x = xOf(cell.frame / m.fps, m.duration, w);
    ctx.fillStyle = INK;
    ctx.beginPath();
    ctx.moveTo(x, ky - 5); ctx.lineTo(x + 5, ky); ctx.lineTo(x, ky + 5); ctx.lineTo(x - 5, ky);
    ctx.closePath();
    ctx.fill();
  }
  // one row per compared motion: its keys (ticks), or its tracks' key density
  const px = (w - LEFT - RIGHT) / Math.max(1, m.frameCount - 1);
  m.rows.forEach((r, i) => {
    const y = L.rowsTop + i * L.row;
    ctx.fillStyle = r.colour;
    ctx.fillText(r.label, 8, y + L.row / 2);
    ctx.fillStyle = "#eef2f6";
    ctx.fillRect(LEFT, y + 2, w - LEFT - RIGHT, L.row - 4);
    if (r.keyCounts) {
      const most = Math.max(1, ...r.keyCounts);
      for (let k = 0; k < r.keyCounts.length; k++) {
        const c = r.keyCounts[k];
        if (!c) continue;
        const hh = (L.row - 4) * Math.max(0.15, c / most);
        ctx.fillStyle = r.colour;
        ctx.fillRect(xOf(k / m.fps, m.duration, w) - Math.max(0.5, px / 2), y + L.row - 2 - hh, Math.max(1, px), hh);
      }
    } else if (r.keys) {
      ctx.fillStyle = r.colour;
      for (const k of r.keys) ctx.fillRect(xOf(k / m.fps, m.duration, w) - Math.max(0.5, px * 0.35), y + 2, Math.max(1, px * 0.7), L.row - 4);
    }
  });
  // the strip: the poses at the keyframes
  L.cells.forEach((cell) => {
    ctx.fillStyle = "#fbfcfd";
    ctx.strokeStyle = RULE;
    ctx.lineWidth = 1;
    roundRect(ctx, cell.x + 0.5, cell.y + 0.5, cell.w - 1, cell.h - 1, 6);
    ctx.fill();
    ctx.stroke();
    ctx.save();
    roundRect(ctx, cell.x, cell.y, cell.w, cell.h, 6);
    ctx.clip();
    m.drawPose(ctx, cell.frame, { x: cell.x, y: cell.y, w: cell.w, h: cell.h - 14 });
    ctx.restore();
    ctx.fillStyle = MUTED;
    ctx.textAlign = "center";
    ctx.fillText(`frame ${cell.frame}`, cell.x + cell.w / 2, cell.y + cell.h - 9);
    ctx.textAlign = "left";
  });
  return L;
}

// the playhead, and the key pose it is at (within a frame) outlined
function timelineNow(ctx, L, w, m) {
  const frame = Math.round(m.time * m.fps);
  const cell = L.cells.find((c) => Math.abs(c.frame - frame) <= 1);
  if (cell) {
    ctx.strokeStyle = HEAD;
    ctx.lineWidth = 2;
    roundRect(ctx, cell.x + 1, cell.y + 1, cell.w - 2, cell.h - 2, 6);
    ctx.stroke();
  }
  playhead(ctx, xOf(m.time, m.duration, w), L.axis - 6, L.stripTop - L.row / 2);
  return L;
}

function fitText(ctx, text, width) {
  if (ctx.measureText(text).width <= width) return text;
  let n = text.length;
  while (n > 1 && ctx.measureText(text.slice(0, n) + "…").width > width) n--;
  return text.slice(0, n) + "…";
}

function roundRect(ctx, x, y, w, h, r) {
  ctx.beginPath();
  ctx.moveTo(x + r, y);
  ctx.arcTo(x + w, y, x + w, y + h, r);
  ctx.arcTo(x + w, y + h, x, y + h, r);
  ctx.arcTo(x, y + h, x, y, r);
  ctx.arcTo(x, y, x + w, y, r);
  ctx.closePath();
}

// m: {duration, fps, time, bound, names, series: [{label, colour, errors}]}
export function drawErrors(ctx, w, h, m, layer) {
  const top = 24, bottom = h - 18;
  if (layer === "dynamic") return errorsNow(ctx, w, h, m, top, bottom);
  ctx.font = SMALL;
  ctx.textBaseline = "middle";
  ctx.fillStyle = INK;
  ctx.font = FONT;
  ctx.fillText("error per frame, mm", 8, 10);
  ctx.font = SMALL;
  ctx.fillStyle = MUTED;
  ctx.fillText("the bound: mocodec holds it on the shell metric of every joint; glTF engine keys on the shell and on "
    + "every joint and end-site position", LEFT, 10);
  if (!m.series.length) {
    ctx.fillStyle = MUTED;
    ctx.fillText("nothing compared with the source (no source, or none shown)", LEFT, (top + bottom) / 2);
    return;
  }
  let most = m.bound;
  for (const s of m.series) for (const v of s.errors.shell_mm.concat(s.errors.position_mm)) if (v > most) most = v;
  const ymax = most * 1.15;
  const y = (v) => bottom - (v / ymax) * (bottom - top);
  const step = niceStep(ymax, 4);
  ctx.textAlign = "right";
  for (let v = 0; v <= ymax + 1e-12; v += step) {
    const yy = Math.round(y(v)) + 0.5;
    ctx.strokeStyle = v === 0 ? RULE : "#e2e8f0";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(LEFT, yy);
    ctx.lineTo(w - RIGHT, yy);
    ctx.stroke();
    ctx.fillStyle = MUTED;
    ctx.fillText(fmtMM(v), LEFT - 6, yy);
  }
  ctx.textAlign = "left";
  // the bound
  const by = Math.round(y(m.bound)) + 0.5;
  ctx.strokeStyle = BOUND;
  ctx.setLineDash([6, 4]);
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  ctx.moveTo(LEFT, by);
  ctx.lineTo(w - RIGHT, by);
  ctx.stroke();
  ctx.setLineDash([]);
  // the curves: shell solid, position dotted
  for (const s of m.series) {
    for (const [key, dash, width] of [["position_mm", [2, 3], 1.3], ["shell_mm", [], 1.8]]) {
      const e = s.errors[key];
      ctx.strokeStyle = s.colour;
      ctx.setLineDash(dash);
      ctx.lineWidth = width;
      ctx.beginPath();
      for (let k = 0; k < e.length; k++) {
        const xx = xOf(k / m.fps, m.duration, w);
        if (k === 0) ctx.moveTo(xx, y(e[k])); else ctx.lineTo(xx, y(e[k]));
      }
      ctx.stroke();
    }
  }
  ctx.setLineDash([]);
  ctx.textAlign = "right";
  const label = `bound ${fmtMM(m.bound)} mm`;
  ctx.fillStyle = "rgba(255,255,255,0.85)";
  ctx.fillRect(w - RIGHT - 8 - ctx.measureText(label).width, by - 15, ctx.measureText(label).width + 8, 13);
  ctx.fillStyle = BOUND;
  ctx.fillText(label, w - RIGHT - 4, by - 8);
  ctx.textAlign = "left";
  // the legend; the values at the playhead are the dynamic layer's
  m.series.forEach((s, i) => {
    const yy = top + 8 + i * 30;
    ctx.fillStyle = s.colour;
    ctx.fillRect(8, yy - 1, 14, 3);
    ctx.fillText(s.label, 28, yy);
  });
  const ly = bottom + 10, kx = w - RIGHT;
  ctx.fillStyle = MUTED;
  ctx.strokeStyle = MUTED;
  ctx.textAlign = "right";
  ctx.fillText("position", kx, ly);
  ctx.setLineDash([2, 3]);
  ctx.lineWidth = 1.3;
  ctx.beginPath(); ctx.moveTo(kx - 70, ly); ctx.lineTo(kx - 50, ly); ctx.stroke();
  ctx.setLineDash([]);
  ctx.fillText("shell (ACL, 3 cm)", kx - 80, ly);
  ctx.lineWidth = 1.8;
  ctx.beginPath(); ctx.moveTo(kx - 196, ly); ctx.lineTo(kx - 176, ly); ctx.stroke();
  ctx.textAlign = "left";
}

function errorsNow(ctx, w, h, m, top, bottom) {
  if (!m.series.length) return;
  const frame = Math.min(Math.round(m.time * m.fps), m.series[0].errors.shell_mm.length - 1);
  ctx.font = SMALL;
  ctx.textBaseline = "middle";
  ctx.fillStyle = MUTED;
  m.series.forEach((s, i) => {
    const e = s.errors;
    ctx.fillText(`${fmtMM(e.shell_mm[frame])} shell, ${fmtMM(e.position_mm[frame])} pos.`, 28, top + 21 + i * 30);
  });
  const where = m.series.map((s) => `${s.label} at ${m.names[s.errors.shell_at[frame]]} (shell), ${m.names[s.errors.position_at[frame]]} (position)`).join("; ");
  ctx.fillText(fitText(ctx, `frame ${frame}: worst ${where}`, w - RIGHT - 214 - LEFT), LEFT, bottom + 10);
  playhead(ctx, xOf(m.time, m.duration, w), top - 4, bottom);
}
