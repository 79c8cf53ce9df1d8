// Load a glTF file with three.js's GLTFLoader, play its first animation with an AnimationMixer,
// and record the world matrix of every node at every source frame time.
//
// window.sampleFile(url, fps, frames) resolves to {ok, nodes: [glTF node indices], frames, fps,
// names: [node names], world: base64 of Float64Array (frames, nodes, 12): the 3x3 linear part
// column by column, then the position, tracks: [{name, times, values: base64 of Float32Array}] of
// the first animation as loaded}, or {ok: false, error}. Without fps/frames, the
// animation's extras.mocodec (written by `mocodec export`) gives them; source frame k is at
// k / fps seconds. Opened as sample.html?file=URL[&fps=HZ&frames=N], the page samples that file
// and leaves the result in window.__mocodec. window.__ready is true once the module has loaded.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { MeshoptDecoder } from "three/addons/libs/meshopt_decoder.module.js";

function base64(bytes) {
  let s = "";
  const step = 0x8000;
  for (let i = 0; i < bytes.length; i += step) {
    s += String.fromCharCode.apply(null, bytes.subarray(i, i + step));
  }
  return btoa(s);
}

async function sample(url, fpsGiven, framesGiven) {
  const loader = new GLTFLoader();
  loader.setMeshoptDecoder(MeshoptDecoder);
  const gltf = await loader.loadAsync(url);
  const animation = gltf.parser.json.animations?.[0];
  const info = animation?.extras?.mocodec ?? {};
  const fps = Number(fpsGiven ?? info.fps);
  const frames = Number(framesGiven ?? info.frame_count);
  if (!(fps > 0) || !(frames > 0)) throw new Error("no frame rate or frame count: give ?fps=&frames=");

  // every node of the file that three.js made an object for, by glTF index
  const byIndex = new Map();
  gltf.scene.traverse((obj) => {
    const a = gltf.parser.associations.get(obj);
    if (a && a.nodes !== undefined && !byIndex.has(a.nodes)) byIndex.set(a.nodes, obj);
  });
  const nodes = [...byIndex.keys()].sort((a, b) => a - b);
  const objects = nodes.map((i) => byIndex.get(i));

  const mixer = new THREE.AnimationMixer(gltf.scene);
  if (gltf.animations.length) {
    const action = mixer.clipAction(gltf.animations[0]);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
  }
  const out = new Float64Array(frames * nodes.length * 12);
  let o = 0;
  for (let k = 0; k < frames; k++) {
    for (const action of mixer._actions) action.paused = false;
    mixer.setTime(k / fps);
    gltf.scene.updateMatrixWorld(true);
    for (const obj of objects) {
      const e = obj.matrixWorld.elements;
      out[o++] = e[0]; out[o++] = e[1]; out[o++] = e[2];
      out[o++] = e[4]; out[o++] = e[5]; out[o++] = e[6];
      out[o++] = e[8]; out[o++] = e[9]; out[o++] = e[10];
      out[o++] = e[12]; out[o++] = e[13]; out[o++] = e[14];
    }
  }
  // the keyframes as three.js holds them after loading (meshopt decoded, shorts dequantized):
  // the test compares them with the exporter's, bit for bit
  const tracks = (gltf.animations[0]?.tracks ?? []).map((t) => ({
    name: t.name,
    times: base64(new Uint8Array(Float32Array.from(t.times).buffer)),
    values: base64(new Uint8Array(Float32Array.from(t.values).buffer)),
  }));
  return {
    ok: true, nodes, frames, fps, revision: THREE.REVISION,
    names: objects.map((obj) => obj.name),
    world: base64(new Uint8Array(out.buffer)),
    tracks,
  };
}

window.sampleFile = (url, fps, frames) =>
  sample(url, fps ?? undefined, frames ?? undefined).catch((e) => ({ ok: false, error: String(e && e.stack || e) }));
window.__ready = true;

const params = new URLSearchParams(location.search);
if (params.get("file")) {
  window.sampleFile(params.get("file"), params.get("fps"), params.get("frames")).then((r) => {
    window.__mocodec = r;
    document.getElementById("status").textContent = r.ok ? "done" : "failed";
  });
}
