"""Encoding a collection (`formats.collection`): new shards, here or on a Dask cluster, then
the index replaced once.

Inputs are grouped in order into shards (`plan_collection`). Here, clips are encoded on every
core and each shard written when its last clip is done (`batch.run_targets`). On a Dask cluster
(`dask.distributed`, the optional extra ``cluster``), each shard is one task: a worker reads its
inputs, encodes them one after the other and writes the shard file (`batch.encode_shard`, the
same code, so the same bytes as here with the same split). Either way this process writes the
index once, when every shard is there. On a cluster the inputs and the collection folder must be
on a file system every worker and this process see at the same paths (NFS, Lustre, a mounted
bucket), and workers should run one thread each (``--nthreads 1``): the encoder holds the GIL.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from ..codec.encoder import EncoderSettings
from ..codec.errors import InvalidParameterError
from ..formats.collection import INDEX_NAME, SHARD_CLIPS, Shard, read_index, shard_files, write_index
from ..formats.container import SUFFIX, Archive
from .batch import Stopped, Target, check_leftovers, encode_shard, find_inputs, made_here, plan_names, resume_target, run_targets

__all__ = ["plan_collection", "encode_collection", "connect", "run_on_cluster", "existing_shards", "writer_lock"]


def existing_shards(folder: Path) -> list[Shard]:
    """The shards of the collection at ``folder``: none for a new (absent or empty) folder."""
    if (folder / INDEX_NAME).exists():
        return read_index(folder)
    if folder.exists():
        if not folder.is_dir():
            raise InvalidParameterError(f"{folder}: is a file; --into takes a collection folder (new or existing)")
        others = [p.name for p in folder.iterdir() if not p.name.startswith(".") and not (p.name.startswith("shard-") and p.name.endswith(SUFFIX))]
        if others:
            raise InvalidParameterError(f"{folder}: is a folder with other files in it ({', '.join(sorted(others)[:3])}) "
                                        f"and no {INDEX_NAME}: not a collection; give a new or empty folder")
    elif not folder.parent.is_dir():
        raise InvalidParameterError(f"{folder}: the folder {folder.parent} does not exist")
    return []


def plan_collection(inputs: list[Path], folder: Path, settings: EncoderSettings, shard_clips: int = SHARD_CLIPS,
                    resume: bool = False) -> tuple[list[Shard], list[Target], list[dict]]:
    """``(the collection's shards, the new shards as targets, the inputs already in it)``.

    Clip names come from the file names, numbered past repeats within the command; a name the
    collection already holds is refused (InvalidParameterError), except with ``resume`` for a
    clip made from the same file with the same settings, which is left out as already there.
    Inputs are grouped in order into shards of at most ``shard_clips`` clips."""
    if not (isinstance(shard_clips, int) and shard_clips >= 1):
        raise InvalidParameterError(f"shard_clips must be a positive integer, got {shard_clips!r}")
    existing = existing_shards(folder)
    names = plan_names([p.stem for p in inputs])
    where = {n: s for s in existing for n in s.clips}
    keep, present, clashes = [], [], []
    if where and any(n in where for n in names):
        with Archive(folder) as coll:
            for p, n in zip(inputs, names):
                if n not in where:
                    keep.append((p, n))
                    continue
                info = coll.info(n)
                why = made_here(info["config"], info, p, settings)
                if resume and why is None:
                    present.append({"clip": n, "input": str(p), "shard": where[n].file})
                else:
                    clashes.append(f"{p} (clip {n!r} is in {where[n].file}{'; ' + why if resume else ''})")
    else:
        keep = list(zip(inputs, names))
    if clashes:
        raise InvalidParameterError(
            f"{folder}: {len(clashes)} input(s) would take clip names it already holds: {'; '.join(clashes[:3])}"
            f"{' ...' if len(clashes) > 3 else ''}. Clip names are unique in a collection: rename the file"
            + ("" if resume else ", or pass --resume to leave out inputs already in it (same file, same settings)"))
    groups = [keep[a : a + shard_clips] for a in range(0, len(keep), shard_clips)]
    files = shard_files(existing, len(groups))
    targets = [Target(folder / f, [p for p, _ in g], [n for _, n in g], shard=True) for f, g in zip(files, groups)]
    return existing, targets, present


def encode_collection(inputs, collection, settings: EncoderSettings | None = None, *, client=None, jobs: int | None = None,
                      shard_clips: int = SHARD_CLIPS, resume: bool = False, skip_bad: bool = False,
                      read_options: dict | None = None, on_start=None, on_clip=None, on_target=None) -> dict:
    """Add the clips of ``inputs`` (files or folders) to the collection folder ``collection``
    (made when new) as new shards, then replace its index once, atomically.

    ``client``: a `dask.distributed.Client`: each shard is encoded and written by a worker
    (the inputs and the collection must be on a file system every worker and this process
    share); None: here, on ``jobs`` processes (default: all cores). ``resume``: keep the shards
    and partial outputs an interrupted run left, and leave out inputs already in the collection.
    Returns ``{"collection", "shards" (new, in order), "rows", "skipped", "present", "index_bytes"}``.
    Raises `Stopped` when interrupted: the collection is then as it was."""
    settings = settings or EncoderSettings()
    folder = Path(collection)
    files = find_inputs(inputs)
    if not files:
        raise InvalidParameterError("no BVH or AMC files found in " + ", ".join(map(str, inputs)))
    existing_shards(folder)  # a bad folder fails before anything is made
    new = not folder.exists()
    folder.mkdir(exist_ok=True)
    try:
        with writer_lock(folder):
            return _encode_collection(files, folder, settings, client, jobs, shard_clips, resume, skip_bad,
                                      read_options or {}, on_start, on_clip, on_target)
    finally:
        if new and not (folder / INDEX_NAME).exists() and {p.name for p in folder.iterdir()} <= {".lock"}:
            (folder / ".lock").unlink(missing_ok=True)
            folder.rmdir()  # made for nothing


@contextlib.contextmanager
def writer_lock(folder: Path):
    """One writer at a time: an exclusive lock on ``folder/.lock`` (POSIX flock, released by
    the system when the process dies), else InvalidParameterError."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): one writer is the user's care
        yield
        return
    path = folder / ".lock"
    with open(path, "a") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InvalidParameterError(f"{folder}: another mocodec is adding to this collection; wait for it to "
                                        "finish (one writer at a time)") from None
        try:
            yield
        finally:  # the file stays: unlinking it would let a second writer lock a new one while a third holds the old
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def _encode_collection(files, folder, settings, client, jobs, shard_clips, resume, skip_bad, opts, on_start, on_clip,
                       on_target):
    existing, targets, present = plan_collection(files, folder, settings, shard_clips, resume)
    out = {"collection": str(folder), "shards": [], "rows": [], "skipped": [], "present": present, "index_bytes": 0}
    if not targets:
        return out
    if client is None:
        written, skipped = run_targets(targets, settings, opts, jobs=jobs, skip_bad=skip_bad, resume=resume,
                                       on_start=on_start, on_clip=on_clip, on_target=on_target)
    else:
        written, skipped = run_on_cluster(client, targets, settings, opts, skip_bad=skip_bad, resume=resume,
                                          on_start=on_start, on_clip=on_clip, on_target=on_target)
    if not written:
        raise InvalidParameterError(f"no input could be encoded ({len(skipped)} skipped; the first: {skipped[0]['error']})")
    for w in written:  # every shard there, as the index will say (a worker may write where this process cannot see)
        p = Path(w["path"])
        if not p.is_file() or p.stat().st_size != w["shard"].bytes:
            raise InvalidParameterError(f"{p}: the shard a worker wrote is not here: the collection folder must be on "
                                        "a file system every worker and this process share")
    out["index_bytes"] = write_index(folder, existing + [w["shard"] for w in written])
    with Archive(folder):  # the new index reads back
        pass
    out.update(shards=written, rows=[r for w in written for r in w["rows"]], skipped=skipped)
    return out


def _distributed():
    try:
        import dask.distributed as dd
    except ImportError:
        raise InvalidParameterError("encoding on a cluster needs dask.distributed: pip install 'mocodec[cluster]'") from None
    return dd


def connect(address: str):
    """A `dask.distributed.Client` for a scheduler address (``tcp://host:8786``) or a scheduler
    file (the JSON that ``dask scheduler --scheduler-file`` and dask-jobqueue write)."""
    from pathlib import Path

    dd = _distributed()
    try:
        if Path(address).is_file():
            return dd.Client(scheduler_file=address)
        return dd.Client(address, timeout="30s")
    except (OSError, TimeoutError) as e:
        raise InvalidParameterError(f"--scheduler {address}: cannot reach a Dask scheduler there ({e})") from None


def run_on_cluster(client, targets: list[Target], settings: EncoderSettings, read_opts: dict, *, skip_bad: bool = False,
                   resume: bool = False, on_start=None, on_clip=None, on_target=None) -> tuple[list, list]:
    """`batch.run_targets` with one Dask task per target: ``(written targets in order, skipped)``.
    Raises `Stopped` (with the shards already written) when interrupted or when a task fails;
    a shard is written whole or not at all, so no partial outputs are kept."""
    dd = _distributed()
    if not resume:
        check_leftovers(targets)
    written: dict[int, dict] = {}
    skipped: list[dict] = []
    total = sum(len(t.inputs) for t in targets)
    count = 0
    if on_start:
        on_start(total)
    pending = []
    for k, t in enumerate(targets):
        kind, got = resume_target(t, settings) if resume else ("none", None)
        if kind == "written":
            written[k] = got
            count += len(t.inputs)
            if on_target:
                on_target(got)
        else:  # a partial output left by a local run is taken back by the worker (resume)
            pending.append(k)
    futures = client.map(encode_shard, [(targets[k], settings, read_opts, skip_bad, resume) for k in pending], pure=False)
    of = {f.key: k for f, k in zip(futures, pending)}
    try:
        for fut in dd.as_completed(futures):
            res = fut.result()  # a worker's exception is raised here
            k = of[fut.key]
            for w in res["written"]:
                written[k] = w
                for row in w["rows"]:
                    count += 1
                    if on_clip:
                        on_clip(row, count, total)
                if on_target:
                    on_target(w)
            for s in res["skipped"]:
                skipped.append(s)
                count += 1
                if on_clip:
                    on_clip({"input": s["file"], "error": s["error"]}, count, total)
    except BaseException as e:
        client.cancel(futures)
        finished = sum(len(w["rows"]) for w in written.values())
        raise Stopped(None if isinstance(e, KeyboardInterrupt) else e, [written[k] for k in sorted(written)],
                      finished=finished, total=total) from e
    return [written[k] for k in sorted(written)], skipped
