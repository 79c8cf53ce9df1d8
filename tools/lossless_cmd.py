"""`mocodec encode --lossless` and `mocodec restore`: source files kept byte for byte."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from ..codec.errors import InvalidParameterError, MocodecError
from ..formats.acclaim import find_asf
from ..formats.atomic import refuse_overwrite_input, write_new
from ..formats.container import SUFFIX, Archive, write_archive
from ..formats.lossless import TextFile, check_relative, encode_source, relative_names
from .parallel import ProgressBar

__all__ = ["encode_lossless", "add_parsers", "LOSSLESS_SUFFIXES"]

LOSSLESS_SUFFIXES = (".bvh", ".amc", ".asf")
# options of `encode` that shape a lossy encoding only; with --lossless they must keep their defaults
_LOSSY_ONLY = {"max_error": "0.1mm", "keyframes": None, "keyframe_ratio": None, "no_residuals": False, "effort": "default"}


def _sources(given: list, asf) -> list[Path]:
    """The files to keep: files named (any), and the BVH, AMC and ASF files inside folders
    named; each AMC's ASF joins them (once, however many AMCs share it)."""
    out: list[Path] = []
    for g in given:
        p = Path(g)
        if p.is_dir():
            out.extend(sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in LOSSLESS_SUFFIXES))
        elif p.is_file():
            out.append(p)
        else:
            raise InvalidParameterError(f"{p}: no such file or folder")
    for p in list(out):
        if p.suffix.lower() == ".amc":
            try:
                out.append(Path(asf) if asf else find_asf(p))
            except MocodecError:
                pass  # no skeleton: the AMC is kept as text (encode_source says why)
    seen, unique = set(), []
    for p in out:
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def encode_lossless(args) -> int:
    """`mocodec encode IN... OUT --lossless`."""
    *given, out = args.paths
    if not given:
        raise InvalidParameterError("give at least one input file or folder and then the output file")
    if Path(out).suffix.lower() != SUFFIX:
        raise InvalidParameterError(f"{out}: the output must be a {SUFFIX} file (the last path is the output)")
    for key, default in _LOSSY_ONLY.items():
        if getattr(args, key, default) != default:
            raise InvalidParameterError(f"--{key.replace('_', '-')} shapes a lossy encoding; it does not apply to --lossless")
    paths = _sources(given, args.asf)
    if not paths:
        raise InvalidParameterError("no BVH, AMC or ASF files found in " + ", ".join(map(str, given)))
    refuse_overwrite_input(out, paths)
    names = relative_names(paths)
    clips, texts, rows = [], [], []
    bar = ProgressBar(len(paths), "encode", len(paths) > 1 and sys.stderr.isatty())
    t0 = time.perf_counter()
    for path, name in zip(paths, names):
        t = time.perf_counter()
        enc = encode_source(path, name, asf=args.asf, fps=args.fps, units=args.units, chunk_frames=args.chunk_frames)
        size = path.stat().st_size
        if isinstance(enc, TextFile):
            texts.append(enc)
            rows.append({"file": name, "kind": "text", "source_bytes": size, "note": enc.note})
        else:
            clips.append(enc)
            rows.append({"file": name, "kind": "lossless clip", "clip": enc.name, "frames": enc.meta["frame_count"],
                         "source_bytes": size, "bytes": enc.size, "encode_seconds": time.perf_counter() - t})
        bar.update()
    bar.close()
    write_archive(out, clips, texts=texts)
    seconds = time.perf_counter() - t0
    total = Path(out).stat().st_size
    source = sum(r["source_bytes"] for r in rows)
    if args.json:
        print(json.dumps({"output": str(out), "file_bytes": total, "source_bytes": source, "seconds": seconds, "files": rows}, indent=2))
        return 0
    for r in rows:
        if r.get("note"):
            print(f"{r['file']}: {r['note']}", file=sys.stderr)
    print(f"wrote {out}: {len(rows)} source file(s), {source:,} bytes kept in {total:,} bytes "
          f"({source / total:.2f}:1; {len(clips)} lossless clip(s), {len(texts)} text file(s)) in {seconds:.1f} s; "
          f"`mocodec restore {out} FOLDER` writes them back byte for byte")
    return 0


def cmd_restore(args) -> int:
    """`mocodec restore ARCHIVE OUTDIR`: every stored source file, byte for byte."""
    out = Path(args.outdir)
    with Archive(args.archive) as arc:
        files = arc.files if not args.only else args.only
        if not arc.files:
            raise InvalidParameterError(f"{args.archive}: holds no source files (it was not written with encode --lossless)")
        unknown = [f for f in files if f not in arc.files]
        if unknown:
            raise InvalidParameterError(f"{args.archive}: no stored file {unknown[0]!r} (it holds {', '.join(arc.files[:5])}"
                                        f"{', ...' if len(arc.files) > 5 else ''})")
        # every name checked, and every target free, before anything is written
        targets = [out.joinpath(*check_relative(f).parts) for f in files]
        taken = [t for t in targets if t.exists() or t.is_symlink()]
        if taken:
            raise InvalidParameterError(f"{taken[0]}: already exists; restore never overwrites a file (choose an empty folder)")
        if out.exists() and not out.is_dir():
            raise InvalidParameterError(f"{out}: is a file, expected a folder")
        out.mkdir(parents=True, exist_ok=True)
        rows = []
        bar = ProgressBar(len(files), "restore", len(files) > 1 and sys.stderr.isatty())
        t0 = time.perf_counter()
        for name, target in zip(files, targets):
            data = arc.read_file(name)  # checked against the stored sha256
            target.parent.mkdir(parents=True, exist_ok=True)
            write_new(target, data)
            rows.append({"file": name, "output": str(target), "bytes": len(data)})
            bar.update()
        bar.close()
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({"files": rows, "seconds": seconds}, indent=2))
        return 0
    print(f"restored {len(rows)} file(s), {sum(r['bytes'] for r in rows):,} bytes, into {out} in {seconds:.1f} s "
          f"(each checked against its stored sha256)")
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("restore", help="write the source files of a lossless .mch5 file back, byte for byte",
                       description="Write every source file kept by `mocodec encode --lossless` back into a folder, "
                                   "byte for byte (each checked against its stored sha256), under the relative names "
                                   "it was stored with. Never overwrites a file.")
    p.add_argument("archive", metavar="ARCHIVE", help="a .mch5 file written with encode --lossless")
    p.add_argument("outdir", metavar="OUTDIR", help="the folder to write into (made if missing; existing files are never overwritten)")
    p.add_argument("--only", action="append", metavar="NAME", default=None,
                   help="restore only this stored file (its name as `mocodec info` lists it); may be repeated (default: every file)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(run=cmd_restore)
