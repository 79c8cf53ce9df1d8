// Connect to a `mocodec serve` server with the package's JS client, take the pose of a clip at
// every source frame time (and of a live stream up to a frame), and hand back the local poses and
// the world points the module computes, as base64 float64.
import { connect } from "/files/mocodec-stream.js";

function b64(f64) {
  const bytes = new Uint8Array(f64.buffer, f64.byteOffset, f64.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

// job: {url, clip, tier (or null), frames (sample count), live_frames (live: wait for this frame)}
window.runStream = async (job) => {
  const client = await connect(job.url);
  try {
    const clips = await client.list();
    const stream = client.open(job.clip, { tier: job.tier });
    await stream.ready(job.live_frames != null ? { frame: job.live_frames - 1 } : {});
    const h = stream.header;
    const n = job.live_frames != null ? job.live_frames : h.frame_count;
    const J = h.names.length, E = h.end_site_parents.length;
    const rot = new Float64Array(n * 4 * J), tr = new Float64Array(n * 3 * J), pts = new Float64Array(n * 3 * (J + E));
    for (let k = 0; k < n; k++) {
      const p = stream.poseAt(k / h.fps);
      rot.set(p.rotations, k * 4 * J);
      tr.set(p.translations, k * 3 * J);
      pts.set(stream.worldAt(k / h.fps), k * 3 * (J + E));
    }
    const source = stream.viewerSource();
    const seam = source.poseAt(0);
    return { ok: true, clip: job.clip, tier: stream.tier, frames: n, joints: J, end_sites: E, bytes: stream.bytes,
             keys: stream.keys.keyCount, clips: clips.map((c) => c.name), rotations: b64(rot), translations: b64(tr),
             points: b64(pts), seam_points: seam ? seam.length : null, seam_frames: source.frameCount };
  } catch (e) {
    return { ok: false, clip: job.clip, error: String(e && e.stack || e) };
  } finally {
    client.close();
  }
};
window.__ready = true;
document.getElementById("status").textContent = "ready";
