"""`mocodec encode`, `mocodec decode` and the container side of `mocodec info`."""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ..codec.encoder import DEFAULT_METHOD, EncoderSettings
from ..codec.errors import InvalidParameterError, MocodecError
from ..codec.keyframes import METHODS
from ..codec.tiers import TierSettings
from ..formats.atomic import check_output, is_source, refuse_overwrite_input, release_output
from ..formats.bvh import write_bvh
from ..formats.collection import INDEX_NAME, SHARD_CLIPS, is_collection
from ..formats.container import SUFFIX, Archive, clip_name_problem, shown
from ..formats.sources import is_url
from .batch import Stopped, Target, describe_plan, find_inputs, plan_names, run_targets
from .cluster import connect, encode_collection
from .inputs import add_input_options
from .parallel import ProgressBar, default_jobs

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
    """Whether ``path`` names a mocodec file or collection; a URL always does (`Archive` says
    if it is not)."""
    if is_url(path) or is_collection(path):
        return True
    try:
        with open(path, "rb") as f:
            return f.read(8) == HDF5_SIGNATURE
    except OSError:
        return False


def parse_tier_bounds(text: str) -> tuple:
    """``"10mm,1mm,0.1mm"`` -> (10.0, 1.0, 0.1): tier bounds in millimetres, coarse first."""
    parts = [t for t in str(text).split(",") if t.strip()]
    if not parts:
        raise InvalidParameterError(f"--tiers needs bounds separated by commas, e.g. 10mm,1mm,0.1mm; got {text!r}")
    return tuple(parse_length_mm(t) for t in parts)


def settings_from_args(args) -> EncoderSettings | TierSettings:
    if getattr(args, "tiers", None):
        lattice = [flag for flag, on in (("--keyframes", args.keyframes is not None),
                                         ("--keyframe-ratio", args.keyframe_ratio is not None),
                                         ("--no-residuals", args.no_residuals), ("--effort high", args.effort == "high"))
                   if on]
        if lattice:
            raise InvalidParameterError(f"--tiers writes engine keyframes chosen per tier; {', '.join(lattice)} "
                                        "applies to the lattice encoding without --tiers")
        return TierSettings(parse_tier_bounds(args.tiers))
    return EncoderSettings(
        max_error_mm=parse_length_mm(args.max_error),
        keyframes=args.keyframes,
        keyframe_ratio=args.keyframe_ratio,
        method=args.method,
        residuals=not args.no_residuals,
        chunk_frames=args.chunk_frames,
        effort=args.effort,
    )


def _bytes_line(summary: dict) -> tuple[int, str]:
    """(shared bytes of one written file, what they are): dictionary, shared skeletons, catalog,
    and HDF5's own structure (the rest of the file)."""
    clips = sum(summary["clip_bytes"])
    rest = summary["file_bytes"] - clips - summary["dictionary"] - summary["skeletons"] - summary["catalog"]
    count = summary.get("skeleton_count")
    parts = [f"zstd dictionary {summary['dictionary']:,}" if summary["dictionary"] else "",
             (f"{count} shared skeleton{'s' if count != 1 else ''} " if count else "shared skeletons ") + f"{summary['skeletons']:,}"
             if summary["skeletons"] else "",
             f"catalog {summary['catalog']:,}", f"HDF5 structure {rest:,}"]
    return summary["file_bytes"] - clips, ", ".join(p for p in parts if p)


def _clip_line(row: dict, done: int, total: int, bound: float) -> str:
    head = f"[{done:>{len(str(total))}}/{total}]"
    if "error" in row:
        return f"{head} skipped {row['error']}"
    took = "resumed" if row["encode_seconds"] is None else f"{row['encode_seconds']:.2f} s"
    return (f"{head} {row['clip']}: {row['frames']} frames, {row['plan']}, worst error {row['max_error_mm']:.4f} mm "
            f"({row['worst_joint']}, frame {row['worst_frame']}) within {bound:g} mm, {took}")


def _table(rows: list[dict]) -> list[str]:
    """Each clip's cost in the file: its frames after shared skeletons and the dictionary."""
    width = max([4] + [len(r["clip"]) for r in rows])
    plan = max([4] + [len(r["plan"]) for r in rows])
    lines = [f"  {'clip':{width}} {'frames':>7}  {'plan':{plan}} {'bytes':>10} {'ratio':>7} {'vs source':>9}"]
    for r in rows:
        src = f"{r['source_bytes'] / r['bytes']:>8.1f}:1" if r.get("source_bytes") else f"{'-':>9}"
        lines.append(f"  {r['clip']:{width}} {r['frames']:>7}  {r['plan']:{plan}} {r['bytes']:>10,} "
                     f"{r['ratio']:>5.1f}:1 {src}")
    return lines


def _kept(stop: Stopped, into: Path | None, out: Path | None) -> str:
    """What an interrupted or failed encode kept, and how to go on."""
    kept = [f"{p} ({n} clip{'s' if n != 1 else ''}, a readable archive of them)" for p, n in stop.partials]
    if into is not None and stop.written:
        kept.insert(0, f"{len(stop.written)} shard{'s' if len(stop.written) != 1 else ''} in {into} "
                       f"({', '.join(Path(w['path']).name for w in stop.written[:3])}{', ...' if len(stop.written) > 3 else ''}; "
                       "not yet in its index, so the collection is as it was)")
    left = stop.total - stop.finished
    lost = "".join(f"; {n} finished clip{'s' if n != 1 else ''} could not be kept in {p} ({e})" for p, n, e in stop.lost)
    if not kept:
        return f"{stop.finished} of {stop.total} clips finished; nothing kept{lost}"
    goal = f"write {out}" if out is not None else f"add the clips to {into}"
    return (f"{stop.finished} of {stop.total} clips finished, kept in {' and '.join(kept)}{lost}. Run the same command "
            f"with --resume to encode the other {left} and {goal}")


def cmd_encode(args) -> int:
    if args.lossless:
        from .lossless_cmd import encode_lossless

        return encode_lossless(args)
    into = Path(args.into) if args.into else None
    if into is None:
        *given, out = args.paths
        if not given:
            raise InvalidParameterError("give at least one input file and then the output file (or --into COLLECTION)")
        out = Path(out)
        if out.suffix.lower() != SUFFIX:
            raise InvalidParameterError(f"{out}: the output must be a {SUFFIX} file (the last path is the output; "
                                        "--into COLLECTION adds to a collection folder)")
    else:
        given, out = args.paths, None
        if args.paths[-1].lower().endswith(SUFFIX) and not Path(args.paths[-1]).exists():
            raise InvalidParameterError(f"{args.paths[-1]}: with --into, every path is an input (and this one does not exist)")
    if args.scheduler and into is None:
        raise InvalidParameterError("--scheduler encodes a collection: give --into COLLECTION")
    if args.shard_clips is not None and into is None:
        raise InvalidParameterError("--shard-clips applies to --into COLLECTION")
    if args.jobs is not None and args.jobs < 1:
        raise InvalidParameterError(f"--jobs must be 1 or more, got {args.jobs}")
    inputs = find_inputs(given)
    if not inputs:
        raise InvalidParameterError("no BVH or AMC files found in " + ", ".join(map(str, given)))
    if out is not None:
        refuse_overwrite_input(out, inputs)
    if out is not None:  # claimed before any work: a folder that cannot take it, or a second encode of it, fails now
        check_output(out)
    else:  # a collection has its own writer lock (cluster.encode_collection)
        _writable(into if into.exists() else into.parent)
    settings = settings_from_args(args)
    read_opts = {"asf": args.asf, "fps": args.fps, "units": args.units}
    bars = []  # made once the count is known (less the inputs already in a collection)

    def on_start(total):
        bars.append(ProgressBar(total, "encode", sys.stderr.isatty() and total > 1, lines=args.json))

    def on_clip(row, done, total):
        bars[0].update(row.get("clip", ""))
        if not args.json:
            bars[0].write(_clip_line(row, done, total, settings.max_error_mm))

    previous = signal.signal(signal.SIGTERM, _interrupt)  # a batch system's time limit stops like Ctrl-C
    try:
        if into is None:
            targets = [Target(out, inputs, plan_names([p.stem for p in inputs]))]
            written, skipped = run_targets(targets, settings, read_opts, jobs=args.jobs, skip_bad=args.skip_bad,
                                           resume=args.resume, on_start=on_start, on_clip=on_clip)
            if not written:
                raise InvalidParameterError(f"no input could be encoded ({len(skipped)} skipped; the first: {skipped[0]['error']})")
            result = {"output": str(out), "file_bytes": written[0]["summary"]["file_bytes"], "clips": written[0]["rows"],
                      "shared": _shared(written[0]["summary"]), "skipped": skipped}
        else:
            client = connect(args.scheduler) if args.scheduler else None
            try:
                res = encode_collection(given, into, settings, client=client, jobs=args.jobs, resume=args.resume,
                                        shard_clips=args.shard_clips or SHARD_CLIPS, skip_bad=args.skip_bad,
                                        read_options=read_opts, on_start=on_start, on_clip=on_clip)
            finally:
                if client is not None:
                    client.close()
            result = {"collection": str(into), "shards": [{"file": Path(w["path"]).name, "clips": len(w["rows"]),
                                                           "file_bytes": w["summary"]["file_bytes"], "shared": _shared(w["summary"]),
                                                           "resumed": w["reused"]} for w in res["shards"]],
                      "index_bytes": res["index_bytes"], "clips": res["rows"], "already_in": res["present"],
                      "skipped": res["skipped"]}
    except Stopped as stop:
        for b in bars:
            b.close()
        kept = _kept(stop, into, out)
        if stop.reason is None:
            print(f"mocodec encode: interrupted: {kept}", file=sys.stderr)
            return 130
        if isinstance(stop.reason, MocodecError):
            raise type(stop.reason)(f"{stop.reason}; {kept}") from None
        print(f"mocodec encode: stopped by the error below: {kept}", file=sys.stderr)
        raise stop.reason from None
    finally:
        signal.signal(signal.SIGTERM, previous)
        for b in bars:
            b.close()
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for s in result["skipped"]:
        print(f"skipped {s['error']}", file=sys.stderr)
    if into is None:
        w = written[0]
        if w["reused"]:
            print(f"{out}: already holds every clip of this command, as it writes them; nothing to do")
            return 0
        print(f"wrote {out}: {len(w['rows'])} clip{'s' if len(w['rows']) != 1 else ''}, {w['summary']['file_bytes']:,} bytes"
              f"{f' ({len(skipped)} file(s) skipped)' if skipped else ''}")
        table = _table(w["rows"])
        print("\n".join(table + _sums(w, table)))
        return 0
    for p in res["present"]:
        print(f"{p['input']}: already in {into} (clip {p['clip']!r}, {p['shard']}); left out")
    if not res["shards"]:
        print(f"{into}: nothing to add")
        return 0
    print(f"added {len(res['rows'])} clips to {into} in {len(res['shards'])} new shard{'s' if len(res['shards']) != 1 else ''}"
          + (f" ({len(res['skipped'])} file(s) skipped)" if res["skipped"] else ""))
    table = _table(res["rows"])
    print("\n".join(table))
    for w in res["shards"]:
        print("\n".join(_sums(w, table, f"{Path(w['path']).name}{' (resumed)' if w['reused'] else ''}")))
    with Archive(into) as coll:
        print(f"  {into}/{INDEX_NAME}: {res['index_bytes']:,} bytes; {into} now holds {len(coll.names)} clips in "
              f"{len(coll.shards)} shards, {coll.file_bytes:,} bytes")
    return 0


def _sums(w: dict, table: list, name: str = "file") -> list[str]:
    """Three lines that add a written file up: its clips' frames, the shared bytes, the file;
    the figures under the table's bytes column."""
    summary = w["summary"]
    shared, what = _bytes_line(summary)
    edge = table[0].index(" bytes") + len(" bytes")  # the bytes column's right edge
    label = edge - 2 - 12
    n = len(w["rows"])
    clips = f"{(name + ': ') if name != 'file' else ''}{n} clip{'s' if n != 1 else ''}' frames".replace("clip' ", "clip's ")
    return [f"  {clips:{label}}{sum(summary['clip_bytes']):>12,}  (after shared skeletons and the dictionary)",
            f"  {'+ shared':{label}}{shared:>12,}  ({what})",
            f"  {'= ' + name:{label}}{summary['file_bytes']:>12,}"]


def _writable(folder: Path) -> None:
    """A clear error before any work when a collection's folder cannot take files (a missing
    one is reported where it is made)."""
    folder = folder if str(folder) else Path(".")
    if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK):
        raise InvalidParameterError(f"{folder}: cannot write in this folder (permission denied); choose another output")


def _shared(summary: dict) -> dict:
    rest = summary["file_bytes"] - sum(summary["clip_bytes"]) - summary["dictionary"] - summary["skeletons"] - summary["catalog"]
    return {"dictionary": summary["dictionary"], "skeletons": summary["skeletons"], "catalog": summary["catalog"], "hdf5": rest}


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def parse_frames(text: str | None, frame_count: int) -> tuple[int, int]:
    """``--frames A:B`` of a clip of ``frame_count`` frames as ``(a, b)``, frames a .. b - 1.
    Either end may be left out (0, the end) or negative (from the end: ``-10:`` is the last
    ten); a range past the clip or empty is an error, not clamped."""
    if text is None:
        return 0, frame_count
    m = re.fullmatch(r"\s*(-?\d*)\s*:\s*(-?\d*)\s*", text)
    if not m:
        raise InvalidParameterError(f"--frames {text!r}: use A:B (frame indices, B excluded; either may be left out, "
                                    f"a negative one counts from the end)")
    a = int(m.group(1)) if m.group(1) not in ("", "-") else 0
    b = int(m.group(2)) if m.group(2) not in ("", "-") else frame_count
    a, b = (a + frame_count if a < 0 else a), (b + frame_count if b < 0 else b)
    if not (0 <= a < b <= frame_count):
        raise InvalidParameterError(f"--frames {text}: the clip has frames 0 to {frame_count - 1} ({frame_count} frames); "
                                    f"{text} is {'empty' if 0 <= a and b <= frame_count else 'outside it'}")
    return a, b


def pick_clip(archive: Archive, name: str | None) -> str:
    """The clip ``name``, or the archive's only clip; an error naming the choices otherwise."""
    if name is not None:
        return name
    if len(archive.names) == 1:
        return archive.names[0]
    raise InvalidParameterError(f"{archive.path} holds {len(archive.names)} clips; choose one with --clip "
                                f"({', '.join(shown(n) for n in archive.names[:8])}{', ...' if len(archive.names) > 8 else ''})")


def _check_outputs(arc: Archive, outputs: dict, force: bool) -> None:
    """Before anything is written: no output replaces the archive, the source file of any of
    its clips (not even with --force: decoding is lossy), or an existing file without --force;
    every output's folder can be written (claimed, `atomic.check_output`)."""
    sources = [arc.info(n).get("source") for n in arc.names]
    existing = [(name, out) for name, out in outputs.items() if out.exists() or out.is_symlink()]
    for name, out in existing:
        refuse_overwrite_input(out, [arc.path])
        hit = next((s for s in sources if is_source(out, s)), None)
        if hit is not None:
            raise InvalidParameterError(f"{out}: is the source file clip {shown(repr(name))} was encoded from "
                                        f"({hit['bytes']:,} bytes{', same SHA-256' if 'sha256' in hit else ''}); a decode "
                                        f"is lossy and never replaces it, even with --force: choose another output")
    if existing and not force:
        names = ", ".join(str(out) for _, out in existing[:3]) + (f" and {len(existing) - 3} more" if len(existing) > 3 else "")
        raise InvalidParameterError(f"{names} already exist{'s' if len(existing) == 1 else ''}; nothing was written "
                                    f"(--force replaces {'it' if len(existing) == 1 else 'them'}, or choose another output)")
    for out in outputs.values():
        check_output(out)


def cmd_decode(args) -> int:
    src, out = args.input, Path(args.output)
    with Archive(src) as arc:  # a bad input fails before anything is made
        if out.is_dir() or (not out.exists() and out.suffix == ""):  # a folder: every clip (or --clip)
            names = [_pick_name(arc, args.clip)] if args.clip else arc.names
            folder = out
            outputs = {n: _inside(folder, n) for n in names}
        else:
            if out.suffix.lower() != ".bvh":
                raise InvalidParameterError(f"{out}: decode writes BVH; give an output ending in .bvh, or a folder for every clip")
            name = _pick_name(arc, args.clip) if args.clip else pick_clip(arc, None)
            outputs, folder = {name: out}, None
        ranges = {n: parse_frames(args.frames, arc.decoder(n).frame_count) for n in outputs}
        made = folder is not None and not folder.exists()
        if made:
            folder.mkdir(parents=True)
        rows = []
        try:
            _check_outputs(arc, outputs, args.force)
            for name, path in outputs.items():
                t = time.perf_counter()
                clip = arc.decode(name, *ranges[name], args.tier)
                seconds = time.perf_counter() - t
                write_bvh(clip, path)
                rows.append({"clip": name, "output": str(path), "frames": clip.frame_count, "tier": args.tier,
                             "decode_seconds": seconds})
        except BaseException:
            for path in outputs.values():
                release_output(path)  # its lock file
            if made and not any(folder.iterdir()):
                folder.rmdir()  # a folder this decode made and wrote nothing in
            raise
    if args.json:
        print(json.dumps(rows if folder is not None else rows[0], indent=2))
    else:
        for r in rows:
            print(f"{shown(r['clip'])}: decoded {r['frames']} frames in {r['decode_seconds']:.3f} s, wrote {r['output']}")
    return 0


def _pick_name(arc: Archive, name: str) -> str:
    if name not in arc.names:
        raise InvalidParameterError(f"{arc.path}: no clip named {shown(repr(name))}; it holds "
                                    f"{', '.join(shown(n) for n in arc.names[:10])}{', ...' if len(arc.names) > 10 else ''}")
    return name


def _inside(folder: Path, name: str) -> Path:
    """``folder/<name>.bvh``, which must lie in ``folder`` (a clip name the reader accepted
    holds no separator, but the path is checked anyway: a name never becomes a path unchecked)."""
    out = folder / f"{name}.bvh"
    if clip_name_problem(name) or os.path.dirname(os.path.normpath(out)) != os.path.normpath(folder):
        raise InvalidParameterError(f"clip name {shown(repr(name))} does not make a file name inside {folder}")
    return out


def container_info(path) -> dict:
    with Archive(path) as arc:
        clips = [arc.info(n) | {"stored_name": n} for n in arc.names]
        files = list(arc.files)
        texts = arc.text_bytes
        shared = arc.shared_bytes()
        catalog = arc.catalog_bytes
        index = getattr(arc, "index_bytes", 0)  # a collection's index file
        size = arc.file_bytes
    payload = sum(c["bytes"] for c in clips)
    for c in clips:
        c["ratio"] = c["frame_count"] * c["joint_count"] * 28 / c["bytes"]
    return {"path": str(path), "file_bytes": size, "payload_bytes": payload, "shared_bytes": shared,
            "catalog_bytes": catalog, "clips": clips, "files": files, "text_bytes": texts} | ({"index_bytes": index} if index else {})


def format_container_info(info: dict) -> str:
    sh = info["shared_bytes"]
    shared = sum(sh.values())
    parts = [f"{sh['skeletons']:,} shared skeletons" if sh["skeletons"] else "",
             f"{sh['dictionary']:,} zstd dictionary" if sh["dictionary"] else "",
             f"{info['catalog_bytes']:,} catalog", f"{info['index_bytes']:,} collection index" if "index_bytes" in info else "",
             f"{info['text_bytes']:,} text files" if info.get("text_bytes") else ""]
    parts = ", ".join(p for p in parts if p)
    rest = (info["file_bytes"] - info["payload_bytes"] - shared - info["catalog_bytes"] - info.get("index_bytes", 0)
            - info.get("text_bytes", 0))
    n = len(info["clips"])
    lines = [f"{info['path']}: {n} clip{'s' if n != 1 else ''}, {info['file_bytes']:,} bytes "
             f"({parts}, {rest:,} HDF5 structure and attributes)"]
    if info.get("files"):
        lines[0] += f"; {len(info['files'])} source file(s) kept byte for byte (`mocodec restore`)"
    for c in info["clips"]:
        if c.get("kind") == "lossless":
            src = c.get("source", {})
            lines.append(f"  {shown(c['stored_name'])}: lossless ({c['text'].upper()} {src.get('file', '?')}), {c['frame_count']} frames, "
                         f"{c['joint_count']} joints, {c['bytes']:,} bytes, {src.get('bytes', 0) / c['bytes']:.1f}:1 against "
                         f"the source file, {c['chunk_count']} chunks")
            continue
        if c.get("kind") == "keys":  # a tiered clip (SPEC 10): each tier's bound, what it reached, its keys
            tiers = "; ".join(f"{k}: {t['max_error_mm']:g} mm, {t.get('keys', '?')} keys, worst {t.get('reached_mm', float('nan')):.4f} mm"
                              for k, t in enumerate(c["tiers"]))
            lines.append(f"  {shown(c['stored_name'])}: {c['frame_count']} frames, {c['joint_count']} joints, {c['bytes']:,} bytes, "
                         f"ratio {c['ratio']:.1f}:1, engine keyframes in {c['chunk_count']} tiers ({tiers})")
            continue
        s = (c.get("config") or {}).get("settings")
        s = s if isinstance(s, dict) else {}
        # the measured fields are optional (SPEC 4): a file without them is described without them
        keys = (f", {describe_plan(c, shown(s.get('method', '?')))}" if "keyframe_count" in c
                else ", keyframes only" if not c["residuals"] else "")  # the plan as stored
        worst = f"worst error {c['max_error_mm']:.4f} mm " if "max_error_mm" in c else ""
        chunks = f"{c['chunk_count']} chunk{'s' if c['chunk_count'] != 1 else ''}"
        lines.append(f"  {shown(c['stored_name'])}: {c['frame_count']} frames, {c['joint_count']} joints, {c['bytes']:,} bytes, "
                     f"ratio {c['ratio']:.1f}:1{keys}, {chunks}, {worst}(bound {shown(s.get('max_error_mm', '?'))} mm)")
    return "\n".join(lines)


def add_parsers(sub) -> None:
    p = sub.add_parser("encode", help="compress mocap files into a .mch5 file, or add them to a collection, under an error bound",
                       description="Compress BVH or ASF/AMC clips into one .mch5 file, or add them as a new shard to a "
                                   "collection (--into). On every frame, the error bound holds on ACL's metric (virtual "
                                   "vertices 3 cm along each joint's axes, object space) and on the world position of "
                                   "every joint and end site; 'worst error' is the largest of these. Clips are "
                                   "encoded on every core; the file is the same whatever --jobs. Ctrl-C (or SIGTERM, or "
                                   "a failed input) keeps every finished clip in OUT.partial.mch5, a readable archive of "
                                   "them; the same command with --resume encodes the rest and writes the file an "
                                   "uninterrupted run writes.")
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="input files or folders (searched for BVH and AMC), then the output .mch5 (none with --into); "
                        "several clips make an archive")
    p.add_argument("--into", metavar="COLLECTION", default=None,
                   help="add the clips to the collection folder COLLECTION (made when new) as new shards, then update "
                        "its index in one atomic step: a crash at any moment leaves the collection as it was. Clip names "
                        "are unique in a collection: a name it already holds is refused (default: write one file)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help=f"worker processes (default: all cores, {default_jobs()} here); the output does not depend on it")
    p.add_argument("--resume", action="store_true",
                   help="go on from an interrupted run of the same command: keep the clips of OUT.partial.mch5 (and, "
                        "with --into, the shards already written and inputs already in the collection, same file and "
                        "settings) and encode only the rest (default: a leftover partial output stops the command, "
                        "never dropped unasked)")
    p.add_argument("--shard-clips", type=int, default=None, metavar="N",
                   help=f"with --into: clips per new shard, at most (default: {SHARD_CLIPS}); inputs are grouped in order")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="with --into: encode on a Dask cluster, a shard per task, each worker writing its shards "
                        "(tcp://HOST:8786, or a scheduler JSON file; needs pip install 'mocodec[cluster]'; the inputs "
                        "and COLLECTION must be on a file system every worker shares; default: this machine)")
    p.add_argument("--max-error", default="0.1mm", metavar="VALUE[mm|cm|m]",
                   help="the error bound on ACL's shell and on every joint's and end site's world position (default: "
                        "0.1mm, ACL's 0.01 cm target; a bare number is mm)")
    p.add_argument("--tiers", default=None, metavar="B1,B2,...",
                   help="store each clip as progressive tiers of engine keyframes (format version 3, SPEC.md section "
                        "10), e.g. 10mm,1mm,0.1mm: tier k is tiers 0..k, holds its own bound in an engine that "
                        "interpolates the keys as glTF LINEAR does, and is read (decode --tier, export --tier, "
                        "mocodec serve) without the finer tiers' bytes; --max-error is then unused (default: off, "
                        "one bound, the smaller lattice encoding)")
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
    p.add_argument("--lossless", action="store_true",
                   help="keep every source file byte for byte instead (BVH, AMC and their ASF; folders are searched "
                        "for all three): `mocodec restore` writes them back with the same sha256, and each BVH or AMC "
                        "still decodes as motion; --jobs and --into (text files join the shard of their clips) work as for "
                        "lossy clips, the output the same whatever --jobs; the bound, keyframe and effort options, "
                        "--resume and --scheduler do not apply (default: off)")
    p.add_argument("--skip-bad", action="store_true",
                   help="skip an input that cannot be read or encoded, name it with its error, and write the "
                        "rest (default: stop at the first one and write nothing)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_input_options(p)
    p.set_defaults(run=cmd_encode)

    p = sub.add_parser("decode", help="decode a .mch5 clip (or a frame range) to BVH",
                       description="Decode a clip of a .mch5 file, whole or a frame range, to BVH with the source's "
                                   "skeleton and channel layout. Every output is checked before the first is written: "
                                   "an existing file is replaced only with --force, a clip's source file never.")
    p.add_argument("input", metavar="IN.mch5",
                   help="a .mch5 file or collection folder, or a URL of one (https://, s3://, any fsspec URL: "
                        "only the bytes of the clips decoded are fetched; needs mocodec[remote])")
    p.add_argument("output", metavar="OUT.bvh|DIR",
                   help="a BVH file, or a folder to get every clip as <clip>.bvh (a name with no suffix that does "
                        "not exist yet is made as a folder)")
    p.add_argument("--clip", default=None, metavar="NAME",
                   help="which clip of an archive (default: the only one; every clip when the output is a folder)")
    p.add_argument("--frames", default=None, metavar="A:B",
                   help="frames A to B-1, counted from 0; a negative number counts from the end (-10: is the last ten); "
                        "a range outside the clip is an error (default: all)")
    p.add_argument("--tier", type=int, default=None, metavar="K",
                   help="of a clip encoded with --tiers: tier K (0 the coarsest), reading only tiers 0..K "
                        "(default: its finest tier)")
    p.add_argument("--force", action="store_true",
                   help="replace output files that already exist (default: refuse, and write nothing); a file a clip "
                        "was encoded from (the metadata names its name, size and hash) is never replaced")
    p.add_argument("--json", action="store_true", help="print JSON (a list for a folder, an object for one file)")
    p.set_defaults(run=cmd_decode)
