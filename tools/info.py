"""`mocodec info`: what a mocap file holds."""

from __future__ import annotations

from ..codec.clip import Clip
from ..codec.kinematics import skeleton_height
from ..formats.container import shown

__all__ = ["clip_info", "format_clip_info", "markers_info", "format_markers_info"]


def clip_info(clip: Clip, path: str = "", source=None) -> dict:
    """A JSON-ready description of a clip: skeleton, timing, units and track statistics, and
    with ``source`` (`formats.load.Source`) what was chosen to read it: an AMC's ASF file and how
    it was found (``asf``, ``asf_found``; None for other formats)."""
    sk = clip.skeleton
    rot_const, tr_const = clip.constant_tracks()
    has_rot = [bool(o) for o in sk.rotation_orders]
    has_pos = sk.has_position
    height = skeleton_height(sk)
    return {
        "path": path,
        "name": clip.name,
        "frame_count": clip.frame_count,
        "fps": clip.fps,
        "exact_fps": clip.exact_fps,
        "frame_time": clip.frame_time,
        "duration_s": clip.duration,
        "units": clip.unit.name,
        "metres_per_unit": clip.unit.metres,
        "units_guessed": clip.unit_guessed,
        "height_m": height * clip.unit.metres,
        "joint_count": sk.joint_count,
        "depth": int(sk.depth.max()),
        "end_site_count": int(sk.end_site_parents.size),
        "root": [sk.names[j] for j in range(sk.joint_count) if sk.parents[j] < 0],
        "channel_count": sk.channel_count,
        "rotation_orders": sorted(set(o for o in sk.rotation_orders if o)),
        "rotation_tracks": int(sum(has_rot)),
        "constant_rotation_tracks": int(sum(1 for j in range(sk.joint_count) if has_rot[j] and rot_const[j])),
        "translation_tracks": int(has_pos.sum()),
        "constant_translation_tracks": int((has_pos & tr_const).sum()),
        "asf": None if source is None or source.skeleton is None else str(source.skeleton),
        "asf_found": None if source is None else source.skeleton_found,
        "read_with": [] if source is None else source.describe(),
    }


def format_clip_info(info: dict) -> str:
    unit_note = " (guessed from the skeleton's height; pass --units to set it)" if info["units_guessed"] else ""
    rate = f"{info['fps']:g} Hz"
    if abs(info["exact_fps"] - info["fps"]) > 1e-9:
        rate += f" (file says {info['exact_fps']:.8g} Hz, frame time {info['frame_time']:.10g} s)"
    lines = [
        f"{info['path'] or shown(info['name'])}",
        *(f"  {shown(line, 200)}" for line in info.get("read_with", [])),  # the ASF an AMC was read with
        f"  frames      {info['frame_count']} at {rate}, {info['duration_s']:.3f} s",
        f"  skeleton    {info['joint_count']} joints, depth {info['depth']}, {info['end_site_count']} end sites, "
        f"root {', '.join(shown(r) for r in info['root'])}",
        f"  units       {info['units']} = {info['metres_per_unit']:g} m{unit_note}; height {info['height_m']:.2f} m",
        f"  channels    {info['channel_count']} (rotation orders {', '.join(info['rotation_orders']) or '-'})",
        f"  tracks      {info['rotation_tracks']} rotation ({info['constant_rotation_tracks']} constant), "
        f"{info['translation_tracks']} translation ({info['constant_translation_tracks']} constant)",
    ]
    return "\n".join(lines)


def markers_info(markers, path: str = "") -> dict:
    """A JSON-ready description of a marker clip (C3D)."""
    return {
        "path": path,
        "name": markers.name,
        "kind": "markers",
        "frame_count": markers.frame_count,
        "fps": markers.fps,
        "exact_fps": 1.0 / markers.frame_time,
        "duration_s": (markers.frame_count - 1) / markers.fps,
        "units": markers.unit.name,
        "marker_count": markers.marker_count,
        "labels": list(markers.labels),
        "missing_fraction": markers.missing_fraction,
    }


def format_markers_info(info: dict) -> str:
    return "\n".join([
        f"{info['path'] or shown(info['name'])}",
        f"  frames      {info['frame_count']} at {info['fps']:g} Hz, {info['duration_s']:.3f} s",
        f"  markers     {info['marker_count']} (no skeleton), e.g. {', '.join(shown(x) for x in info['labels'][:4])}",
        f"  units       {info['units']}",
        f"  missing     {100 * info['missing_fraction']:.1f} % of marker samples",
    ])
