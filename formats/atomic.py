"""Atomic output: write to a temporary file beside the target, then rename over it.

A failure at any point (an exception, Ctrl-C) leaves the target as it was and removes the
temporary file, so no half-written output ever carries the target's name.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from ..codec.errors import InvalidParameterError

__all__ = ["atomic_writer", "atomic_path", "refuse_overwrite_input", "write_new"]


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path in the target's folder; on success rename it to ``path``."""
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InvalidParameterError(f"{target}: the folder {folder} does not exist")
    if target.is_dir():
        raise InvalidParameterError(f"{target}: is a folder, expected a file name")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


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
