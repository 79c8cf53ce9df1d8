// The 3D stage on a 2D canvas: an orbit camera, a ground grid, stick figures (bones as lines,
// joints as dots, a round head), their shadows, drawn far to near. No WebGL: a few hundred
// segments a frame need none, and a 2D canvas draws the same everywhere.

export const COLOURS = { source: "#334155", decoded: ["#ea7317", "#c026d3", "#0d9488", "#a16207"], engine: "#2563eb", stream: "#16a34a" };
const BG = [246, 247, 249];
const NEAR = 0.05;

export class Camera {
  constructor() {
    this.yaw = 0;          // radians about +y; 0 looks from +z towards -z
    this.pitch = 0.28;     // radians above the horizon
    this.distance = 5;     // metres from the target
    this.target = [0, 1, 0];
    this.fov = 40 * Math.PI / 180;  // vertical
    this.shift = 0;        // lens shift: the target is drawn this many pixels right of the middle
  }

  // the camera's basis for a viewport of w x h pixels
  frame(w, h) {
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const back = [Math.sin(this.yaw) * cp, sp, Math.cos(this.yaw) * cp];
    const eye = this.target.map((t, i) => t + back[i] * this.distance);
    const f = back.map((x) => -x);
    const r = normalize(cross(f, [0, 1, 0]));
    const u = cross(r, f);
    const focal = (h / 2) / Math.tan(this.fov / 2);
    return { eye, f, r, u, focal, cx: w / 2 + this.shift, cy: h / 2 };
  }
}

function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
function normalize(a) { const n = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / n, a[1] / n, a[2] / n]; }

// camera-space coordinates of a point: [right, up, depth]
function view(c, x, y, z) {
  const dx = x - c.eye[0], dy = y - c.eye[1], dz = z - c.eye[2];
  return [dx * c.r[0] + dy * c.r[1] + dz * c.r[2], dx * c.u[0] + dy * c.u[1] + dz * c.u[2], dx * c.f[0] + dy * c.f[1] + dz * c.f[2]];
}

function toScreen(c, v) { return [c.cx + c.focal * v[0] / v[2], c.cy - c.focal * v[1] / v[2]]; }

// a segment clipped to the near plane, in screen space, or null
function segment(c, a, b) {
  let p = a, q = b;
  if (p[2] < NEAR && q[2] < NEAR) return null;
  if (p[2] < NEAR || q[2] < NEAR) {
    const s = (NEAR - p[2]) / (q[2] - p[2]);
    const m = [p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1]), NEAR];
    if (p[2] < NEAR) p = m; else q = m;
  }
  return [toScreen(c, p), toScreen(c, q), (p[2] + q[2]) / 2];
}

export function mix(hex, t) {  // a colour faded towards the background by t in [0, 1]
  const n = parseInt(hex.slice(1), 16);
  const rgb = [(n >> 16) & 255, (n >> 8) & 255, n & 255].map((v, i) => Math.round(v + (BG[i] - v) * t));
  return `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;
}

export function clear(ctx, w, h) {
  ctx.fillStyle = `rgb(${BG.join(",")})`;
  ctx.fillRect(0, 0, w, h);
}

// grid lines every 0.5 m on y = 0 within `radius` of the camera's target, fading outwards: each
// line in pieces, the pieces in a few shades, one path a shade
export function drawGrid(ctx, c, target, radius = 5) {
  const step = 0.5, pieces = 12, shades = 8;
  const x0 = Math.floor((target[0] - radius) / step) * step, z0 = Math.floor((target[2] - radius) / step) * step;
  const n = Math.ceil((2 * radius) / step) + 1;
  const paths = [[], []].map(() => Array.from({ length: shades }, () => []));  // [minor, major][shade]
  for (let axis = 0; axis < 2; axis++) {
    for (let i = 0; i <= n; i++) {
      const v = (axis ? z0 : x0) + i * step;
      const major = Math.abs(v - Math.round(v)) < 1e-6 ? 1 : 0;
      for (let k = 0; k < pieces; k++) {
        const s0 = (axis ? x0 : z0) + (k / pieces) * n * step, s1 = (axis ? x0 : z0) + ((k + 1) / pieces) * n * step;
        const a = axis ? [s0, 0, v] : [v, 0, s0], b = axis ? [s1, 0, v] : [v, 0, s1];
        const d = Math.hypot((a[0] + b[0]) / 2 - target[0], (a[2] + b[2]) / 2 - target[2]) / radius;
        if (d >= 1) continue;
        const seg = segment(c, view(c, ...a), view(c, ...b));
        if (seg) paths[major][Math.min(shades - 1, Math.floor(d * d * shades))].push(seg);
      }
    }
  }
  ctx.lineCap = "butt";
  for (let major = 0; major < 2; major++) {
    for (let q = 0; q < shades; q++) {
      const segs = paths[major][q];
      if (!segs.length) continue;
      const d2 = (q + 0.5) / shades;
      ctx.strokeStyle = mix("#64748b", 1 - (1 - d2) * (major ? 0.6 : 0.32));
      ctx.lineWidth = major ? 1 : 0.7;
      ctx.beginPath();
      for (const [p, q2] of segs) { ctx.moveTo(p[0], p[1]); ctx.lineTo(q2[0], q2[1]); }
      ctx.stroke();
    }
  }
}

// the points of the head: [head joint, its end site] when the skeleton names one, else null
export function headOf(skeleton) {
  const { names, parents } = skeleton;
  const head = names.findIndex((n) => /^head$/i.test(n) || /(^|[^a-z])head$/i.test(n));
  if (head < 0) return null;
  const tip = parents.findIndex((p, i) => p === head && /end/i.test(names[i]));
  return tip < 0 ? null : [head, tip];
}

// Figures: [{pose: Float32Array(3V), parents, colour, head, offset: [x, y, z], anchor}]. Bones of
// every figure are sorted by depth so that nearer ones cover farther ones; shadows first, as wide
// as the figure's anchor point (its hips, say: not a root left behind at the origin) is near.
export function drawFigures(ctx, c, figures, { scale = 1, shadows = true } = {}) {
  const items = [];
  for (const fig of figures) {
    const P = fig.pose, o = fig.offset, V = fig.parents.length;
    const cam = new Array(V), world = new Array(V);
    for (let i = 0; i < V; i++) {
      world[i] = [P[3 * i] + o[0], P[3 * i + 1] + o[1], P[3 * i + 2] + o[2]];
      cam[i] = view(c, ...world[i]);
    }
    if (shadows) {  // one path per figure, so that overlapping bones do not darken it
      const a = world[fig.anchor || 0];
      const r = view(c, a[0], 0, a[2]);
      if (r[2] > NEAR) {
        ctx.strokeStyle = "rgba(51,65,85,0.12)";
        ctx.lineCap = "round";
        ctx.lineJoin = "round";
        ctx.lineWidth = Math.max(1.5, 0.07 * c.focal / r[2] * scale);
        ctx.beginPath();
        for (let i = 0; i < V; i++) {
          const p = fig.parents[i];
          if (p < 0) continue;
          const s = segment(c, view(c, world[p][0], 0, world[p][2]), view(c, world[i][0], 0, world[i][2]));
          if (!s) continue;
          ctx.moveTo(s[0][0], s[0][1]);
          ctx.lineTo(s[1][0], s[1][1]);
        }
        ctx.stroke();
      }
    }
    for (let i = 0; i < V; i++) {
      const p = fig.parents[i];
      if (p >= 0) {
        const s = segment(c, cam[p], cam[i]);
        if (s) items.push({ z: s[2], fig, a: s[0], b: s[1], tip: cam[i][2] > NEAR ? toScreen(c, cam[i]) : null, tipZ: cam[i][2] });
      }
    }
    if (fig.head) {
      const [h, t] = fig.head;
      const m = [(world[h][0] + world[t][0]) / 2, (world[h][1] + world[t][1]) / 2, (world[h][2] + world[t][2]) / 2];
      const v = view(c, ...m);
      const r = Math.hypot(world[t][0] - world[h][0], world[t][1] - world[h][1], world[t][2] - world[h][2]) * 0.62;
      if (v[2] > NEAR) items.push({ z: v[2] - 0.01, fig, head: toScreen(c, v), r: Math.max(2, r * c.focal / v[2]) });
    }
  }
  items.sort((x, y) => y.z - x.z);
  const near = Math.min(...items.map((it) => it.z)), far = Math.max(...items.map((it) => it.z));
  ctx.lineCap = "round";
  for (const it of items) {
    const fade = far > near ? 0.28 * (it.z - near) / (far - near) : 0;  // depth cue: farther is paler
    const colour = mix(it.fig.colour, fade);
    if (it.head) {
      ctx.fillStyle = mix(it.fig.colour, 0.55 + fade * 0.5);
      ctx.strokeStyle = colour;
      ctx.lineWidth = Math.max(1.2, 0.018 * c.focal / it.z * scale);
      ctx.beginPath();
      ctx.arc(it.head[0], it.head[1], it.r, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
      continue;
    }
    ctx.strokeStyle = colour;
    ctx.lineWidth = Math.max(1.5, 0.034 * c.focal / it.z * scale);
    ctx.beginPath();
    ctx.moveTo(it.a[0], it.a[1]);
    ctx.lineTo(it.b[0], it.b[1]);
    ctx.stroke();
    if (it.tip) {
      ctx.fillStyle = "#ffffff";
      ctx.beginPath();
      ctx.arc(it.tip[0], it.tip[1], Math.max(1, 0.011 * c.focal / it.tipZ * scale), 0, 2 * Math.PI);
      ctx.fill();
    }
  }
}

// the screen position of a world point, or null behind the camera
export function project(c, p) {
  const v = view(c, p[0], p[1], p[2]);
  return v[2] > NEAR ? toScreen(c, v) : null;
}
