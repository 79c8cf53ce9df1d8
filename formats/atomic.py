"""Outputs that are whole or absent, and inputs that are never overwritten.

An output is written to a temporary file beside the target, then renamed over it: a failure at
any point (a full disk, an exception, Ctrl-C) leaves the target as it was and removes the
temporary file, so no half-written output ever carries the target's name. While a process
writes a target it holds a lock on it (an flock of ``.NAME.lock`` beside it), so a second
writer of the same target fails at once instead of both reporting success; `check_output`
takes that lock up front, before the long work, and says at once when the folder cannot be
written. A temporary file left by a writer that was killed (``kill -9``) is removed the next
time the same target is written: the lock proves its writer is gone.

A decode never overwrites an input: `refuse_overwrite_input` (the same file) and `is_source`
(the file a clip was encoded from, by name, size and SHA-256, from `source_record`).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import re
import tempfile
from pathlib import Path

from ..codec.errors import InvalidParameterError, OutputError

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; outputs are still atomic
    fcntl = None

__all__ = ["atomic_writer", "atomic_path", "check_output", "release_output", "release_outputs",
           "refuse_overwrite_input", "source_record", "is_source", "write_new"]

# targets this process has claimed (`check_output`), by absolute path: (lock file, its descriptor)
_held: dict[str, tuple[Path, int]] = {}


def _key(target: Path) -> str:
    return os.path.abspath(target)


def _folder(target: Path) -> Path:
    return target.parent if str(target.parent) else Path(".")


def check_output(path) -> Path:
    """Check that ``path`` can be written, and claim it for this process until it is written
    (`atomic_path`) or released (`release_output`, `release_outputs`, or the process ending).

    Call it before long work: a missing folder (InvalidParameterError), a folder that cannot be
    written or another process writing the same target (`OutputError`) is then said at once,
    naming ``path``. Claiming a target again in the same process is free. Temporary files of
    earlier writers of ``path`` that were killed are removed."""
    target = Path(path)
    folder = _folder(target)
    if not folder.is_dir():
        raise InvalidParameterError(f"{target}: the folder {folder} does not exist")
    if target.is_dir():
        raise InvalidParameterError(f"{target}: is a folder, expected a file name")
    key = _key(target)
    if key in _held:
        return target
    lock = folder / f".{target.name}.lock"
    for _ in range(8):  # retried only when the lock file was replaced between open and flock
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as e:
            raise OutputError(f"{target}: cannot write in the folder {folder} ({e.strerror}); nothing was written",
                              str(target)) from None
        if fcntl is None:
            break
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(f"{target}: another mocodec process is writing it now; wait for it to finish, or choose "
                              f"another output", str(target)) from None
        # a writer that just finished removes the lock file after we opened it: then ours is
        # not the file at that name any more, and another process may lock the new one
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except OSError:
            same = False
        if same:
            break
        os.close(fd)
    else:
        raise OutputError(f"{target}: another mocodec process is writing it now; wait for it to finish, or choose "
                          f"another output", str(target))
    _held[key] = (lock, fd)
    if fcntl is not None:
        _remove_stale(folder, target.name)
    return target


def _remove_stale(folder: Path, name: str) -> None:
    """Temporary files of ``name`` (``.NAME.XXXXXXXX.tmp``, as `atomic_path` makes them): with
    the target's lock held, no live writer owns one, so each is what a killed writer left."""
    pattern = re.compile(r"\." + re.escape(name) + r"\.[a-z0-9_]{8}\.tmp")
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def release_output(path) -> None:
    """Give up the claim on ``path`` (removes its lock file); nothing when it is not claimed."""
    held = _held.pop(_key(Path(path)), None)
    if held is not None:
        lock, fd = held
        with contextlib.suppress(OSError):
            os.unlink(lock)  # before closing: a process waiting on this file sees it replaced
        with contextlib.suppress(OSError):
            os.close(fd)


def release_outputs() -> None:
    """Give up every claim this process holds (the command line does it when a command ends)."""
    for key in list(_held):
        release_output(key)


atexit.register(release_outputs)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path in the target's folder; on success rename it to ``path``. The
    target is claimed (`check_output`) while it is written and released afterwards; an
    OSError while writing (a full disk) becomes an `OutputError` naming ``path``."""
    target = Path(path)
    check_output(target)
    try:
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=_folder(target))
        except OSError as e:
            raise OutputError(f"{target}: cannot write in the folder {_folder(target)} ({e.strerror}); nothing was written",
                              str(target)) from None
        os.close(fd)
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
            yield Path(tmp)
            os.replace(tmp, target)
        except BaseException as e:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            if isinstance(e, OSError) and not isinstance(e, OutputError):
                raise OutputError(f"{target}: could not be written ({e.strerror or e}); it was left as it was",
                                  str(target)) from None
            raise
    finally:
        release_output(target)


@contextlib.contextmanager
def atomic_writer(path, mode: str = "w"):
    """Open a temporary file for writing (text ``"w"`` or binary ``"wb"``); rename on success."""
    with atomic_path(path) as tmp:
        kwargs = {"encoding": "utf-8", "newline": "\n"} if "b" not in mode else {}
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def refuse_overwrite_input(output, inputs) -> None:
    """InvalidParameterError when ``output`` names one of ``inputs``: an input is never overwritten."""
    out = Path(output)
    if not out.exists():
        return
    for src in inputs:
        with contextlib.suppress(OSError):
            if os.path.samefile(out, src):
                raise InvalidParameterError(f"{out}: is also an input; refusing to overwrite it (choose another output name)")


def source_record(path) -> dict:
    """What a clip's metadata says of its source file (SPEC 4, informative): ``{"file": name,
    "bytes": size, "sha256": hex digest}``, so that a decode can recognise the file later."""
    p = Path(path)
    digest = hashlib.sha256()
    with open(p, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return {"file": p.name, "bytes": p.stat().st_size, "sha256": digest.hexdigest()}


def is_source(path, record) -> bool:
    """Whether the existing file ``path`` is the source ``record`` describes (`source_record`,
    or the metadata's ``source``): same name and size, and the same SHA-256 where it says one."""
    if not isinstance(record, dict):
        return False
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return False
    if record.get("file") != p.name or record.get("bytes") != st.st_size:
        return False
    if "sha256" not in record:
        return True  # name and size: treat it as the source (refusing is the safe side)
    try:
        return source_record(p)["sha256"] == record["sha256"]
    except OSError:
        return True


def write_new(path, data: bytes) -> Path:
    """Write ``data`` as a new file at ``path``, atomically and never over an existing file:
    a temporary file beside it, then a hard link to the name (which fails if the name is
    taken, even by a file made in the meantime); InvalidParameterError if it exists."""
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if target.exists() or target.is_symlink():
        raise InvalidParameterError(f"{target}: already exists; refusing to overwrite it")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        try:
            os.link(tmp, target)
        except FileExistsError:
            raise InvalidParameterError(f"{target}: already exists; refusing to overwrite it") from None
        except OSError:  # a file system without hard links: the check above, then a rename
            if target.exists():
                raise InvalidParameterError(f"{target}: already exists; refusing to overwrite it") from None
            os.replace(tmp, target)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return target
