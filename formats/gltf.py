"""glTF 2.0 export: a clip as a skinned skeleton with one animation, for any engine or viewer.

What a file holds:

- One node per joint (names from the source; ``translation`` and ``rotation`` are the joint's
  values where it has no track), one child node per end site (``<joint>_end``), and a skin over
  the joints whose bind pose is the skeleton's rest pose.
- A small skinned mesh: an octahedral bone from every joint to each child and end site, each
  weighted to its joint, so the motion shows in any glTF viewer.
- One animation named after the clip: the tracks of `codec.engine.engine_keys`, LINEAR or
  CUBICSPLINE; rotations as float32 or as normalized signed shorts (glTF core allows them for
  rotations), translations and times float32. ``extras.mocodec`` on the animation records the
  frame rate, frame count, the bound and the error reached.
- Lengths in metres (glTF's unit), the source's axes kept (BVH and ASF/AMC are Y-up, as glTF is).

``.glb`` is one binary file; ``.gltf`` is JSON with its buffer embedded as a base64 data URI
(one file, written atomically like every output, a third larger than ``.glb``). With ``meshopt``
every buffer view is stored compressed by EXT_meshopt_compression (attribute and triangle modes),
the animation through its quaternion and exponential filters at the precision each track's keys
were made for (`codec.engine.engine_keys(..., meshopt=True)`), so the engine decodes exactly the
values that were checked; the extension is required, so engines without a meshopt decoder cannot
read such a file.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..codec.engine import CUBICSPLINE, LINEAR, EngineKeys, engine_keys
from ..codec.errors import InvalidParameterError
from ..codec.metrics import ACL_SHELL_MM
from .atomic import atomic_writer

__all__ = ["SUFFIXES", "INTERPOLATION_CHOICES", "Exported", "gltf_bytes", "export_clip", "write_gltf", "read_gltf"]

SUFFIXES = (".glb", ".gltf")
INTERPOLATION_CHOICES = ("linear", "cubicspline", "auto")

_FLOAT, _SHORT, _UBYTE, _USHORT, _UINT = 5126, 5122, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_GLB_MAGIC, _GLB_JSON, _GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


@dataclass(frozen=True)
class Exported:
    """What `export_clip` wrote: the keys, the file's size and its animation's share."""

    path: Path
    keys: EngineKeys
    file_bytes: int
    animation_bytes: int
    tried: dict  # interpolation -> file bytes, for every interpolation tried
    meshopt: bool = False

    def to_dict(self) -> dict:
        k = self.keys
        return {
            "output": str(self.path),
            "interpolation": k.interpolation,
            "file_bytes": self.file_bytes,
            "animation_bytes": self.animation_bytes,
            "frames": k.frame_count,
            "fps": k.fps,
            "joints": len(k.names),
            "tracks": len(k.tracks),
            "keys": k.key_count,
            "short_tracks": sum(t.shorts is not None for t in k.tracks),
            "max_error_mm": k.max_error_mm,
            "reached_mm": k.reached_mm,
            "reached_float32_mm": k.reached_float32_mm,
            "worst_point": k.worst_point,
            "worst_frame": k.worst_frame,
            "meshopt": self.meshopt,
            "tried": self.tried,
        }


class _Buffer:
    """The binary buffer, its views and accessors, built up in order. With ``meshopt``, every view
    is stored compressed (EXT_meshopt_compression, attribute or triangle mode; a view's filter is
    the one whose decoding of its rows gives the values that were checked) and points into a
    fallback buffer that holds no data."""

    def __init__(self, meshopt: bool = False):
        self.chunks: list[bytes] = []
        self.size = 0
        self.fallback = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []
        self.animation_bytes = 0
        self.meshopt = _meshopt() if meshopt else None

    def _append(self, data: bytes) -> int:
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        offset = self.size
        self.chunks.append(data)
        self.size += len(data)
        return offset

    def view(self, array: np.ndarray, target: int | None = None, animation: bool = False,
             filter: str | None = None) -> int:
        """A view of ``array``'s rows; with meshopt, compressed (``filter``: the meshopt filter
        whose decoding of these rows is the view's data)."""
        data = array.tobytes()
        if self.meshopt is not None:
            if target == _ELEMENT_ARRAY_BUFFER:
                rows, mode = array.reshape(-1), "TRIANGLES"
                packed = self.meshopt.encode_gltf_buffer(rows.astype(np.uint32), mode)
            else:
                rows, mode = array.reshape(array.shape[0], -1), "ATTRIBUTES"
                packed = self.meshopt.encode_gltf_buffer(rows, mode)
            self.fallback += (-self.fallback) % 4
            ext = {"buffer": 0, "byteOffset": self._append(packed), "byteLength": len(packed),
                   "byteStride": rows.nbytes // rows.shape[0], "count": rows.shape[0], "mode": mode}
            if filter is not None:
                ext["filter"] = filter
            v = {"buffer": 1, "byteOffset": self.fallback, "byteLength": len(data),
                 "extensions": {"EXT_meshopt_compression": ext}}
            self.fallback += len(data)
            stored = len(packed)
        else:
            v = {"buffer": 0, "byteOffset": self._append(data), "byteLength": len(data)}
            stored = len(data)
        if animation:
            self.animation_bytes += stored
        if target is not None:
            v["target"] = target
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, component: int, width: int, target: int | None = None,
                 normalized: bool = False, bounds: bool = False, animation: bool = False) -> int:
        a = np.ascontiguousarray(array)
        acc = {"bufferView": self.view(a.reshape(-1, width), target, animation), "componentType": component,
               "count": int(a.size // width), "type": _TYPES[width]}
        if normalized:
            acc["normalized"] = True
        if bounds:
            flat = a.reshape(-1, width)
            acc["min"] = [_num(x) for x in flat.min(axis=0)]
            acc["max"] = [_num(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def packed_accessors(self, specs: list[tuple]) -> int:
        """Accessors for ``specs`` ``(rows, values, component, width, normalized, bounds, filter)``,
        in order: ``rows`` as stored, ``values`` what they read as (for min and max; they differ
        through a meshopt filter). The rows of one component type, width and filter share one
        view (fewer views: less JSON, longer runs for meshopt). Returns the index of the first."""
        first = len(self.accessors)
        groups: dict[tuple, list[int]] = {}
        for i, (rows, _, comp, width, _, _, filt) in enumerate(specs):
            groups.setdefault((comp, width, filt, rows.shape[1]), []).append(i)
        placed = {}
        for (comp, width, filt, _), members in groups.items():
            arrays = [np.ascontiguousarray(specs[i][0]) for i in members]
            rows = np.concatenate(arrays)
            view = self.view(rows, animation=True, filter=filt)
            offset = 0
            for i, a in zip(members, arrays):
                placed[i] = (view, offset)
                offset += a.nbytes
        for i, (rows, values, comp, width, normalized, bounds, _) in enumerate(specs):
            view, offset = placed[i]
            a = np.ascontiguousarray(values).reshape(-1, width)
            acc = {"bufferView": view, "componentType": comp, "count": int(a.shape[0]), "type": _TYPES[width]}
            if offset:
                acc["byteOffset"] = offset
            if normalized:
                acc["normalized"] = True
            if bounds:
                acc["min"] = [_num(x) for x in a.min(axis=0)]
                acc["max"] = [_num(x) for x in a.max(axis=0)]
            self.accessors.append(acc)
        return first

    def data(self) -> bytes:
        return b"".join(self.chunks)

    def buffers(self) -> list[dict]:
        out = [{"byteLength": self.size}]
        if self.meshopt is not None:
            out.append({"byteLength": self.fallback, "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
        return out


def _meshopt():
    try:
        import meshopt
    except ImportError:
        raise InvalidParameterError("meshopt compression needs the optional meshopt package: "
                                    "pip install 'mocodec[meshopt]'") from None
    return meshopt


def _num(x):
    """A JSON number that reads back as exactly the stored value (float32 bounds included)."""
    x = x.item() if hasattr(x, "item") else x
    return int(x) if isinstance(x, (int, np.integer)) else float(x)


def _perpendiculars(d: np.ndarray):
    """Two unit vectors perpendicular to unit vector d and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _bone_mesh(keys: EngineKeys, rest_positions: np.ndarray, rest_ends: np.ndarray):
    """Octahedral bones in the rest pose: ``positions (V, 3)`` float32 metres, ``joints (V,)``,
    ``indices (I,)``."""
    segments = [(p, j) for j, p in enumerate(keys.parents) if p >= 0]
    starts = [rest_positions[p] for p, _ in segments] + [rest_positions[p] for p in keys.end_site_parents]
    stops = [rest_positions[j] for _, j in segments] + list(rest_ends)
    owners = [p for p, _ in segments] + list(keys.end_site_parents)
    pos, joint, idx = [], [], []
    for a, b, owner in zip(starts, stops, owners):
        length = float(np.linalg.norm(b - a))
        if length < 1e-4:  # zero-length bones (ASF bones without dofs sit on their parent)
            continue
        d = (b - a) / length
        u, v = _perpendiculars(d)
        mid = a + 0.2 * (b - a)
        r = min(0.1 * length, 0.03)
        base = len(pos)
        pos += [a, b, mid + r * u, mid + r * v, mid - r * u, mid - r * v]
        joint += [owner] * 6
        ring = [2, 3, 4, 5]
        for k in range(4):
            m0, m1 = base + ring[k], base + ring[(k + 1) % 4]
            idx += [base, m1, m0, base + 1, m0, m1]
    return np.array(pos, dtype=np.float32).reshape(-1, 3), np.array(joint, dtype=np.int64), np.array(idx, dtype=np.int64)


def _rest_pose(keys: EngineKeys, offsets_m: np.ndarray):
    """World positions of joints and end sites at rest (no rotations), metres."""
    pos = np.zeros((len(keys.names), 3))
    for j, p in enumerate(keys.parents):
        pos[j] = offsets_m[j] + (pos[p] if p >= 0 else 0.0)
    ends = pos[keys.end_site_parents] + keys.end_site_offsets
    return pos, ends


def gltf_document(keys: EngineKeys, name: str, offsets_m: np.ndarray, meshopt: bool = False,
                  generator: str = "mocodec") -> tuple[dict, bytes]:
    """The glTF JSON and its binary buffer for ``keys``. ``offsets_m (J, 3)``: the skeleton's
    rest offsets in metres (the bind pose of the mesh); ``meshopt``: every view compressed with
    EXT_meshopt_compression (needs the optional meshopt package)."""
    J = len(keys.names)
    buf = _Buffer(meshopt)
    nodes = []
    for j in range(J):
        node = {"name": keys.names[j]}
        t = [float(x) for x in keys.rest_translations[j]]
        r = [float(x) for x in keys.rest_rotations[j]]
        if any(t):
            node["translation"] = t
        if r != [0.0, 0.0, 0.0, 1.0]:
            node["rotation"] = r
        nodes.append(node)
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(keys.parents):
        if p >= 0:
            children[p].append(j)
    for e, p in enumerate(keys.end_site_parents):
        children[p].append(len(nodes))
        nodes.append({"name": f"{keys.names[p]}_end", "translation": [float(x) for x in keys.end_site_offsets[e]]})
    for j in range(J):
        if children[j]:
            nodes[j]["children"] = children[j]
    roots = [j for j in range(J) if keys.parents[j] < 0]

    rest, rest_ends = _rest_pose(keys, offsets_m)
    positions, owner, indices = _bone_mesh(keys, rest, rest_ends)
    doc: dict = {"asset": {"version": "2.0", "generator": generator}, "scene": 0}
    meshes, skins, materials = [], [], []
    if positions.shape[0]:
        joints = np.zeros((owner.size, 4), dtype=np.uint8 if J <= 256 else np.uint16)
        joints[:, 0] = owner
        weights = np.zeros((owner.size, 4), dtype=np.uint8)  # normalized: 255 = 1.0
        weights[:, 0] = 255
        attributes = {
            "POSITION": buf.accessor(positions, _FLOAT, 3, _ARRAY_BUFFER, bounds=True),
            "JOINTS_0": buf.accessor(joints, _UBYTE if J <= 256 else _USHORT, 4, _ARRAY_BUFFER),
            "WEIGHTS_0": buf.accessor(weights, _UBYTE, 4, _ARRAY_BUFFER, normalized=True),
        }
        small = positions.shape[0] < 65536
        index_acc = buf.accessor(indices.astype(np.uint16 if small else np.uint32), _USHORT if small else _UINT, 1,
                                 _ELEMENT_ARRAY_BUFFER)
        materials.append({"name": "bone", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.78, 1.0],
                                                                   "metallicFactor": 0.0, "roughnessFactor": 0.7}})
        meshes.append({"name": f"{name} bones", "primitives": [{"attributes": attributes, "indices": index_acc,
                                                                "material": 0}]})
        ibm = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
        ibm[:, :3, 3] = -rest
        skin = {"joints": list(range(J)),
                "inverseBindMatrices": buf.accessor(np.ascontiguousarray(np.swapaxes(ibm, 1, 2)), _FLOAT, 16)}
        if len(roots) == 1:
            skin["skeleton"] = roots[0]
        skins.append(skin)
        nodes.append({"name": f"{name} mesh", "mesh": 0, "skin": 0})
        scene_nodes = roots + [len(nodes) - 1]
    else:
        scene_nodes = roots
    doc["scenes"] = [{"name": name, "nodes": scene_nodes}]
    doc["nodes"] = nodes
    if meshes:
        doc["meshes"], doc["skins"], doc["materials"] = meshes, skins, materials

    samplers, channels, specs = [], [], []
    inputs: dict[bytes, int] = {}
    for track in keys.tracks:
        if track.filter is not None and not meshopt:
            raise InvalidParameterError("these keys were made for EXT_meshopt_compression (engine_keys(..., meshopt=True)): "
                                        "write them with meshopt=True")
        tb = track.times.astype(np.float32)
        if tb.tobytes() not in inputs:
            inputs[tb.tobytes()] = len(specs)
            if track.times_encoded is not None and meshopt:
                specs.append((track.times_encoded.reshape(-1, 1), tb, _FLOAT, 1, False, True, "EXPONENTIAL"))
            else:
                specs.append((tb.reshape(-1, 1), tb, _FLOAT, 1, False, True, None))
        C = track.values.shape[1]
        cubic = track.interpolation == CUBICSPLINE
        output = len(specs)
        # one row a key: meshopt's attribute codec codes each byte against the previous key's
        # (a CUBICSPLINE key's in-tangent, value and out-tangent side by side, so that each
        # is coded against its own kind)
        if track.filter is not None:
            rows = track.encoded.reshape(track.key_count, -1)
            if track.filter == "QUATERNION":
                specs.append((rows, rows, _SHORT, C, True, False, track.filter))
            else:
                specs.append((rows, rows, _FLOAT, C, False, False, track.filter))
        elif track.shorts is not None:
            out = track.shorts.reshape(track.key_count, -1)  # CUBICSPLINE: in-tangent, value, out-tangent
            specs.append((out.astype(np.int16), out, _SHORT, C, True, False, None))
        else:
            if cubic:
                out = np.stack([track.in_tangents, track.values, track.out_tangents], axis=1).astype(np.float32)
            else:
                out = track.values.astype(np.float32)
            specs.append((out.reshape(track.key_count, -1), out, _FLOAT, C, False, False, None))
        samplers.append({"input": inputs[tb.tobytes()], "output": output, "interpolation": track.interpolation})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": track.joint, "path": track.path}})
    first = buf.packed_accessors(specs)
    for s in samplers:
        s["input"] += first
        s["output"] += first
    doc["animations"] = [{
        "name": name, "samplers": samplers, "channels": channels,
        "extras": {"mocodec": {
            "fps": keys.fps, "frame_count": keys.frame_count, "max_error_mm": keys.max_error_mm,
            "shell_mm": keys.shell_mm, "reached_mm": keys.reached_mm, "interpolation": keys.interpolation,
            "end_site_nodes": list(range(J, J + len(keys.end_site_parents))),
        }},
    }]
    data = buf.data()
    doc["accessors"] = buf.accessors
    doc["bufferViews"] = buf.views
    doc["buffers"] = buf.buffers()
    if meshopt:
        doc["extensionsUsed"] = doc["extensionsRequired"] = ["EXT_meshopt_compression"]
    doc["_animation_bytes"] = buf.animation_bytes
    return doc, data


def gltf_bytes(keys: EngineKeys, name: str, offsets_m: np.ndarray, binary: bool = True,
               meshopt: bool = False) -> tuple[bytes, int]:
    """The file's bytes (``.glb`` when ``binary``, else ``.gltf`` with an embedded buffer) and
    the bytes of its animation data (as stored: compressed with ``meshopt``)."""
    doc, data = gltf_document(keys, name, offsets_m, meshopt)
    anim = doc.pop("_animation_bytes")
    if not binary:
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
        return json.dumps(doc, separators=(",", ":"), ensure_ascii=False).encode("utf-8"), anim
    text = json.dumps(doc, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    data += b"\0" * ((-len(data)) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    return (struct.pack("<III", _GLB_MAGIC, 2, total) + struct.pack("<II", len(text), _GLB_JSON) + text
            + struct.pack("<II", len(data), _GLB_BIN) + data), anim


def _binary_for(path) -> bool:
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise InvalidParameterError(f"{path}: the output must be a .glb or .gltf file")
    return suffix == ".glb"


def write_gltf(path, keys: EngineKeys, name: str, offsets_m: np.ndarray, meshopt: bool = False) -> tuple[int, int]:
    """Write ``keys`` to ``path`` (.glb or .gltf, atomically); returns (file bytes, animation bytes)."""
    data, anim = gltf_bytes(keys, name, offsets_m, _binary_for(path), meshopt)
    with atomic_writer(path, "wb") as f:
        f.write(data)
    return len(data), anim


def export_clip(clip, path, max_error_mm: float = 0.1, interpolation: str = "auto",
                shell_mm: float = ACL_SHELL_MM, meshopt: bool = False) -> Exported:
    """Export ``clip`` to ``path`` (.glb or .gltf) so that an engine plays it within ``max_error_mm``.

    ``interpolation``: ``"linear"``, ``"cubicspline"`` or ``"auto"`` (both; the smaller file is
    kept). ``meshopt``: compress the file with EXT_meshopt_compression, the keys made for its filters
    (checked as its decoders decode them; three.js, Babylon.js and gltfpack read it, not every
    engine does; needs ``mocodec[meshopt]``).
    """
    binary = _binary_for(path)
    choice = str(interpolation).lower()
    if choice not in INTERPOLATION_CHOICES:
        raise InvalidParameterError(f"interpolation must be one of {', '.join(INTERPOLATION_CHOICES)}, got {interpolation!r}")
    kinds = [LINEAR, CUBICSPLINE] if choice == "auto" else [choice.upper()]
    offsets = clip.skeleton.offsets * clip.unit.metres
    name = clip.name or "clip"
    best, tried = None, {}
    for kind in kinds:
        keys = engine_keys(clip, max_error_mm, kind, shell_mm, meshopt=meshopt)
        data, anim = gltf_bytes(keys, name, offsets, binary, meshopt)
        tried[keys.interpolation] = len(data)
        if best is None or len(data) < len(best[1]):
            best = (keys, data, anim)
    keys, data, anim = best
    with atomic_writer(path, "wb") as f:
        f.write(data)
    return Exported(Path(path), keys, len(data), anim, tried, meshopt)


def read_gltf(path) -> tuple[dict, bytes]:
    """The JSON and binary buffer of a .glb or embedded .gltf file (for tests and benchmarks)."""
    raw = Path(path).read_bytes()
    if raw[:4] == b"glTF":
        _, _, total = struct.unpack_from("<III", raw, 0)
        n, kind = struct.unpack_from("<II", raw, 12)
        doc = json.loads(raw[20:20 + n])
        off = 20 + n
        data = b""
        if off < total:
            m, _ = struct.unpack_from("<II", raw, off)
            data = raw[off + 8: off + 8 + m]
        return doc, data
    doc = json.loads(raw)
    uri = doc["buffers"][0].get("uri", "") if doc.get("buffers") else ""
    data = base64.b64decode(uri.split(",", 1)[1]) if uri.startswith("data:") else b""
    return doc, data
