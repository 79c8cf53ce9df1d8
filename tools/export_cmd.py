"""`mocodec export`: a clip as glTF 2.0 that engines play within the error bound."""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..codec.errors import InvalidParameterError
from ..formats.atomic import refuse_overwrite_input
from ..formats.container import Archive
from ..formats.gltf import INTERPOLATION_CHOICES, SUFFIXES, Exported, export_clip, write_gltf
from .codec_cmd import pick_clip, is_container, parse_length_mm
from .inputs import add_input_options, read_input

__all__ = ["add_parser", "cmd_export", "read_clip"]


def read_clip(args, path, clip_name: str | None):
    """The clip to export: a .mch5 file's clip (decoded), or a mocap file as the project reads it."""
    if is_container(path):
        with Archive(path) as arc:
            return arc.decode(pick_clip(arc, clip_name))
    if clip_name is not None:
        raise InvalidParameterError(f"{path}: --clip applies to .mch5 files only (a mocap file holds one clip)")
    return read_input(args, path)


def cmd_export(args) -> int:
    src, out = args.input, args.output
    if Path(out).suffix.lower() not in SUFFIXES:
        raise InvalidParameterError(f"{out}: the output must end in .glb (binary) or .gltf (JSON, buffer embedded)")
    inputs = [src] + ([args.asf] if getattr(args, "asf", None) else [])
    refuse_overwrite_input(out, inputs)
    bound = parse_length_mm(args.max_error)
    t = time.perf_counter()
    if args.tier is not None:
        clip, result, bound = _export_tier(args, src, out)
    else:
        clip = read_clip(args, src, args.clip)
        t = time.perf_counter()
        result = export_clip(clip, out, bound, args.interpolation, meshopt=args.meshopt)
    seconds = time.perf_counter() - t
    row = {"clip": clip.name, "input": str(src), **result.to_dict(), "export_seconds": seconds,
           "raw_animation_bytes": raw_animation_bytes(clip)}
    if args.json:  # a figure not measured (a stored tier's float32 error) is null, not NaN
        print(json.dumps({k: None if isinstance(v, float) and v != v else v for k, v in row.items()}, indent=2))
        return 0
    k = result.keys
    other = {i: b for i, b in result.tried.items() if i != k.interpolation}
    also = "".join(f"; {i} would be {b:,} bytes" for i, b in other.items())
    print(f"{clip.name}: wrote {out} ({result.file_bytes:,} bytes, of which animation {result.animation_bytes:,}; "
          f"per-frame float32 keys would take {row['raw_animation_bytes']:,}{also})")
    print(f"  {k.interpolation}: {k.key_count:,} keys on {len(k.tracks)} tracks "
          f"({row['short_tracks']} rotation tracks as normalized shorts), {k.frame_count} frames at {k.fps:g} Hz")
    also32 = "" if k.reached_float32_mm != k.reached_float32_mm else f"; {k.reached_float32_mm:.4f} mm computed in float32"
    stored = f", tier {args.tier}'s keys as stored" if args.tier is not None else ""
    print(f"  engine error at most {k.reached_mm:.4f} mm ({k.worst_point}, frame {k.worst_frame}{also32}) within "
          f"{bound:g} mm{stored}, in {seconds:.2f} s")
    return 0


def _export_tier(args, src, out):
    """A stored tier's keys as they are (SPEC 10; read from tiers 0..K only): no new keys are
    chosen, so the file holds the tier's bound as the encoder checked it."""
    if not is_container(src):
        raise InvalidParameterError(f"{src}: --tier applies to .mch5 files whose clips were encoded with --tiers")
    if args.interpolation not in ("auto", "linear"):
        raise InvalidParameterError("--tier exports the stored LINEAR keys; --interpolation cubicspline does not apply")
    with Archive(src) as arc:
        name = pick_clip(arc, args.clip)
        bounds = arc.tiers(name)
        keys = arc.keyset(name, args.tier)
        clip = arc.decode(name, tier=args.tier)  # the skeleton, unit and frame count, from tiers 0..K too
        dec = arc.decoder(name)
        tier = dec.tiers[args.tier]
        frame_count = dec.frame_count
    engine = keys.engine_keys(frame_count, max_error_mm=bounds[args.tier],
                              reached_mm=float(tier.get("reached_mm", float("nan"))),
                              worst_point=str(tier.get("worst_point", "")), worst_frame=int(tier.get("worst_frame", -1)))
    file_bytes, anim = write_gltf(out, engine, name, clip.skeleton.offsets * clip.unit.metres, args.meshopt)
    return clip, Exported(Path(out), engine, file_bytes, anim, {engine.interpolation: file_bytes}, args.meshopt), bounds[args.tier]


def raw_animation_bytes(clip) -> int:
    """Bytes of the plain export: one float32 key per frame on every joint's rotation and on every
    position channel's translation, and the key times."""
    positions = int(clip.skeleton.has_position.sum())
    return clip.frame_count * (4 + 16 * clip.joint_count + 12 * positions)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export", help="write a clip as glTF 2.0 (.glb/.gltf) that engines play within the error bound",
        description="Write a clip as glTF 2.0: the skeleton as a node hierarchy with a skin and a small bone mesh, "
                    "and one animation whose keys (per joint and channel) are chosen so that the motion an engine "
                    "computes from them (three.js's arithmetic, and again all in float32) is within the bound at "
                    "every source frame, on ACL's metric (virtual vertices 3 cm along each joint's axes) and on "
                    "the position of every joint and end site. Lengths in metres, the source's axes kept (Y up). "
                    "The bound is measured against the motion read: for a .mch5 file, its decoded clip.")
    p.add_argument("input", metavar="IN", help="a .mch5 file, or a mocap file (BVH, ASF/AMC)")
    p.add_argument("output", metavar="OUT.glb|OUT.gltf",
                   help=".glb (one binary file) or .gltf (JSON with the buffer embedded as base64)")
    p.add_argument("--clip", default=None, metavar="NAME", help="which clip of a .mch5 archive (default: the only one)")
    p.add_argument("--max-error", default="0.1mm", metavar="VALUE[mm|cm|m]",
                   help="the error bound in the engine (default: 0.1mm; a bare number is mm)")
    p.add_argument("--interpolation", choices=INTERPOLATION_CHOICES, default="auto",
                   help="glTF keyframe interpolation: linear (slerp/lerp), cubicspline (Hermite with tangents), "
                        "or auto: both, keeping the smaller file (default: auto)")
    p.add_argument("--meshopt", action="store_true",
                   help="compress the buffer with EXT_meshopt_compression, keys made for its quaternion and "
                        "exponential filters (the bound is checked on what its decoders give): under half the "
                        "animation bytes; three.js, Babylon.js and gltfpack read it, not every "
                        "engine does (default: off, core glTF 2.0 that every engine reads; needs pip install "
                        "'mocodec[meshopt]')")
    p.add_argument("--tier", type=int, default=None, metavar="K",
                   help="of a .mch5 clip encoded with --tiers: write tier K's stored keys as they are (0 the "
                        "coarsest; reads only tiers 0..K), holding that tier's bound; --max-error is then unused "
                        "(default: choose keys for --max-error from the decoded clip)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_input_options(p)
    p.set_defaults(run=cmd_export)
