// mocodec-stream.js: a client of `mocodec serve` (docs/protocol.md) for web engines and game
// scripting layers. An ES module with no dependencies: connect, open a clip, take the pose at any
// time t. Poses are glTF LINEAR interpolation of the keys received, computed exactly as three.js
// computes it (key times and values in float32, the interval search of Interpolant, slerpFlat,
// lerp), so the error bound of the last complete tier holds on them at every source frame.
//
//   import { connect } from "./mocodec-stream.js";
//   const client = await connect("ws://127.0.0.1:8765/");
//   const clips = await client.list();
//   const stream = client.open("walk", { tier: 1 });     // tiers 0..1 (10 mm, then 1 mm)
//   await stream.ready();                                // tier 1 complete (live: the header)
//   const pose = stream.poseAt(0.5);                     // {rotations, translations}: local, per joint
//   const points = stream.worldAt(0.5);                  // world positions of joints and end sites
//
// Units: metres, seconds, quaternions (x, y, z, w). Pose arrays are Float64Array, joint-major
// (rotations[4 j + k], translations[3 j + k]).

export const PROTOCOL = "mocodec.1";
export const KEYS_MESSAGE = 1;
export const TIER_OPEN = 0xffffffff;
const HEADER_BYTES = 16; // u8 type, u8 tier, u16 stream, u32 through, f64 capture time
const ROTATION = 0, TRANSLATION = 1;
const FLOAT32 = 0, NORMALIZED_INT16 = 1;
const WIDTH = [4, 3];
const PREDICT_GAP = 1 << 21;
const SHORT_SCALE = 1 / 32767;

export class ProtocolError extends Error {}

// -- key records (SPEC.md section 10.2) ------------------------------------------------------------

const f32 = new Float32Array(1);
const i32 = new Int32Array(f32.buffer);

function floatBits(v) { f32[0] = v; return i32[0]; }
function bitsFloat(b) { i32[0] = b; return f32[0]; }

// the reference integer of a held float32 value in an encoding
function integer(v, encoding) {
  if (encoding === FLOAT32) return floatBits(v);
  return Math.min(32767, Math.max(-32767, Math.floor(v * 32767 + 0.5)));
}

function wrap(v, bits) { return bits === 32 ? v | 0 : (v << 16) >> 16; }

function floorDiv(n, g) { // exact for |n| < 2**53
  let q = Math.floor(n / g);
  if (q * g > n) q -= 1;
  else if ((q + 1) * g <= n) q += 1;
  return q;
}

function readPlanes(bytes, pos, rows, cols, where) {
  if (pos >= bytes.length) throw new ProtocolError(`${where}: the block ends inside its planes`);
  const width = bytes[pos++];
  const count = rows * cols;
  if (width < 1 || width > 4) throw new ProtocolError(`${where}: plane width ${width}`);
  if (pos + width * count > bytes.length) throw new ProtocolError(`${where}: the block ends inside its planes`);
  const out = new Float64Array(count); // value m = col * rows + row
  let scale = 1;
  for (let p = 0; p < width; p++, scale *= 256) {
    for (let m = 0; m < count; m++) out[m] += bytes[pos + m] * scale;
    pos += count;
  }
  for (let m = 0; m < count; m++) { const u = out[m]; out[m] = u % 2 ? -(u + 1) / 2 : u / 2; }
  return [out, pos];
}

// records of a keys block; `held` is the KeySet before the block (predictors 1 and 2 read it)
export function decodeKeys(buffer, header, held, where = "keys") {
  const bytes = buffer instanceof Uint8Array ? buffer : new Uint8Array(buffer);
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (bytes.length < 4) throw new ProtocolError(`${where}: shorter than its record count`);
  const count = view.getUint32(0, true);
  let pos = 4;
  const J = header.names.length;
  const last = header.frame_count == null ? 0xfffffffe : header.frame_count - 1;
  const records = [];
  for (let n = 0; n < count; n++) {
    const at = `${where}, record ${n}`;
    if (pos + 13 > bytes.length) throw new ProtocolError(`${at}: the block ends inside the record`);
    const joint = view.getUint16(pos, true), channel = bytes[pos + 2], encoding = bytes[pos + 3];
    const predictor = bytes[pos + 4], K = view.getUint32(pos + 5, true), first = view.getUint32(pos + 9, true);
    pos += 13;
    if (joint >= J) throw new ProtocolError(`${at}: joint ${joint} does not exist`);
    if (channel > 1 || encoding > 1 || (encoding === NORMALIZED_INT16 && channel !== ROTATION) || predictor > 2)
      throw new ProtocolError(`${at}: unknown channel ${channel}, encoding ${encoding} or predictor ${predictor}`);
    if (K < 1 || K > bytes.length) throw new ProtocolError(`${at}: key count ${K}`);
    const C = WIDTH[channel];
    let gaps, d;
    [gaps, pos] = readPlanes(bytes, pos, K - 1, 1, at);
    [d, pos] = readPlanes(bytes, pos, K, C, at);
    const frames = new Float64Array(K);
    frames[0] = first;
    for (let k = 1; k < K; k++) {
      if (gaps[k - 1] < 1) throw new ProtocolError(`${at}: key frames are not increasing`);
      frames[k] = frames[k - 1] + gaps[k - 1];
    }
    if (frames[K - 1] > last) throw new ProtocolError(`${at}: frame ${frames[K - 1]} is past the last frame`);
    const bits = encoding === NORMALIZED_INT16 ? 16 : 32;
    const half = 2 ** (bits - 1);
    for (let m = 0; m < d.length; m++) if (d[m] < -half || d[m] >= half) throw new ProtocolError(`${at}: a residual does not fit in ${bits} bits`);
    const h = predictor ? (held && held.channel(joint, channel)) : null;
    if (predictor && !h) throw new ProtocolError(`${at}: predictor ${predictor} on a channel that holds no keys`);
    const s = new Float64Array(K * C); // the stored integers, key-major
    if (predictor === 1) {
      for (let k = 0; k < K; k++) predictHeld(h, frames[k], encoding, s, k * C, C);
      for (let k = 0; k < K; k++) for (let c = 0; c < C; c++) s[k * C + c] = wrap(s[k * C + c] + d[c * K + k], bits);
    } else {
      let p2 = new Float64Array(C), p1 = new Float64Array(C); // s[i-2], s[i-1]
      let start = 0;
      if (predictor === 2) {
        const i = lowerBound(h.frames, h.n, frames[0]);
        if (i === 0) throw new ProtocolError(`${at}: predictor 2 with no held key before frame ${frames[0]}`);
        for (let c = 0; c < C; c++) {
          p1[c] = integer(h.values[(i - 1) * C + c], encoding);
          p2[c] = i >= 2 ? integer(h.values[(i - 2) * C + c], encoding) : p1[c];
        }
      }
      for (let k = 0; k < K; k++) {
        for (let c = 0; c < C; c++) {
          let pred;
          if (predictor === 2 || k >= 2) pred = 2 * p1[c] - p2[c];
          else pred = k === 1 ? p1[c] : 0;
          s[k * C + c] = wrap(pred + d[c * K + k], bits);
        }
        for (let c = 0; c < C; c++) { p2[c] = p1[c]; p1[c] = s[k * C + c]; }
        start++;
      }
    }
    const values = new Float32Array(K * C);
    for (let m = 0; m < K * C; m++) {
      if (encoding === NORMALIZED_INT16) {
        if (s[m] === -32768) throw new ProtocolError(`${at}: -32768 is not a normalized short`);
        values[m] = s[m] * SHORT_SCALE;
      } else {
        values[m] = bitsFloat(s[m]);
        if (!Number.isFinite(values[m])) throw new ProtocolError(`${at}: a value is NaN or infinite`);
      }
    }
    if (channel === ROTATION) {
      for (let k = 0; k < K; k++) {
        const x = values[4 * k], y = values[4 * k + 1], z = values[4 * k + 2], w = values[4 * k + 3];
        if (Math.abs(Math.sqrt(x * x + y * y + z * z + w * w) - 1) > 1e-3) throw new ProtocolError(`${at}: a rotation is not a unit quaternion`);
      }
    }
    records.push({ joint, channel, encoding, frames, values });
  }
  if (pos !== bytes.length) throw new ProtocolError(`${where}: ${bytes.length - pos} bytes past its last record`);
  return records;
}

function lowerBound(a, n, x) { let lo = 0, hi = n; while (lo < hi) { const m = (lo + hi) >> 1; if (a[m] < x) lo = m + 1; else hi = m; } return lo; }
function upperBound(a, n, x) { let lo = 0, hi = n; while (lo < hi) { const m = (lo + hi) >> 1; if (a[m] <= x) lo = m + 1; else hi = m; } return lo; }

// predictor 1: the held key on the frame, else the integer interpolation of the held keys around it
function predictHeld(h, f, encoding, out, o, C) {
  const n = h.n, pos = lowerBound(h.frames, n, f);
  const at = pos < n && h.frames[pos] === f;
  let a, b;
  if (at || pos === 0) a = b = at ? pos : 0;
  else if (pos === n) a = b = n - 1;
  else { a = pos - 1; b = pos; }
  const fa = h.frames[a], fb = h.frames[b];
  for (let c = 0; c < C; c++) {
    const ra = integer(h.values[a * C + c], encoding);
    if (a === b || fb - fa >= PREDICT_GAP) { out[o + c] = ra; continue; }
    const rb = integer(h.values[b * C + c], encoding);
    out[o + c] = ra + floorDiv((rb - ra) * (f - fa), fb - fa);
  }
}

// -- the keys a client holds, and poses ------------------------------------------------------------

class Channel {
  constructor(C) { this.C = C; this.n = 0; this.frames = new Float64Array(16); this.times = new Float64Array(16); this.values = new Float32Array(16 * C); }
  _grow(size) {
    const f = new Float64Array(size), t = new Float64Array(size), v = new Float32Array(size * this.C);
    f.set(this.frames.subarray(0, this.n)); t.set(this.times.subarray(0, this.n)); v.set(this.values.subarray(0, this.n * this.C));
    this.frames = f; this.times = t; this.values = v;
  }
  // keys of a record: appended after the last key, or merged (a key on a keyed frame replaces it)
  merge(frames, values, fps) {
    const K = frames.length, C = this.C;
    if (this.n === 0 || frames[0] > this.frames[this.n - 1]) {
      if (this.n + K > this.frames.length) this._grow(Math.max(2 * this.frames.length, this.n + K));
      for (let k = 0; k < K; k++) {
        this.frames[this.n + k] = frames[k];
        this.times[this.n + k] = Math.fround(frames[k] / fps);
        for (let c = 0; c < C; c++) this.values[(this.n + k) * C + c] = values[k * C + c];
      }
      this.n += K;
      return;
    }
    const keys = new Map();
    for (let k = 0; k < this.n; k++) keys.set(this.frames[k], this.values.slice(k * C, k * C + C));
    for (let k = 0; k < K; k++) keys.set(frames[k], values.slice(k * C, k * C + C));
    const order = [...keys.keys()].sort((a, b) => a - b);
    this.n = 0;
    if (order.length > this.frames.length) this._grow(order.length);
    const f = new Float64Array(order.length), v = new Float32Array(order.length * C);
    order.forEach((fr, k) => { f[k] = fr; v.set(keys.get(fr), k * C); });
    this.merge(f, v, fps);
  }
}

export class KeySet {
  constructor(header) {
    this.header = header;
    this.J = header.names.length;
    this.channels = new Map(); // 2 * joint + channel -> Channel
  }
  channel(joint, channel) { return this.channels.get(2 * joint + channel) || null; }
  apply(records) {
    for (const r of records) {
      const key = 2 * r.joint + r.channel;
      if (!this.channels.has(key)) this.channels.set(key, new Channel(WIDTH[r.channel]));
      this.channels.get(key).merge(r.frames, r.values, this.header.fps);
    }
  }
  copy() {
    const out = new KeySet(this.header);
    for (const [key, ch] of this.channels) {
      const c = new Channel(ch.C);
      c.merge(ch.frames.slice(0, ch.n), ch.values.slice(0, ch.n * ch.C), this.header.fps);
      out.channels.set(key, c);
    }
    return out;
  }
  get keyCount() { let n = 0; for (const ch of this.channels.values()) n += ch.n; return n; }

  // the local pose at t seconds: {rotations: Float64Array(4J), translations: Float64Array(3J)}
  poseAt(t, out = null) {
    const J = this.J, h = this.header;
    const rot = out ? out.rotations : new Float64Array(4 * J), tr = out ? out.translations : new Float64Array(3 * J);
    for (let j = 0; j < J; j++) {
      for (let c = 0; c < 4; c++) rot[4 * j + c] = h.rest_rotations[j][c];
      for (let c = 0; c < 3; c++) tr[3 * j + c] = h.rest_translations[j][c];
    }
    for (const [key, ch] of this.channels) {
      const j = key >> 1, isRot = (key & 1) === ROTATION, C = ch.C, dst = isRot ? rot : tr, o = C * j;
      const K = ch.n, i1 = upperBound(ch.times, K, t); // times[i1 - 1] <= t < times[i1], as three.js finds it
      if (i1 === 0 || i1 >= K) {
        const s = i1 === 0 ? 0 : K - 1;
        for (let c = 0; c < C; c++) dst[o + c] = ch.values[s * C + c];
        continue;
      }
      const t0 = ch.times[i1 - 1], t1 = ch.times[i1], alpha = (t - t0) / (t1 - t0);
      const a = (i1 - 1) * C, b = i1 * C, v = ch.values;
      if (isRot) slerpFlat(dst, o, v, a, v, b, alpha);
      else for (let c = 0; c < C; c++) dst[o + c] = v[a + c] * (1 - alpha) + v[b + c] * alpha;
    }
    return { rotations: rot, translations: tr };
  }
}

// three.js r187's Quaternion.slerpFlat
export function slerpFlat(dst, dstOffset, src0, srcOffset0, src1, srcOffset1, t) {
  let x0 = src0[srcOffset0], y0 = src0[srcOffset0 + 1], z0 = src0[srcOffset0 + 2], w0 = src0[srcOffset0 + 3];
  let x1 = src1[srcOffset1], y1 = src1[srcOffset1 + 1], z1 = src1[srcOffset1 + 2], w1 = src1[srcOffset1 + 3];
  if (w0 !== w1 || x0 !== x1 || y0 !== y1 || z0 !== z1) {
    let dot = x0 * x1 + y0 * y1 + z0 * z1 + w0 * w1;
    if (dot < 0) { x1 = -x1; y1 = -y1; z1 = -z1; w1 = -w1; dot = -dot; }
    let s = 1 - t;
    if (dot < 0.9995) {
      const theta = Math.acos(dot), sin = Math.sin(theta);
      s = Math.sin(s * theta) / sin;
      t = Math.sin(t * theta) / sin;
      x0 = x0 * s + x1 * t; y0 = y0 * s + y1 * t; z0 = z0 * s + z1 * t; w0 = w0 * s + w1 * t;
    } else {
      x0 = x0 * s + x1 * t; y0 = y0 * s + y1 * t; z0 = z0 * s + z1 * t; w0 = w0 * s + w1 * t;
      const f = 1 / Math.sqrt(x0 * x0 + y0 * y0 + z0 * z0 + w0 * w0);
      x0 *= f; y0 *= f; z0 *= f; w0 *= f;
    }
  }
  dst[dstOffset] = x0; dst[dstOffset + 1] = y0; dst[dstOffset + 2] = z0; dst[dstOffset + 3] = w0;
}

// world positions (3 * (J + E)) of the joints then the end sites, and world matrices (9 * J,
// column-major 3x3), as three.js's Matrix4.compose and multiplyMatrices make them
export function worldPoints(header, pose, out = null) {
  const J = header.names.length, E = header.end_site_parents.length;
  const pts = out || new Float64Array(3 * (J + E));
  const m = new Float64Array(9 * J);
  const { rotations: q, translations: p } = pose;
  for (let j = 0; j < J; j++) {
    const x = q[4 * j], y = q[4 * j + 1], z = q[4 * j + 2], w = q[4 * j + 3];
    const x2 = x + x, y2 = y + y, z2 = z + z;
    const xx = x * x2, xy = x * y2, xz = x * z2, yy = y * y2, yz = y * z2, zz = z * z2, wx = w * x2, wy = w * y2, wz = w * z2;
    const l = [1 - (yy + zz), xy + wz, xz - wy, xy - wz, 1 - (xx + zz), yz + wx, xz + wy, yz - wx, 1 - (xx + yy)];
    const par = header.parents[j];
    if (par < 0) {
      m.set(l, 9 * j);
      for (let r = 0; r < 3; r++) pts[3 * j + r] = p[3 * j + r];
      continue;
    }
    const P = 9 * par;
    for (let c = 0; c < 3; c++) for (let r = 0; r < 3; r++)
      m[9 * j + 3 * c + r] = m[P + r] * l[3 * c] + m[P + 3 + r] * l[3 * c + 1] + m[P + 6 + r] * l[3 * c + 2];
    for (let r = 0; r < 3; r++)
      pts[3 * j + r] = m[P + r] * p[3 * j] + m[P + 3 + r] * p[3 * j + 1] + m[P + 6 + r] * p[3 * j + 2] + pts[3 * par + r];
  }
  for (let e = 0; e < E; e++) {
    const j = header.end_site_parents[e], off = header.end_site_offsets[e], M = 9 * j;
    for (let r = 0; r < 3; r++)
      pts[3 * (J + e) + r] = m[M + r] * off[0] + m[M + 3 + r] * off[1] + m[M + 6 + r] * off[2] + pts[3 * j + r];
  }
  return { points: pts, matrices: m };
}

// -- the connection --------------------------------------------------------------------------------

export class Stream {
  constructor(client, id, clip, tier) {
    this.client = client; this.id = id; this.clip = clip; this.want = tier;
    this.info = null; this.header = null; this.tier = -1; this.through = -1; this.ended = null; this.error = null;
    this.keys = null; this._staging = null; this.bytes = 0; this.arrivals = [];
    this._waiters = [];
    this.onupdate = null; // called after each message that changes what poseAt returns
  }
  get duration() { return this.header && this.header.frame_count != null ? (this.header.frame_count - 1) / this.header.fps : this.through / (this.header ? this.header.fps : 1); }
  _notify() { const w = this._waiters; this._waiters = []; w.forEach((f) => f()); if (this.onupdate) this.onupdate(this); }
  _json(msg) {
    if (msg.type === "header") {
      this.info = msg; this.header = msg; this.want = msg.tier; this.keys = new KeySet(msg);
    } else if (msg.type === "end") {
      this.ended = msg;
      if (msg.reason === "failed") this.error = new ProtocolError(`${this.clip}: ${msg.message}`);
    } else if (msg.type === "error") {
      this.ended = msg; this.error = new ProtocolError(`${this.clip}: ${msg.message} (${msg.code})`);
    }
    this._notify();
  }
  _keys(tier, through, captured, block, size) {
    if (!this.header) throw new ProtocolError(`stream ${this.id}: keys before its header`);
    const base = this._staging || this.keys;
    const records = decodeKeys(block, this.header, base, `stream ${this.id}, tier ${tier}`);
    if (through === TIER_OPEN) {
      if (!this._staging) this._staging = this.keys.copy();
      this._staging.apply(records);
    } else {
      if (this._staging) { this._staging.apply(records); this.keys = this._staging; this._staging = null; }
      else this.keys.apply(records);
      this.through = through;
      this.tier = this.header.live ? 0 : tier;
      this.arrivals.push([through, captured, Date.now() / 1000]);
    }
    this.bytes += size;
    this._notify();
  }
  _fail(error) { if (!this.ended) { this.error = error; this.ended = { type: "end", reason: "closed", message: String(error) }; } this._notify(); }

  // resolves when `tier` (default: the tier asked for) is complete, or for a live stream when
  // `frame` is final (default: as soon as the header is there); rejects if the stream fails first
  ready({ tier = null, frame = null } = {}) {
    const done = () => {
      if (this.error) return true;
      if (!this.header) return !!this.ended;
      if (this.header.live) return frame == null || this.through >= frame || !!this.ended;
      return this.tier >= (tier == null ? this.want : tier) || !!this.ended;
    };
    return new Promise((resolve, reject) => {
      const check = () => { if (!done()) { this._waiters.push(check); return; } if (this.error) reject(this.error); else resolve(this); };
      check();
    });
  }
  poseAt(t, out = null) {
    if (!this.keys) throw new ProtocolError(`${this.clip}: no header yet (await ready() first)`);
    return this.keys.poseAt(t, out);
  }
  worldAt(t) { return worldPoints(this.header, this.poseAt(t)).points; }
  stop() { this.client._send({ type: "stop", stream: this.id }); }

  // the viewer's pose source (tools/web/sources.js): world points of joints then end sites
  viewerSource(label = this.clip) {
    const s = this, h = this.header;
    const J = h.names.length, E = h.end_site_parents.length;
    const names = [...h.names, ...h.end_site_parents.map((p) => `${h.names[p]}/end`)];
    const parents = [...h.parents, ...h.end_site_parents];
    const out = new Float32Array(3 * (J + E)), pts = new Float64Array(3 * (J + E));
    return {
      label, kind: "stream", fps: h.fps, skeleton: { names, parents },
      get frameCount() { return h.frame_count != null ? h.frame_count : Math.max(s.through + 1, 1); },
      get duration() { return (this.frameCount - 1) / h.fps; },
      get detail() { return `streamed: tier ${s.tier}, ${s.keys ? s.keys.keyCount : 0} keys, ${s.bytes} bytes`; },
      poseAt(t) {
        if (s.tier < 0) return null;
        worldPoints(h, s.poseAt(Math.min(Math.max(t, 0), this.duration)), pts);
        out.set(pts);
        return out;
      },
    };
  }
}

export class Client {
  constructor(ws) {
    this.ws = ws; this.streams = new Map(); this.replies = []; this.waiting = []; this.next = 0;
    this.closed = null; this.hello = null;
  }
  _send(obj) { if (this.closed) throw this.closed; this.ws.send(JSON.stringify(obj)); }
  _message(data) {
    if (typeof data !== "string") {
      const bytes = new Uint8Array(data);
      if (bytes.length < HEADER_BYTES || bytes[0] !== KEYS_MESSAGE) throw new ProtocolError(`a binary message that is not a KEYS message`);
      const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
      const tier = bytes[1], id = view.getUint16(2, true), through = view.getUint32(4, true), captured = view.getFloat64(8, true);
      const s = this.streams.get(id);
      if (!s) return;
      try { s._keys(tier, through, captured, bytes.subarray(HEADER_BYTES), bytes.length); } catch (e) { s._fail(e); }
      return;
    }
    const msg = JSON.parse(data);
    if (msg.type === "hello") { this.hello = msg; }
    else if (["header", "tier", "end"].includes(msg.type) || (msg.type === "error" && this.streams.has(msg.stream))) {
      const s = this.streams.get(msg.stream);
      if (s) s._json(msg);
    } else { this.replies.push(msg); }
    const w = this.waiting; this.waiting = []; w.forEach((f) => f());
  }
  _reply(type) {
    return new Promise((resolve, reject) => {
      const check = () => {
        const i = this.replies.findIndex((r) => r.type === type || r.type === "error");
        if (i >= 0) { const r = this.replies.splice(i, 1)[0]; if (r.type === "error") reject(new ProtocolError(r.message)); else resolve(r); return; }
        if (this.closed) { reject(this.closed); return; }
        this.waiting.push(check);
      };
      check();
    });
  }
  // the clips the server has: [{name, live, frame_count, fps, tiers}]
  async list() { this._send({ type: "list" }); return (await this._reply("clips")).clips; }
  // start receiving a clip's tiers 0..tier (default: all), or a live stream
  open(clip, { tier = null } = {}) {
    const id = this.next++;
    const s = new Stream(this, id, clip, tier == null ? -1 : tier);
    this.streams.set(id, s);
    const msg = { type: "open", stream: id, clip };
    if (tier != null) msg.tier = tier;
    this._send(msg);
    return s;
  }
  close() { this.ws.close(1000, "done"); }
}

// connect to a `mocodec serve` server; resolves once the server has said hello
export function connect(url, { WebSocketClass = globalThis.WebSocket } = {}) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocketClass(url, [PROTOCOL]);
    ws.binaryType = "arraybuffer";
    const client = new Client(ws);
    let opened = false;
    ws.onmessage = (ev) => {
      try { client._message(ev.data); } catch (e) { client.closed = e; ws.close(1002, "protocol error"); }
      if (!opened && client.hello) { opened = true; resolve(client); }
    };
    ws.onerror = () => { if (!opened) reject(new ProtocolError(`${url}: cannot connect`)); };
    ws.onclose = (ev) => {
      const e = client.closed || new ProtocolError(`${url}: the connection closed (${ev.code}: ${ev.reason})`);
      client.closed = e;
      for (const s of client.streams.values()) s._fail(e);
      const w = client.waiting; client.waiting = []; w.forEach((f) => f());
      if (!opened) reject(e);
    };
  });
}
