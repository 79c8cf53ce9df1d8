"""`mocodec encode --lossless` and `mocodec restore`: source files kept byte for byte."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

from ..codec.errors import InvalidParameterError, MocodecError
from ..formats.acclaim import find_asf
from ..formats.atomic import check_output, refuse_overwrite_input, write_new
from ..formats.collection import INDEX_NAME, SHARD_CLIPS, Shard, shard_files, write_index
from ..formats.container import SUFFIX, Archive, write_archive
from ..formats.lossless import TextFile, check_relative, encode_source, relative_names
from ..formats.names import clip_name
from .cluster import existing_shards, writer_lock
from .parallel import ProgressBar, iter_tasks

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


def _encode_task(task):
    """One source file encoded (a picklable task for `iter_tasks`): ``(LosslessClip or TextFile,
    seconds)``."""
    path, name, asf, fps, units, chunk_frames = task
    t = time.perf_counter()
    enc = encode_source(path, name, asf=asf, fps=fps, units=units, chunk_frames=chunk_frames)
    return enc, time.perf_counter() - t


def _row(path: Path, name: str, enc, seconds: float) -> dict:
    size = path.stat().st_size
    if isinstance(enc, TextFile):
        return {"file": name, "kind": "text", "source_bytes": size, "note": enc.note}
    return {"file": name, "kind": "lossless clip", "clip": enc.name, "frames": enc.meta["frame_count"],
            "source_bytes": size, "bytes": enc.size, "encode_seconds": seconds}


def _encode_all(paths: list, names: list, args) -> list:
    """Every source encoded on ``args.jobs`` processes, in input order (the output never depends
    on ``--jobs``)."""
    tasks = [(p, n, args.asf, args.fps, args.units, args.chunk_frames) for p, n in zip(paths, names)]
    results: list = [None] * len(tasks)
    bar = ProgressBar(len(tasks), "encode", len(tasks) > 1 and sys.stderr.isatty())
    try:
        for i, res in iter_tasks(_encode_task, tasks, args.jobs):
            results[i] = res
            bar.update(names[i])
    finally:
        bar.close()
    return results


def _clip_names(encoded: list, taken: set) -> list:
    """The stored name of each lossless clip, in input order: the file's stem made safe and
    numbered past repeats (and past ``taken``)."""
    taken = set(taken)
    return [clip_name(enc.name, taken) for enc in encoded if not isinstance(enc, TextFile)]


def encode_lossless(args) -> int:
    """`mocodec encode IN... OUT --lossless` (or ``--into COLLECTION``)."""
    for key, default in _LOSSY_ONLY.items():
        if getattr(args, key, default) != default:
            raise InvalidParameterError(f"--{key.replace('_', '-')} shapes a lossy encoding; it does not apply to --lossless")
    if args.resume:
        raise InvalidParameterError("--resume does not apply to --lossless: a stopped lossless encode leaves nothing behind "
                                    "(its output is written whole at the end, or not at all); run the command again")
    if args.scheduler:
        raise InvalidParameterError("--scheduler does not apply to --lossless yet: it encodes on this machine's cores (--jobs)")
    if args.jobs is not None and args.jobs < 1:
        raise InvalidParameterError(f"--jobs must be 1 or more, got {args.jobs}")
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a batch system's time limit stops like Ctrl-C
    try:
        return _encode_lossless(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _encode_lossless(args) -> int:
    into = Path(args.into) if args.into else None
    if into is None:
        if args.shard_clips is not None:
            raise InvalidParameterError("--shard-clips applies to --into COLLECTION")
        *given, out = args.paths
        if not given:
            raise InvalidParameterError("give at least one input file or folder and then the output file (or --into COLLECTION)")
        if Path(out).suffix.lower() != SUFFIX:
            raise InvalidParameterError(f"{out}: the output must be a {SUFFIX} file (the last path is the output; "
                                        "--into COLLECTION adds to a collection folder)")
    else:
        given, out = args.paths, None
        if args.shard_clips is not None and args.shard_clips < 1:
            raise InvalidParameterError(f"--shard-clips must be 1 or more, got {args.shard_clips}")
    paths = _sources(given, args.asf)
    if not paths:
        raise InvalidParameterError("no BVH, AMC or ASF files found in " + ", ".join(map(str, given)))
    if out is not None:
        refuse_overwrite_input(out, paths)
        check_output(out)  # claimed before any work: a folder that cannot take it, or a second encode of it, fails now
    names = relative_names(paths)
    t0 = time.perf_counter()
    if into is not None:
        return _into_collection(args, into, paths, names, t0)
    results = _encode_all(paths, names, args)
    encoded = [enc for enc, _ in results]
    clips = [enc for enc in encoded if not isinstance(enc, TextFile)]
    texts = [enc for enc in encoded if isinstance(enc, TextFile)]
    rows = [_row(p, n, enc, s) for p, n, (enc, s) in zip(paths, names, results)]
    summary = write_archive(out, clips, names=_clip_names(encoded, set()), texts=texts)
    return _report(args, rows, {"output": str(out), "file_bytes": summary["file_bytes"]}, str(out), t0)


def _report(args, rows: list, head: dict, where: str, t0: float) -> int:
    seconds = time.perf_counter() - t0
    total = head["file_bytes"]
    source = sum(r["source_bytes"] for r in rows)
    if args.json:
        print(json.dumps(head | {"source_bytes": source, "seconds": seconds, "files": rows}, indent=2))
        return 0
    for r in rows:
        if r.get("note"):
            print(f"{r['file']}: {r['note']}", file=sys.stderr)
    clips = sum(r["kind"] != "text" for r in rows)
    verb = "wrote" if "output" in head else "added to"
    print(f"{verb} {where}: {len(rows)} source file(s), {source:,} bytes kept in {total:,} bytes "
          f"({source / total:.2f}:1; {clips} lossless clip(s), {len(rows) - clips} text file(s)) in {seconds:.1f} s; "
          f"`mocodec restore {where} FOLDER` writes them back byte for byte")
    return 0


def _shard_groups(encoded: list, per: int) -> list | None:
    """Input positions grouped in order into shards of at most ``per`` clips, each text file in
    the shard of the clips around it (a shard holds at least one clip: None when none is)."""
    groups: list = [[]]
    count = 0
    for i, enc in enumerate(encoded):
        clip = not isinstance(enc, TextFile)
        if clip and count == per:
            groups.append([])
            count = 0
        groups[-1].append(i)
        count += clip
    return groups if count else None


def _into_collection(args, folder: Path, paths: list, names: list, t0: float) -> int:
    """The sources added to the collection ``folder`` as new shards of at most ``--shard-clips``
    clips each (in input order, text files with them), then its index replaced once: stopped or failed before that,
    the new shards are removed and the collection is as it was."""
    existing_shards(folder)  # a bad folder fails before any work
    new = not folder.exists()
    folder.mkdir(exist_ok=True)
    made: list = []
    try:
        with writer_lock(folder):
            existing = existing_shards(folder)
            taken_clips: set = set()
            taken_files: set = set()
            if existing:
                with Archive(folder) as coll:
                    taken_clips = set(coll.names)
                    taken_files = set(coll.files)
            clash = [n for n in names if n in taken_files]
            if clash:
                raise InvalidParameterError(f"{folder}: already stores a file {clash[0]!r}"
                                            f"{f' and {len(clash) - 1} more' if len(clash) > 1 else ''}; stored paths are "
                                            "unique in a collection (restore writes each once): give other inputs")
            results = _encode_all(paths, names, args)
            encoded = [enc for enc, _ in results]
            planned = _clip_names(encoded, set())
            again = [n for n in planned if n in taken_clips]
            if again:
                raise InvalidParameterError(f"{folder}: already holds a clip named {again[0]!r}"
                                            f"{f' and {len(again) - 1} more' if len(again) > 1 else ''}; clip names are "
                                            "unique in a collection: rename the file")
            clip_names = iter(planned)
            groups = _shard_groups(encoded, args.shard_clips or SHARD_CLIPS)
            if groups is None:
                raise InvalidParameterError(f"{folder}: a collection's shard holds at least one clip, and none of these "
                                            "files is a BVH or AMC clip (text files only): add them with their clips")
            shards = []
            for file, group in zip(shard_files(existing, len(groups)), groups):
                clips = [encoded[i] for i in group if not isinstance(encoded[i], TextFile)]
                texts = [encoded[i] for i in group if isinstance(encoded[i], TextFile)]
                stored = [next(clip_names) for _ in clips]
                made.append(folder / file)
                summary = write_archive(folder / file, clips, names=stored, texts=texts)
                shards.append(Shard(file, summary["file_bytes"], summary["catalog_crc32"], tuple(summary["names"]),
                                    tuple(enc.meta["frame_count"] for enc in clips)))
            index = write_index(folder, existing + shards)
            made = []  # indexed: part of the collection now
            with Archive(folder) as coll:  # the new index reads back
                total = coll.file_bytes
    finally:
        for p in made:  # written but never indexed
            p.unlink(missing_ok=True)
        if new and not (folder / INDEX_NAME).exists() and {p.name for p in folder.iterdir()} <= {".lock"}:
            (folder / ".lock").unlink(missing_ok=True)
            folder.rmdir()  # made for nothing
    rows = [_row(p, n, enc, s) for p, n, (enc, s) in zip(paths, names, results)]
    head = {"collection": str(folder), "file_bytes": sum(s.bytes for s in shards), "index_bytes": index,
            "shards": [s.file for s in shards], "collection_bytes": total}
    return _report(args, rows, head, str(folder), t0)


def cmd_restore(args) -> int:
    """`mocodec restore ARCHIVE OUTDIR`: every stored source file, byte for byte."""
    out = Path(args.outdir)
    with Archive(args.archive) as arc:
        stored = list(arc.files)
        files = stored if not args.only else args.only
        if not stored:
            raise InvalidParameterError(f"{args.archive}: holds no source files (it was not written with encode --lossless)")
        known = set(stored)
        unknown = [f for f in files if f not in known]
        if unknown:
            raise InvalidParameterError(f"{args.archive}: no stored file {unknown[0]!r} (it holds {', '.join(stored[:5])}"
                                        f"{', ...' if len(stored) > 5 else ''})")
        # every name checked, and every target free, before anything is written
        targets = [out.joinpath(*check_relative(f).parts) for f in files]
        taken = [t for t in targets if t.exists() or t.is_symlink()]
        if taken:
            raise InvalidParameterError(f"{taken[0]}: already exists; restore never overwrites a file (choose an empty folder)")
        if out.exists() and not out.is_dir():
            raise InvalidParameterError(f"{out}: is a file, expected a folder")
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
    p = sub.add_parser("restore", help="write the source files of a lossless .mch5 file (or collection) back, byte for byte",
                       description="Write every source file kept by `mocodec encode --lossless` back into a folder, "
                                   "byte for byte (each checked against its stored sha256), under the relative names "
                                   "it was stored with. Never overwrites a file.")
    p.add_argument("archive", metavar="ARCHIVE", help="a .mch5 file written with encode --lossless, or a collection folder (--into)")
    p.add_argument("outdir", metavar="OUTDIR", help="the folder to write into (made if missing; existing files are never overwritten)")
    p.add_argument("--only", action="append", metavar="NAME", default=None,
                   help="restore only this stored file (its name as `mocodec info` lists it); may be repeated (default: every file)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(run=cmd_restore)
