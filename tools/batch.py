"""Encoding many clips into files: which clip goes to which output under which name, the work on
every core here (or on a Dask cluster, `cluster.py`), and what is kept when it stops halfway.

An output being made is a `Target`: one file (``encode IN... OUT.mch5``) or one shard of a
collection (``--into``). Clips are encoded in parallel and a target is written, in input order,
as soon as its last clip is done, so the bytes never depend on which worker finished first.
When the work stops (Ctrl-C, SIGTERM, a failed input), the finished clips of every target not
yet written go to ``<target>.partial.mch5``, an ordinary archive holding the encoder's frames
unchanged (no dictionary, no shared skeleton); ``--resume`` takes them back, and shards already
written, so the resumed result is byte for byte the uninterrupted one.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..codec.encoder import WRITER, EncodedClip, EncoderSettings, encode
from ..codec.errors import InvalidParameterError, MocodecError
from ..codec.tiers import KIND as TIERED, TierSettings, encode_tiers
from ..formats.collection import Shard
from ..formats.container import SUFFIX, Archive, read_encoded, write_archive
from ..formats.load import find_mocap_files, load_clip
from ..formats.names import clip_name
from .parallel import iter_tasks

__all__ = ["Target", "Stopped", "find_inputs", "plan_names", "describe_plan", "run_targets", "check_leftovers",
           "resume_target", "made_here", "encode_shard", "PARTIAL"]

PARTIAL = ".partial"


def find_inputs(paths) -> list[Path]:
    """The BVH and AMC files of ``paths`` (folders searched; C3D holds no skeleton, so a folder's
    C3D files are left out, a C3D file named is kept and fails with a clear error)."""
    named = {str(Path(g)) for g in paths}
    return [p for p in find_mocap_files(paths) if p.suffix.lower() != ".c3d" or str(p) in named]


def plan_names(stems: list[str]) -> list[str]:
    """The stored name of each clip of one command, from its file's stem, in input order:
    made safe and numbered ``_2``, ``_3`` past repeats (`names.clip_name`)."""
    taken: set = set()
    return [clip_name(s, taken) for s in stems]


def describe_plan(meta: dict, method: str) -> str:
    """What a clip's frames hold, as the file stores it (not as the selector was asked)."""
    keys, frames = meta["keyframe_count"], meta["frame_count"]
    if keys >= frames:
        return "every frame a key"
    return f"{keys} keys by {method}" + (" plus residuals" if meta["residuals"] else ", keys only")


@dataclass
class Target:
    """An output file and the inputs it holds, under their stored names."""

    path: Path
    inputs: list[Path]
    names: list[str]
    shard: bool = False  # a shard of a collection: a file already at ``path`` is one an interrupted run left

    @property
    def partial(self) -> Path:
        return self.path.with_name(self.path.name[: -len(SUFFIX)] + PARTIAL + SUFFIX)


@dataclass
class Stopped(Exception):
    """The work stopped before every target was written: ``reason`` (an exception, or None for
    Ctrl-C / SIGTERM), the targets written and the partial outputs kept."""

    reason: BaseException | None
    written: list = field(default_factory=list)
    partials: list = field(default_factory=list)  # (path, clips kept)
    lost: list = field(default_factory=list)  # (path, clips, the error that kept them from being written)
    finished: int = 0
    total: int = 0


def _source(path: Path) -> dict:
    return {"file": path.name, "bytes": path.stat().st_size}


def _settings_json(settings: EncoderSettings) -> dict:
    return json.loads(json.dumps(settings.to_dict()))


def made_here(config, meta, path: Path, settings: EncoderSettings) -> str | None:
    """None when a stored clip is what this command makes of ``path``; else why not."""
    want = _settings_json(settings)
    if not isinstance(config, dict) or config.get("settings") != want:
        there = config.get("settings") if isinstance(config, dict) and isinstance(config.get("settings"), dict) else {}
        diff = [f"{k} {json.dumps(there.get(k))} there, {json.dumps(want.get(k))} here"
                for k in sorted(set(want) | set(there)) if there.get(k) != want.get(k)]
        return f"made with other settings ({'; '.join(diff)[:300]})"
    if config.get("writer") != WRITER:
        return f"made by {config.get('writer')}, not {WRITER}"
    if meta.get("source") != _source(path):
        return f"made from another file ({str(meta.get('source'))[:100]}), not {path.name} of {path.stat().st_size:,} bytes"
    kinds = {"keyframe_count": int, "frame_count": int, "residuals": bool, "max_error_mm": (int, float),
             "worst_joint": str, "worst_frame": int}
    if meta.get("kind") == TIERED:  # a tiered clip states its measurements per tier
        tiers = meta.get("tiers")
        kinds = {"keys": int, "reached_mm": (int, float), "worst_point": str, "worst_frame": int}
        if not (isinstance(tiers, list) and tiers and isinstance(meta.get("frame_count"), int) and all(
                isinstance(t, dict) and all(isinstance(t.get(k), c) for k, c in kinds.items()) for t in tiers)):
            return "made without the encoder's measurements (tiers: keys, reached_mm, ...)"
        return None
    if not all(isinstance(meta.get(k), t) for k, t in kinds.items()):
        return "made without the encoder's measurements (keyframe_count, max_error_mm, ...)"
    return None


def encode_input(task):
    """One input read and encoded (a picklable task): ``("ok", EncodedClip, seconds)`` or
    ``("error", message)`` for an input that cannot be read or encoded."""
    path, settings, read_opts = task
    path = Path(path)
    try:
        t = time.perf_counter()
        clip = load_clip(path, **read_opts)
        if isinstance(settings, TierSettings):  # encode --tiers (SPEC 10)
            enc = encode_tiers(clip, settings.tiers_mm, settings.shell_mm, source=_source(path))
        else:
            enc = encode(clip, settings, source=_source(path))
        return "ok", enc, time.perf_counter() - t
    except MocodecError as e:
        return "error", str(e) if str(path) in str(e) else f"{path}: {e}"
    except OSError as e:  # unreadable (permissions, a vanished file): an input error like a bad file
        return "error", f"{path}: {e.strerror or e}"


def clip_row(name: str, path: Path, enc: EncodedClip | None, seconds: float | None, info: dict | None = None) -> dict:
    """What one clip is, from its encoding (or, resumed, from the file holding it)."""
    meta = enc.meta if enc is not None else info
    config = enc.config if enc is not None else info["config"]
    frames = meta["frame_count"]
    joints = len(enc.meta["skeleton"]["names"]) if enc is not None else info["joint_count"]
    if meta.get("kind") == TIERED:  # its finest tier's figures; the plan names the tiers
        tiers = meta["tiers"]
        finest = tiers[-1]
        bounds = "/".join(f"{t['max_error_mm']:g}" for t in tiers)
        return {"clip": name, "input": str(path), "frames": frames, "joints": joints,
                "plan": f"{len(tiers)} tiers ({bounds} mm), {finest['keys']} keys",
                "keyframes": finest["keys"], "residuals": False, "max_error_mm": finest["reached_mm"],
                "worst_joint": finest["worst_point"], "worst_frame": finest["worst_frame"],
                "tiers": [dict(t) for t in tiers], "encoded_bytes": enc.size if enc is not None else None,
                "raw_bytes": frames * joints * 28, "source_bytes": meta.get("source", {}).get("bytes"),
                "encode_seconds": seconds}
    return {"clip": name, "input": str(path), "frames": frames, "joints": joints,
            "plan": describe_plan(meta, config["settings"]["method"]), "keyframes": meta["keyframe_count"],
            "residuals": bool(meta["residuals"]), "max_error_mm": meta["max_error_mm"], "worst_joint": meta["worst_joint"],
            "worst_frame": meta["worst_frame"], "encoded_bytes": enc.size if enc is not None else None,
            "raw_bytes": frames * joints * 28, "source_bytes": meta.get("source", {}).get("bytes"),
            "encode_seconds": seconds}


def _written(target: Target, summary: dict, rows: list[dict], reused: bool = False) -> dict:
    """A target written: its rows with each clip's cost in the file, and its shard entry."""
    by_name = dict(zip(summary["names"], summary["clip_bytes"]))
    for r in rows:
        r["bytes"] = by_name[r["clip"]]
        r["ratio"] = r["raw_bytes"] / r["bytes"]
        r["output"] = str(target.path)
    shard = Shard(target.path.name, summary["file_bytes"], summary["catalog_crc32"], tuple(summary["names"]),
                  tuple(r["frames"] for r in rows))
    return {"path": str(target.path), "summary": summary, "rows": rows, "shard": shard, "reused": reused}


def _reuse(target: Target, settings: EncoderSettings) -> dict | None:
    """``target.path`` as it is, when it holds what this command would write there (a subset of
    the clips: an input skipped as bad is not retried); else InvalidParameterError."""
    with Archive(target.path) as arc:
        if not isinstance(arc, Archive):
            raise InvalidParameterError(f"{target.path}: is a collection, not one file")
        order = {n: i for i, n in enumerate(target.names)}
        pos = [order.get(n, -1) for n in arc.names]
        why = None if -1 not in pos and pos == sorted(pos) else "it holds other clips"
        rows = []
        for n, i in zip(arc.names, pos):
            if why:
                break
            info = arc.info(n)
            why = made_here(info["config"], info, target.inputs[i], settings)
            if not why:
                rows.append(clip_row(n, target.inputs[i], None, None, info))
        if why:
            raise InvalidParameterError(f"{target.path}: exists and is not what this command writes ({why}): "
                                        "move it away, or run without --resume to replace it")
        shared = arc.shared_bytes()
        summary = {"names": list(arc.names), "clip_bytes": [arc.info(n)["bytes"] for n in arc.names],
                   "skeletons": shared["skeletons"], "dictionary": shared["dictionary"], "catalog": arc.catalog_bytes,
                   "catalog_crc32": arc.catalog_crc32, "file_bytes": target.path.stat().st_size}
    return _written(target, summary, rows, reused=True)


def _resume_partial(target: Target, settings: EncoderSettings) -> dict[int, EncodedClip]:
    """The clips a partial output of ``target`` holds, by input position, each checked to be
    what this command makes of its input."""
    order = {n: i for i, n in enumerate(target.names)}
    out = {}
    with Archive(target.partial) as arc:
        for n in arc.names:
            i = order.get(n)
            if i is None:
                raise InvalidParameterError(f"{target.partial}: holds clip {n!r}, which this command does not encode "
                                            f"there: delete it, or give the inputs of the interrupted run")
            enc = read_encoded(arc, n)
            why = made_here(enc.config, enc.meta, target.inputs[i], settings)
            if why:
                raise InvalidParameterError(f"{target.partial}: clip {n!r} was {why}: run the interrupted command "
                                            "again with --resume, or delete the partial file to start over")
            out[i] = enc
    return out


def check_leftovers(targets: list[Target]) -> None:
    """InvalidParameterError when an interrupted run left partial outputs (or unindexed shards)
    of these targets: they are never dropped unasked."""
    left = [p for t in targets for p in ([t.partial] + ([t.path] if t.shard else [])) if p.exists()]
    if left:
        raise InvalidParameterError(
            f"{left[0]}{f' and {len(left) - 1} more' if len(left) > 1 else ''}: left by an interrupted run of this "
            "command: run it again with --resume to keep its finished clips, or delete "
            f"{'them' if len(left) > 1 else 'it'} to start over")


def resume_target(target: Target, settings: EncoderSettings):
    """What an interrupted run left of ``target``: ``("written", written)`` for a file already
    complete, ``("partial", {input position: EncodedClip})``, or ``("none", {})``."""
    if target.partial.exists():
        return "partial", _resume_partial(target, settings)
    if target.path.exists():
        return "written", _reuse(target, settings)
    return "none", {}


def run_targets(targets: list[Target], settings: EncoderSettings, read_opts: dict, *, jobs: int | None = None,
                skip_bad: bool = False, resume: bool = False, on_start=None, on_clip=None, on_target=None) -> tuple[list, list]:
    """Encode every target's inputs on ``jobs`` processes and write each target when its last
    clip is done. Returns ``(written targets in target order, skipped [{"file", "error"}])``;
    raises `Stopped` when interrupted or when an input fails (without ``skip_bad``), after
    keeping every finished clip in partial outputs.

    ``on_start(total)`` is called once, before the first clip; ``on_clip(row, done, total)`` as
    each clip finishes (in completion order); ``on_target(written)`` as each target is written."""
    if not resume:
        check_leftovers(targets)
    done: list[dict[int, EncodedClip]] = [{} for _ in targets]
    rows: list[dict[int, dict]] = [{} for _ in targets]
    bad: list[set] = [set() for _ in targets]
    written: dict[int, dict] = {}
    skipped: list[dict] = []
    total = sum(len(t.inputs) for t in targets)
    count = 0
    if on_start:
        on_start(total)

    def write(k: int) -> None:
        t = targets[k]
        order = sorted(done[k])
        if order:
            summary = write_archive(t.path, [done[k][i] for i in order], names=[t.names[i] for i in order])
            written[k] = _written(t, summary, [rows[k][i] for i in order])
            if on_target:
                on_target(written[k])
        t.partial.unlink(missing_ok=True)

    for k, t in enumerate(targets if resume else []):
        kind, got = resume_target(t, settings)
        if kind == "written":
            written[k] = got
            count += len(t.inputs)
            if on_target:
                on_target(got)
        elif kind == "partial":
            done[k] = got
            for i, enc in got.items():
                rows[k][i] = clip_row(t.names[i], t.inputs[i], enc, None)
                count += 1
                if on_clip:
                    on_clip(rows[k][i], count, total)
    tasks = [(k, i) for k, t in enumerate(targets) if k not in written for i in range(len(t.inputs)) if i not in done[k]]
    try:
        for k, t in enumerate(targets):
            if k not in written and len(done[k]) == len(t.inputs):  # every clip resumed
                write(k)
        work = [(targets[k].inputs[i], settings, read_opts) for k, i in tasks]
        for n, res in iter_tasks(encode_input, work, jobs):
            k, i = tasks[n]
            t = targets[k]
            count += 1
            if res[0] == "ok":
                _, enc, seconds = res
                done[k][i] = enc
                rows[k][i] = clip_row(t.names[i], t.inputs[i], enc, seconds)
                if on_clip:
                    on_clip(rows[k][i], count, total)
            elif skip_bad:
                bad[k].add(i)
                skipped.append({"file": str(t.inputs[i]), "error": res[1]})
                if on_clip:
                    on_clip({"clip": t.names[i], "input": str(t.inputs[i]), "error": res[1]}, count, total)
            else:
                more = " (--skip-bad encodes the other files and lists this one)" if total > 1 else ""
                raise InvalidParameterError(res[1] + more)
            if len(done[k]) + len(bad[k]) == len(t.inputs):
                write(k)
    except BaseException as e:
        finished = sum(len(w["rows"]) for w in written.values()) + sum(len(d) for k, d in enumerate(done) if k not in written)
        stop = Stopped(None if isinstance(e, KeyboardInterrupt) else e, [written[k] for k in sorted(written)],
                       finished=finished, total=total)
        for k, t in enumerate(targets):
            if k not in written and done[k]:
                order = sorted(done[k])
                try:
                    write_archive(t.partial, [done[k][i] for i in order], names=[t.names[i] for i in order],
                                  dictionary=False, share_skeletons=False)
                except (OSError, MocodecError) as lost:  # the disk is full, the folder read-only...
                    stop.lost.append((t.partial, len(order), lost))
                else:
                    stop.partials.append((t.partial, len(order)))
        raise stop from e
    return [written[k] for k in sorted(written)], skipped


def encode_shard(task) -> dict:
    """One shard encoded and written, clip after clip (a task for a Dask worker): ``task`` is
    ``(target, settings, read_opts, skip_bad, resume)``; returns what `run_targets` returns for one
    target: ``{"written": ..., "skipped": [...]}``; raises InvalidParameterError for a bad input
    without ``skip_bad``."""
    target, settings, read_opts, skip_bad, resume = task
    written, skipped = run_targets([target], settings, read_opts, jobs=1, skip_bad=skip_bad, resume=resume)
    return {"written": written, "skipped": skipped}
