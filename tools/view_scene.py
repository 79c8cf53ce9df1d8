"""What `mocodec view` shows: figures (one motion each, as world points per frame) grouped by the
source clip they are compared with, the keyframes, and the per-frame error against the source.

A group holds one source clip (or, for a .mch5 file whose source is not beside it, the decoded
clip alone) and the figures compared with it: the motion mocodec decodes (encoded here, or read
from .mch5 files), and the motion an engine computes from the glTF keys `mocodec export` would
write (made when the page first asks for it: it takes a few seconds on a long clip). Points are
world positions in metres, joints then end sites, computed here (the page does no kinematics).
"""

from __future__ import annotations

import base64
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..codec import quat
from ..codec.clip import Clip
from ..codec.decoder import ClipDecoder
from ..codec.encoder import DEFAULT_METHOD, EncoderSettings, encode
from ..codec.engine import LINEAR, engine_keys, evaluate_tracks
from ..codec.errors import InvalidParameterError
from ..codec.keyframes import insertion_order
from ..codec.kinematics import forward_kinematics
from ..codec.metrics import ACL_SHELL_MM, shell_from_world, vertex_names
from ..codec.units import UNITS
from ..formats.atomic import is_source, source_record
from ..formats.container import Archive
from ..formats.load import load_clip
from ..formats.names import name_problem, shown
from .codec_cmd import is_container, pick_clip
from .inputs import read_input

__all__ = ["Figure", "Group", "Scene", "build_scene", "world_motion", "errors_against", "STRIP_DEFAULT"]

STRIP_DEFAULT = 8  # keyframes in the strip
SHELL_M = ACL_SHELL_MM / 1000.0


@dataclass
class Motion:
    """World rotations ``(T, J, 4)`` of the joints and world points ``(T, J + E, 3)`` (joints, then
    end sites), metres."""

    rotations: np.ndarray
    points: np.ndarray


def world_motion(clip: Clip) -> Motion:
    """A clip's world motion in metres."""
    m = clip.unit.metres
    return _world(clip.skeleton, clip.rotations, clip.translations * m, clip.skeleton.end_site_offsets * m)


def _world(skeleton, rotations, translations_m, end_offsets_m) -> Motion:
    wr, wp = forward_kinematics(skeleton, rotations, translations_m)
    par = skeleton.end_site_parents
    if par.size:
        tips = wp[:, par] + quat.rotate(wr[:, par], np.broadcast_to(end_offsets_m, (wp.shape[0],) + end_offsets_m.shape))
        wp = np.concatenate([wp, tips], axis=1)
    return Motion(wr, wp)


def errors_against(ref: Motion, other: Motion) -> dict:
    """Per frame, in mm: the worst joint on ACL's shell metric (virtual vertices 3 cm along each
    joint's axes) and the worst joint or end-site position, and where they are (point indices)."""
    J = ref.rotations.shape[1]
    shell = shell_from_world(ref.rotations, ref.points[:, :J], other.rotations, other.points[:, :J], SHELL_M)
    pos = np.linalg.norm(ref.points - other.points, axis=-1)
    return {"shell_mm": shell.max(axis=1) * 1000.0, "shell_at": shell.argmax(axis=1),
            "position_mm": pos.max(axis=1) * 1000.0, "position_at": pos.argmax(axis=1)}


@dataclass
class Figure:
    """One motion on the stage. ``kind``: "source", "decoded" or "engine"; ``data`` is filled by
    `Scene.figure_data` (the engine's when first asked for)."""

    id: int
    group: int
    kind: str
    label: str
    detail: str = ""
    data: dict | None = None
    make: object = None  # for a figure made on demand: a function returning its data


@dataclass
class Group:
    """A source clip and what is compared with it."""

    id: int
    title: str
    clip: Clip  # the reference: the source, or the decoded clip when no source was found
    motion: Motion
    bound_mm: float
    source_path: Path | None
    figures: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    strip: list = field(default_factory=list)


class Scene:
    """Groups and figures, and their JSON for the page."""

    def __init__(self, groups: list[Group], compare: str = "decode", interpolation: str = LINEAR):
        self.groups = groups
        self.figures = [f for g in groups for f in g.figures]
        self.compare = compare
        self.interpolation = interpolation
        self._lock = threading.Lock()

    def scene_json(self) -> dict:
        out = []
        for g in self.groups:
            names = vertex_names(g.clip.skeleton)
            sk = g.clip.skeleton
            parents = sk.parents.tolist() + sk.end_site_parents.tolist()
            out.append({
                "id": g.id, "title": g.title, "fps": g.clip.fps, "frame_count": g.clip.frame_count,
                "names": names, "parents": parents, "bound_mm": g.bound_mm, "notes": g.notes,
                "strip": g.strip, "strip_method": DEFAULT_METHOD, **_layout(g.motion.points, parents),
                "figures": [{"id": f.id, "kind": f.kind, "label": f.label, "detail": f.detail, "source": "file",
                             "ready": f.data is not None} for f in g.figures],
            })
        return {"groups": out, "compare": self.compare, "shell_mm": ACL_SHELL_MM}

    def figure_data(self, fid: int) -> dict:
        f = self.figures[fid]
        with self._lock:  # one engine-key search at a time; the others wait for it
            if f.data is None:
                f.data = f.make()
                f.detail = f.data["detail"]
        return f.data


def _layout(points: np.ndarray, parents: np.ndarray) -> dict:
    """Where the page puts figures and what it draws: the ground height, the side-by-side axis
    (horizontal, across the direction the figure travels, so that figures walking side by side
    do not run into each other), the spacing between figures, the figure's height, its centre
    and the point the camera follows (metres); and the links that are no bones: a parent-child
    distance that changes by more than 10 cm (a root left at the origin while the hips walk off,
    as game rigs have) is not drawn."""
    T, V = points.shape[:2]
    par = np.asarray(parents)
    link = np.linalg.norm(points[:, np.maximum(par, 0)] - points, axis=-1)
    loose = np.nonzero((par >= 0) & (np.ptp(link, axis=0) > 0.10))[0]
    middle = points.mean(axis=1)  # (T, 3): the figure's centroid
    # the point that follows the centroid best (the hips, usually): the camera follows it
    anchor = int(np.argmin(np.linalg.norm(points[..., [0, 2]] - middle[:, None, [0, 2]], axis=-1).mean(axis=0)))
    ground = float(points[..., 1].min())
    travel = middle[-1, [0, 2]] - middle[0, [0, 2]]
    if np.hypot(*travel) < 0.3:  # in place: the principal direction of its wandering, or +z
        d = middle[:, [0, 2]] - middle[:, [0, 2]].mean(axis=0)
        w, v = np.linalg.eigh(d.T @ d)
        travel = v[:, 1] if w[1] > 0.05 ** 2 * T else np.array([0.0, 1.0])
    travel = travel / np.hypot(*travel)
    side = np.array([travel[1], -travel[0]])  # (x, z): screen right for a camera the figure walks towards
    across = (points[..., 0] - middle[:, None, 0]) * side[0] + (points[..., 2] - middle[:, None, 2]) * side[1]
    shown = np.setdiff1d(np.arange(V), loose)  # a loose root may be anywhere: not part of the figure
    across = across[:, shown]
    width = float(np.percentile(across.max(axis=1) - across.min(axis=1), 95))
    height = float(np.percentile(points[:, shown, 1].max(axis=1) - ground, 95))
    return {"ground_y": ground, "travel": travel.tolist(), "side": side.tolist(), "anchor": anchor,
            "spacing": max(0.7, width + 0.45), "height": max(0.3, height), "loose": loose.tolist(),
            "centre": middle[:, [0, 2]].mean(axis=0).tolist()}


def _points_b64(points: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(points, dtype="<f4").tobytes()).decode("ascii")


def _figure_json(motion: Motion, ref: Motion | None, keys=None, key_counts=None, detail="", **extra) -> dict:
    d = {"points": _points_b64(motion.points), "frame_count": int(motion.points.shape[0]),
         "point_count": int(motion.points.shape[1]), "detail": detail, "keys": keys, "key_counts": key_counts,
         "errors": None, **extra}
    if ref is not None:
        e = errors_against(ref, motion)
        d["errors"] = {k: [round(float(x), 6) for x in v] if k.endswith("_mm") else v.tolist() for k, v in e.items()}
        d["max_shell_mm"] = float(e["shell_mm"].max())
        d["max_position_mm"] = float(e["position_mm"].max())
    return d


# -- reading the inputs ----------------------------------------------------------------------------

def _strip(clip: Clip, count: int) -> list[int]:
    """The strip's keyframes: the first ``count`` picks of the encoder's keyframe selector, in
    time order (the frames the selector ranks most telling)."""
    n = min(count, clip.frame_count)
    if n <= 0:
        return []
    if clip.frame_count < 3:
        return list(range(n))
    return sorted(int(k) for k in insertion_order(clip, max(2, n), DEFAULT_METHOD))[:n]


def _source_beside(path: Path, meta: dict, args):
    """The clip a .mch5 clip was encoded from, when its file (by the name the .mch5 records) is
    beside it and is that file (`atomic.is_source`); else (None, a note saying why not)."""
    source = meta.get("source")
    name = source.get("file") if isinstance(source, dict) else None
    if not isinstance(name, str) or not name:
        return None, "the file does not name its source; showing the decoded motion alone"
    # a name read from the file: a plain file name in the same folder, nothing else; printed escaped
    if name_problem(name) or name != Path(name).name:
        return None, f"its recorded source name {shown(name)!r} is not a plain file name; showing the decoded motion alone"
    candidate = path.parent / name
    if not candidate.is_file():
        return None, f"its source {shown(name)} is not beside it; showing the decoded motion alone"
    if not is_source(candidate, source):  # name, size and (where recorded) SHA-256, as decode checks
        return None, (f"{shown(name)} beside it is not the file it was encoded from (its size or SHA-256 is another); "
                      "showing the decoded motion alone")
    # read it as it was read for encoding: the clip's rate (AMC stores none) and unit
    if candidate.suffix.lower() == ".amc":
        return load_clip(candidate, asf=args.asf, fps=1.0 / float(meta["frame_time"])), None
    unit = (meta.get("unit") or {}).get("name")
    return load_clip(candidate, units=unit if unit in UNITS else None), None


def _mismatch(source: Clip, decoded: Clip) -> str | None:
    """Why ``source`` is not the clip ``decoded`` was encoded from, or None."""
    if source.frame_count != decoded.frame_count:
        return f"it has {source.frame_count} frames, the clip {decoded.frame_count}"
    if tuple(source.skeleton.names) != tuple(decoded.skeleton.names):
        return "its skeleton is another"
    return None


def build_scene(args, files, bound_mm: float | None, strip: int = STRIP_DEFAULT, compare: str = "decode",
                interpolation: str = LINEAR, say=print) -> Scene:
    """Read every input (errors before anything is served), encode the mocap files, find the
    .mch5 files' sources. ``bound_mm``: for mocap files (None: 0.1 mm); a .mch5 file's bound is
    the one it was encoded with unless given."""
    groups: list[Group] = []
    by_source: dict = {}
    ids = iter(range(10 ** 9))
    encoded: set = set()  # groups whose source was encoded here

    def group_for(title, clip, bound, source_path):
        key = None if source_path is None else source_path.resolve()
        if key is not None and key in by_source:
            return by_source[key], False
        g = Group(len(groups), title, clip, world_motion(clip), bound, source_path)
        g.strip = _strip(clip, strip)
        groups.append(g)
        if key is not None:
            by_source[key] = g
            g.figures.append(Figure(next(ids), g.id, "source", f"source: {source_path.name}",
                                    f"{clip.frame_count} frames at {clip.fps:g} Hz, {clip.joint_count} joints"))
            g.figures[-1].data = _figure_json(g.motion, None)
        return g, True

    for path in map(Path, files):
        if is_container(path) or path.suffix.lower() == ".mch5":  # Archive says what is wrong with a broken one
            with Archive(path) as arc:
                name = pick_clip(arc, args.clip)
                info = arc.info(name)
                decoded = arc.decode(name)
                keys = arc.keyframes(name).tolist()
                meta = arc.decoder(name).meta
            src, note = _source_beside(path, meta, args)
            if src is not None and (why := _mismatch(src, decoded)):
                note = f"{shown(meta['source']['file'])} beside it does not match: {why}; showing the decoded motion alone"
                src = None
            settings_bound = (info.get("config") or {}).get("settings", {}).get("max_error_mm")
            bound = bound_mm if bound_mm is not None else float(settings_bound or meta.get("max_error_mm") or 0.1)
            if src is None:
                g, _ = group_for(f"{path.name}: {name}", decoded, bound, None)
                ref = None
            else:
                g, _ = group_for(f"{path.name}: {name}", src, bound, path.parent / meta["source"]["file"])
                ref = g.motion
            if note:
                g.notes.append(f"{path.name}: {note}")
            detail = (f"{info['bytes']:,} bytes, {len(keys)} of {decoded.frame_count} frames keyed, "
                      f"encoded within {float(settings_bound or bound):g} mm")
            fig = Figure(next(ids), g.id, "decoded", f"decoded {path.name}", detail)
            fig.data = _figure_json(world_motion(decoded), ref, keys=keys, detail=detail, bytes=info["bytes"])
            g.figures.append(fig)
            say(f"{path}: clip {name!r}, {decoded.frame_count} frames" + (f" ({note})" if note else ", with its source"))
        else:
            if args.clip is not None:
                raise InvalidParameterError(f"{path}: --clip applies to .mch5 files only (a mocap file holds one clip)")
            clip = read_input(args, path)
            bound = 0.1 if bound_mm is None else bound_mm
            g, _ = group_for(path.name, clip, bound, path)
            if g.id in encoded:
                continue  # the same file twice
            encoded.add(g.id)
            t = time.perf_counter()
            enc = encode(clip, EncoderSettings(max_error_mm=bound), source=source_record(path))
            seconds = time.perf_counter() - t
            dec = ClipDecoder(enc.frames[0], what=str(path))  # the bytes a .mch5 file would hold
            decoded = dec.decode(enc.frames[1:])
            keys = dec.keyframes(enc.frames[1:]).tolist()
            detail = (f"{enc.size:,} bytes ({enc.raw_bytes / enc.size:.1f}:1 against float32), "
                      f"{len(keys)} of {clip.frame_count} frames keyed, within {bound:g} mm")
            fig = Figure(next(ids), g.id, "decoded", "mocodec decode", detail)
            fig.data = _figure_json(world_motion(decoded), g.motion, keys=keys, detail=detail, bytes=enc.size)
            g.figures.append(fig)
            say(f"{path}: {clip.frame_count} frames, encoded within {bound:g} mm in {seconds:.2f} s: {enc.size:,} bytes, "
                f"{len(keys)} keyframes")
    for g in groups:
        fig = Figure(next(ids), g.id, "engine", "glTF engine keys", f"{interpolation} keys within {g.bound_mm:g} mm: made when first shown")
        fig.make = _engine_maker(g, interpolation)
        g.figures.append(fig)
    for n, f in enumerate(f for g in groups for f in g.figures):
        f.id = n
    return Scene(groups, compare, interpolation)


def _engine_maker(g: Group, interpolation: str):
    def make() -> dict:
        clip = g.clip
        t = time.perf_counter()
        keys = engine_keys(clip, g.bound_mm, interpolation)
        seconds = time.perf_counter() - t
        rot, tr = evaluate_tracks(keys)  # what three.js computes from the keys
        motion = _world(clip.skeleton, rot, tr, keys.end_site_offsets)
        counts = np.zeros(clip.frame_count, dtype=np.int64)
        for track in keys.tracks:
            frames = np.rint(track.times.astype(np.float64) * keys.fps).astype(np.int64)
            np.add.at(counts, np.clip(frames, 0, clip.frame_count - 1), 1)
        detail = (f"{keys.interpolation}: {keys.key_count:,} keys on {len(keys.tracks)} tracks, "
                  f"{keys.animation_bytes():,} animation bytes, within {g.bound_mm:g} mm (made in {seconds:.1f} s)")
        return _figure_json(motion, g.motion, key_counts=counts.tolist(), detail=detail, track_count=len(keys.tracks),
                            bytes=keys.animation_bytes(), interpolation=keys.interpolation)

    return make
