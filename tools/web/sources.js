// Pose sources: what the viewer plays.
//
// THE SEAM. The viewer draws any object with these members (one per figure on the stage):
//
//   label       string, shown in the legend and above the figure
//   kind        "source" | "decoded" | "engine" | "stream" (its colour and place on the stage)
//   fps         frames per second; frame k is at k / fps seconds
//   frameCount  frames; duration = (frameCount - 1) / fps seconds
//   duration    seconds
//   skeleton    {names: string[V], parents: number[V]}: V points, the joints then the end sites,
//               parents[i] < i the point a bone joins it to, -1 for a root
//   poseAt(t)   -> Float32Array(3 * V): world positions of the points at t seconds (metres, Y up),
//               for 0 <= t <= duration (t is clamped); it may reuse one buffer between calls, and
//               may return null while the pose is not there yet (that figure is not drawn)
//
// and, optionally, what the timeline and the error chart show:
//
//   keys        frame indices that are keyframes (ticks on the timeline)
//   keyCounts   per frame, how many tracks have a key there (engine keys: a density row); with trackCount
//   errors      {shell_mm, position_mm, shell_at, position_at}: per frame, the worst error against the
//               group's source (mm) and the point index where it is
//   detail      one line about it (bytes, keys, bound)
//
// `FileSource` below is the decoded file: the server sends every frame's world points once. A
// stream client (`mocodec serve`) implements the same members with poseAt fed from the network
// (world positions from the local pose it decodes), and plugs in as one more entry of SOURCES in
// viewer.js, chosen by the scene's figure field "source" (today always "file").

export class FileSource {
  // `figure`: the scene's figure entry; `data`: /api/figure/<id>.json; `group`: the scene's group
  constructor(figure, data, group) {
    this.id = figure.id;
    this.kind = figure.kind;
    this.label = figure.label;
    this.detail = data.detail || figure.detail || "";
    this.fps = group.fps;
    this.frameCount = data.frame_count;
    this.duration = (this.frameCount - 1) / this.fps;
    this.skeleton = { names: group.names, parents: group.parents };
    this.keys = data.keys || null;
    this.keyCounts = data.key_counts || null;
    this.trackCount = data.track_count || 0;
    this.errors = data.errors || null;
    this.maxShell = data.max_shell_mm;
    this.maxPosition = data.max_position_mm;
    const V = data.point_count;
    this.pointCount = V;
    this.points = decodeFloat32(data.points);
    if (this.points.length !== this.frameCount * V * 3) throw new Error(`${this.label}: ${this.points.length} numbers for ${this.frameCount} frames of ${V} points`);
    this._out = new Float32Array(V * 3);
  }

  // positions between two frames are interpolated linearly (exact at the frames themselves)
  poseAt(t) {
    const T = this.frameCount;
    const n = this.pointCount * 3;
    const f = Math.min(Math.max(t * this.fps, 0), T - 1);
    const i = Math.min(Math.floor(f), T - 1);
    const w = f - i;
    const a = this.points.subarray(i * n, i * n + n);
    if (w < 1e-6 || i + 1 >= T) return a;
    const b = this.points.subarray((i + 1) * n, (i + 2) * n);
    const out = this._out;
    for (let k = 0; k < n; k++) out[k] = a[k] + w * (b[k] - a[k]);
    return out;
  }
}

export function decodeFloat32(b64) {
  const s = atob(b64);
  const bytes = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
  return new Float32Array(bytes.buffer);  // little-endian, as the server writes it
}

export async function fetchJSON(url) {
  const r = await fetch(url, { cache: "no-store" });
  const body = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(body.error || `${url}: HTTP ${r.status}`);
  return body;
}
