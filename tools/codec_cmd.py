"""`mocodec encode`, `mocodec decode` and the container side of `mocodec info`."""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from ..codec.encoder import DEFAULT_METHOD, EncoderSettings, encode
from ..codec.errors import InvalidParameterError, MocodecError
from ..codec.keyframes import METHODS
from ..formats.atomic import refuse_overwrite_input
from ..formats.bvh import write_bvh
from ..formats.container import SUFFIX, Archive, write_archive
from ..formats.load import find_mocap_files
from .inputs import add_input_options, read_input
from .parallel import ProgressBar

__all__ = ["parse_length_mm", "add_parsers", "is_container", "pick_clip", "container_info", "format_container_info"]

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def parse_length_mm(text: str) -> float:
    """``"0.1"``, ``"0.1mm"``, ``"0.01cm"``, ``"1e-4m"`` -> millimetres (a bare number is mm)."""
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(mm|cm|m)?\s*", str(text))
    if not m:
        raise InvalidParameterError(f"cannot read {text!r} as a length: use a number with mm, cm or m (e.g. 0.1mm)")
    try:
        value = float(m.group(1))
    except ValueError:
        raise InvalidParameterError(f"cannot read {text!r} as a length: use a number with mm, cm or m (e.g. 0.1mm)") from None
    value *= {"mm": 1.0, None: 1.0, "cm": 10.0, "m": 1000.0}[m.group(2)]
    if not np.isfinite(value) or value <= 0:
        raise InvalidParameterError(f"the error bound must be positive, got {text!r}")
    return value


def is_container(path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == HDF5_SIGNATURE
    except OSError:
        return False


def settings_from_args(args) -> EncoderSettings:
    return EncoderSettings(
        max_error_mm=parse_length_mm(args.max_error),
        keyframes=args.keyframes,
        keyframe_ratio=args.keyframe_ratio,
        method=args.method,
        residuals=not args.no_residuals,
        chunk_frames=args.chunk_frames,
        effort=args.effort,
    )


def encode_row(clip, enc, seconds: float, source_bytes: int | None) -> dict:
    meta = enc.meta
    return {
        "clip": clip.name,
        "frames": clip.frame_count,
        "joints": clip.joint_count,
        "bytes": enc.size,
        "raw_bytes": enc.raw_bytes,
        "ratio": enc.raw_bytes / enc.size,
        "source_bytes": source_bytes,
        "keyframes": meta["keyframe_count"],
        "max_error_mm": meta["max_error_mm"],
        "worst_joint": meta["worst_joint"],
        "worst_frame": meta["worst_frame"],
        "encode_seconds": seconds,
    }


def cmd_encode(args) -> int:
    *given, out = args.paths
    if not given:
        raise InvalidParameterError("give at least one input file and then the output file")
    if Path(out).suffix.lower() != SUFFIX:
        raise InvalidParameterError(f"{out}: the output must be a {SUFFIX} file (the last path is the output)")
    # folders contribute their BVH and AMC files (C3D holds no skeleton); a file named is kept
    named = {str(Path(g)) for g in given}
    inputs = [p for p in find_mocap_files(given) if p.suffix.lower() != ".c3d" or str(p) in named]
    if not inputs:
        raise InvalidParameterError("no BVH or AMC files found in " + ", ".join(map(str, given)))
    refuse_overwrite_input(out, inputs)
    settings = settings_from_args(args)
    encoded, rows, skipped = [], [], []
    bar = ProgressBar(len(inputs), "encode", len(inputs) > 1 and sys.stderr.isatty())
    for path in inputs:
        try:
            clip = read_input(args, path)
            t = time.perf_counter()
            enc = encode(clip, settings, source={"file": Path(path).name, "bytes": Path(path).stat().st_size})
        except MocodecError as e:
            message = str(e) if str(path) in str(e) else f"{path}: {e}"  # every message names its file
            if not args.skip_bad:
                bar.close()
                e.args = (message + (" (--skip-bad encodes the other files and lists this one)" if len(inputs) > 1 else ""),)
                raise
            skipped.append({"file": str(path), "error": message})
            bar.update()
            continue
        rows.append(encode_row(clip, enc, time.perf_counter() - t, Path(path).stat().st_size))
        encoded.append(enc)
        bar.update()
    bar.close()
    if not encoded:
        raise InvalidParameterError(f"no input could be encoded ({len(skipped)} skipped; the first: {skipped[0]['error']})")
    write_archive(out, encoded)
    total = Path(out).stat().st_size
    if args.json:
        print(json.dumps({"output": str(out), "file_bytes": total, "clips": rows, "skipped": skipped}, indent=2))
        return 0
    for s in skipped:
        print(f"skipped {s['error']}", file=sys.stderr)
    for r in rows:
        print(f"{r['clip']}: {r['frames']} frames, {r['bytes']:,} bytes, ratio {r['ratio']:.1f}:1 against raw float32 "
              f"({r['source_bytes'] / r['bytes']:.1f}:1 against the source file), {r['keyframes']} keyframes, "
              f"worst error {r['max_error_mm']:.4f} mm ({r['worst_joint']}, frame {r['worst_frame']}) "
              f"within {settings.max_error_mm:g} mm, {r['encode_seconds']:.2f} s")
    print(f"wrote {out} ({total:,} bytes, {len(rows)} clip{'s' if len(rows) != 1 else ''}"
          f"{f'; {len(skipped)} file(s) skipped' if skipped else ''})")
    return 0


def parse_frames(text: str | None):
    if text is None:
        return 0, None
    m = re.fullmatch(r"\s*(-?\d*)\s*:\s*(-?\d*)\s*", text)
    if not m:
        raise InvalidParameterError(f"--frames {text!r}: use A:B (frame indices, B excluded; either may be left out)")
    a = int(m.group(1)) if m.group(1) else 0
    b = int(m.group(2)) if m.group(2) else None
    return a, b


def pick_clip(archive: Archive, name: str | None) -> str:
    """The clip ``name``, or the archive's only clip; an error naming the choices otherwise."""
    if name is not None:
        return name
    if len(archive.names) == 1:
        return archive.names[0]
    raise InvalidParameterError(f"{archive.path} holds {len(archive.names)} clips; choose one with --clip "
                                f"({', '.join(archive.names[:8])}{', ...' if len(archive.names) > 8 else ''})")


def cmd_decode(args) -> int:
    src, out = args.input, args.output
    if not Path(out).exists() and Path(out).suffix == "":  # a new folder, for every clip
        Archive(src).close()  # a bad input fails before anything is made
        Path(out).mkdir(parents=True)
    if Path(out).is_dir():
        return _decode_all(src, Path(out), args)
    refuse_overwrite_input(out, [src])
    if Path(out).suffix.lower() != ".bvh":
        raise InvalidParameterError(f"{out}: decode writes BVH; give an output ending in .bvh, or a folder for every clip")
    a, b = parse_frames(args.frames)
    t = time.perf_counter()
    with Archive(src) as arc:
        name = pick_clip(arc, args.clip)
        clip = arc.decode(name, a, b)
    seconds = time.perf_counter() - t
    write_bvh(clip, out)
    row = {"clip": name, "output": str(out), "frames": clip.frame_count, "decode_seconds": seconds}
    if args.json:
        print(json.dumps(row, indent=2))
    else:
        print(f"{name}: decoded {clip.frame_count} frames in {seconds:.3f} s, wrote {out}")
    return 0


def _decode_all(src, folder: Path, args) -> int:
    """Every clip of ``src`` (or the one --clip names) as ``folder/<clip>.bvh``."""
    a, b = parse_frames(args.frames)
    rows = []
    with Archive(src) as arc:
        names = [args.clip] if args.clip else arc.names
        for name in names:
            out = folder / f"{name}.bvh"
            refuse_overwrite_input(out, [src])
            t = time.perf_counter()
            clip = arc.decode(name, a, b)
            seconds = time.perf_counter() - t
            write_bvh(clip, out)
            rows.append({"clip": name, "output": str(out), "frames": clip.frame_count, "decode_seconds": seconds})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(f"{r['clip']}: decoded {r['frames']} frames in {r['decode_seconds']:.3f} s, wrote {r['output']}")
    return 0


def container_info(path) -> dict:
    import os

    with Archive(path) as arc:
        clips = [arc.info(n) | {"stored_name": n} for n in arc.names]
        shared = arc.shared_bytes()
        catalog = arc.catalog_bytes
    size = os.path.getsize(path)
    payload = sum(c["bytes"] for c in clips)
    for c in clips:
        c["ratio"] = c["frame_count"] * c["joint_count"] * 28 / c["bytes"]
    return {"path": str(path), "file_bytes": size, "payload_bytes": payload, "shared_bytes": shared,
            "catalog_bytes": catalog, "clips": clips}


def format_container_info(info: dict) -> str:
    sh = info["shared_bytes"]
    shared = sum(sh.values())
    parts = [f"{sh['skeletons']:,} shared skeletons" if sh["skeletons"] else "",
             f"{sh['dictionary']:,} zstd dictionary" if sh["dictionary"] else "",
             f"{info['catalog_bytes']:,} catalog"]
    parts = ", ".join(p for p in parts if p)
    rest = info["file_bytes"] - info["payload_bytes"] - shared - info["catalog_bytes"]
    lines = [f"{info['path']}: {len(info['clips'])} clip(s), {info['file_bytes']:,} bytes "
             f"({parts}, {rest:,} HDF5 structure and attributes)"]
    for c in info["clips"]:
        s = (c.get("config") or {}).get("settings", {})
        lines.append(f"  {c['stored_name']}: {c['frame_count']} frames, {c['joint_count']} joints, {c['bytes']:,} bytes, "
                     f"ratio {c['ratio']:.1f}:1, {c['keyframe_count']} keyframes, {c['chunk_count']} chunks, "
                     f"worst error {c['max_error_mm']:.4f} mm (bound {s.get('max_error_mm', '?')} mm, "
                     f"method {s.get('method', '?')}{', keyframes only' if not c['residuals'] else ''})")
    return "\n".join(lines)


def add_parsers(sub) -> None:
    p = sub.add_parser("encode", help="compress mocap files into a .mch5 file under an error bound",
                       description="Compress BVH or ASF/AMC clips into one .mch5 file. Every joint of every frame "
                                   "is guaranteed within the error bound (ACL's metric: virtual vertices 3 cm "
                                   "along each joint's axes, object space).")
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="input files or folders (searched for BVH and AMC), then the output .mch5; several clips make an archive")
    p.add_argument("--max-error", default="0.1mm", metavar="VALUE[mm|cm|m]",
                   help="the error bound (default: 0.1mm, ACL's 0.01 cm target; a bare number is mm)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--keyframes", type=int, default=None, metavar="N",
                   help="number of keyframes (default: the encoder picks the count that makes the file smallest)")
    g.add_argument("--keyframe-ratio", type=float, default=None, metavar="R", help="keyframes as a fraction of frames, 0 < R <= 1")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help=f"keyframe selector (default: {DEFAULT_METHOD})")
    p.add_argument("--no-residuals", action="store_true",
                   help="keyframes only, as an engine that interpolates keys receives them: the bound is met by "
                        "keyframe placement alone (default: keyframes plus residuals; from a bound of 0.25 mm "
                        "up the encoder keeps keyframes only where that is smaller)")
    p.add_argument("--chunk-frames", type=int, default=256, metavar="N",
                   help="frames per chunk, the unit of random access (default: 256)")
    p.add_argument("--effort", choices=["default", "high"], default="default",
                   help="'high' also grows each joint's step while the bound holds (or can be mended) and "
                        "compresses at zstd level 15 instead of 9: about 6 %% smaller, 20 to 35 times slower to "
                        "encode, 5 %% slower to decode (default: default)")
    p.add_argument("--skip-bad", action="store_true",
                   help="skip an input that cannot be read or encoded, name it with its error, and write the "
                        "rest (default: stop at the first one and write nothing)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_input_options(p)
    p.set_defaults(run=cmd_encode)

    p = sub.add_parser("decode", help="decode a .mch5 clip (or a frame range) to BVH",
                       description="Decode a clip of a .mch5 file, whole or a frame range, to BVH with the source's "
                                   "skeleton and channel layout.")
    p.add_argument("input", metavar="IN.mch5")
    p.add_argument("output", metavar="OUT.bvh|DIR",
                   help="a BVH file, or a folder to get every clip as <clip>.bvh (a name with no suffix that does "
                        "not exist yet is made as a folder)")
    p.add_argument("--clip", default=None, metavar="NAME",
                   help="which clip of an archive (default: the only one; every clip when the output is a folder)")
    p.add_argument("--frames", default=None, metavar="A:B", help="frames A to B-1 (default: all)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=cmd_decode)
