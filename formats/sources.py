"""Where an archive's bytes come from: a local file, a URL (through fsspec), or a file object.

An `Archive` asks libhdf5 (through h5py) only for the file's structure: the superblock, the
object headers and the attributes (the catalog), which mocodec's writer places at the start of
the file. The clips' frames it then reads itself, as exact byte ranges of ``/frames`` (its
storage is one contiguous extent, found once through h5py), so a pose, a frame range or a clip
costs one read of just its bytes: a ``pread`` on a local file, one range request on a server.

    open_source("walk.mch5")                            # a local file
    open_source("https://host/walk.mch5")               # any fsspec URL (the `remote` extra)
    open_source("s3://bucket/walk.mch5", {"anon": True})  # storage_options go to fsspec
    open_source(fs.open("walk.mch5"))                   # an open binary file object

Remote structure reads go through a block cache (aligned blocks of `STRUCTURE_BLOCK` bytes, at
most `STRUCTURE_BLOCKS` kept), so opening a file costs a request or two (and one for its size);
frames are fetched uncached, as exact ranges (an `Archive` keeps what it decoded).
"""

from __future__ import annotations

import io
import os
import threading
import warnings
from collections import OrderedDict
from pathlib import Path

from ..codec.errors import CorruptDataError, FormatError, InputNotFoundError, InvalidParameterError

__all__ = ["Source", "open_source", "is_url", "STRUCTURE_BLOCK"]

# A remote file's structure (superblock, object headers, catalog, shared skeletons and the
# dictionary when they are small) lies in its first bytes, before /frames: 972 bytes for one
# 3,261-frame clip, 5,326 for 20 HDM05 clips with their dictionary (benchmarks/bench_reading.py's
# archives), so one block opens most files.
STRUCTURE_BLOCK = 16 << 10
STRUCTURE_BLOCKS = 32  # at most 512 KiB of structure kept per open file


def is_url(source) -> bool:
    """Whether ``source`` is a string naming a URL (``scheme://...``) rather than a local path."""
    return isinstance(source, str) and "://" in source and not source.startswith("file://") and not Path(source).exists()


class Source:
    """An archive's bytes: ``name`` (for messages), ``size``, ``h5`` (the h5py File, for the
    structure), ``read(offset, length)`` (exact bytes; CorruptDataError past the end)."""

    name: str
    size: int
    h5 = None

    def read(self, offset: int, length: int) -> bytes:
        if offset < 0 or length < 0 or offset + length > self.size:
            raise CorruptDataError(f"{self.name}: a frame lies past the end of the file ({offset + length:,} > "
                                   f"{self.size:,} bytes); the file is truncated (that part is not decoded)")
        out = self._read(offset, length)
        if len(out) != length:
            raise CorruptDataError(f"{self.name}: read {len(out):,} of {length:,} bytes at {offset:,}; the file is "
                                   f"truncated or changed while open (that part is not decoded)")
        return out

    def _read(self, offset: int, length: int) -> bytes:
        raise NotImplementedError

    def close(self) -> None:
        # the h5py file first: it reads through the file object below it
        if self.h5 is not None:
            self.h5.close()
            self.h5 = None


def _h5_open(target, name: str):
    import h5py

    try:
        # libhdf5 never follows an external link here (the container refuses every link that is
        # not a hard one before it is traversed)
        return h5py.File(target, "r", locking=False) if isinstance(target, str) else h5py.File(target, "r")
    except OSError as e:
        raise FormatError(f"{name}: not a mocodec file (not HDF5, or truncated: {str(e)[:200]})") from None


class _Local(Source):
    def __init__(self, path: str):
        p = Path(path)
        if not p.exists():
            raise InputNotFoundError(f"{p}: no such file", str(p))
        if p.is_dir():
            raise InputNotFoundError(f"{p}: is a folder, expected a file", str(p))
        if not p.is_file():  # a FIFO or a device would block or never end
            raise InputNotFoundError(f"{p}: is not a regular file", str(p))
        self.name = str(p)
        self._fd = os.open(p, os.O_RDONLY | getattr(os, "O_BINARY", 0))
        try:
            self.size = os.fstat(self._fd).st_size
            self.h5 = _h5_open(self.name, self.name)
        except BaseException:
            os.close(self._fd)
            raise

    def _read(self, offset, length):
        return os.pread(self._fd, length, offset)  # no shared file position: safe beside h5py's handle

    def close(self):
        super().close()
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _FileObject(Source):
    """A seekable binary file object the caller opened (and closes)."""

    def __init__(self, fileobj, name: str | None = None):
        for attr in ("read", "seek", "tell"):
            if not callable(getattr(fileobj, attr, None)):
                raise InvalidParameterError(f"Archive: expected a path, a URL or a binary file object with read, seek "
                                            f"and tell, got {type(fileobj).__name__}")
        self.name = name or str(getattr(fileobj, "path", None) or getattr(fileobj, "name", None) or f"<{type(fileobj).__name__}>")
        self._f = fileobj
        self._lock = threading.Lock()  # h5py and the frames share the file position
        try:
            self.size = fileobj.seek(0, io.SEEK_END)
            fileobj.seek(0)
        except (OSError, ValueError) as e:
            raise InvalidParameterError(f"{self.name}: the file object cannot seek ({e})") from None
        if isinstance(fileobj, io.TextIOBase):
            raise InvalidParameterError(f"{self.name}: a text file object; open it in binary mode ('rb')")
        self.h5 = _h5_open(fileobj, self.name)

    def _read(self, offset, length):
        with self._lock:
            self._f.seek(offset)
            return bytes(self._f.read(length))


class _Fsspec(_FileObject):
    """A URL through fsspec: the structure through `_Blocks` (cached aligned blocks), the frames
    as exact ranges."""

    def __init__(self, url: str, storage_options: dict | None):
        fs = _filesystem(url, storage_options)
        path = fs._strip_protocol(url)
        try:
            size = int(fs.size(path))
        except FileNotFoundError:
            raise InputNotFoundError(f"{url}: no such file", url) from None
        except (OSError, ValueError, TypeError) as e:
            raise InputNotFoundError(f"{url}: cannot be opened ({str(e)[:200]})", url) from None
        self._blocks = _Blocks(fs, path, size, url)
        super().__init__(self._blocks, url)

    def _read(self, offset, length):
        return self._blocks.fetch(offset, offset + length)


class _Blocks(io.RawIOBase):
    """A read-only, seekable file over ranges of ``fs``'s ``path``, for h5py: reads whole aligned
    blocks of `STRUCTURE_BLOCK` bytes, keeps the last `STRUCTURE_BLOCKS`. A server that ignores
    range requests (it answers with the whole file, as ``python -m http.server`` does) is read
    once whole, with a warning, and served from memory after that."""

    def __init__(self, fs, path: str, size: int, name: str):
        self.fs, self.path, self.size, self.name = fs, path, size, name
        self.pos = 0
        self.blocks: OrderedDict = OrderedDict()
        self.whole: bytes | None = None

    def readable(self):
        return True

    def seekable(self):
        return True

    def seek(self, offset, whence=io.SEEK_SET):
        self.pos = {io.SEEK_SET: 0, io.SEEK_CUR: self.pos, io.SEEK_END: self.size}[whence] + offset
        return self.pos

    def tell(self):
        return self.pos

    def readinto(self, b):
        lo, hi = self.pos, min(self.size, self.pos + len(b))
        if hi <= lo:
            return 0
        first, last = lo // STRUCTURE_BLOCK, (hi - 1) // STRUCTURE_BLOCK
        missing = [i for i in range(first, last + 1) if i not in self.blocks]
        if missing:  # one request for the missing run
            a, z = missing[0] * STRUCTURE_BLOCK, min(self.size, (missing[-1] + 1) * STRUCTURE_BLOCK)
            data = self.fetch(a, z)
            for i in range(missing[0], missing[-1] + 1):
                self.blocks[i] = data[(i - missing[0]) * STRUCTURE_BLOCK : (i - missing[0] + 1) * STRUCTURE_BLOCK]
        parts = []
        for i in range(first, last + 1):
            self.blocks.move_to_end(i)
            parts.append(self.blocks[i])
        while len(self.blocks) > STRUCTURE_BLOCKS:
            self.blocks.popitem(last=False)
        out = b"".join(parts)[lo - first * STRUCTURE_BLOCK : hi - first * STRUCTURE_BLOCK]
        b[: len(out)] = out
        self.pos += len(out)
        return len(out)

    def fetch(self, lo: int, hi: int) -> bytes:
        """Bytes ``lo:hi`` of the file, in one range request."""
        if hi <= lo:
            return b""
        if self.whole is not None:
            return self.whole[lo:hi]
        try:
            data = self.fs.cat_file(self.path, start=lo, end=hi)
        except (OSError, ValueError) as e:
            raise CorruptDataError(f"{self.name}: cannot read bytes {lo:,}-{hi:,} ({str(e)[:200]})") from None
        if len(data) > hi - lo and len(data) == self.size:
            warnings.warn(f"{self.name}: the server ignores range requests; the whole file was downloaded "
                          f"({self.size:,} bytes)", RuntimeWarning, stacklevel=2)
            self.whole = data
            return data[lo:hi]
        return data

def _filesystem(url: str, storage_options: dict | None):
    """fsspec's file system for ``url``; InvalidParameterError naming what is missing."""
    try:
        import fsspec
    except ImportError:
        raise InvalidParameterError(f"{url}: reading a URL needs fsspec: pip install 'mocodec[remote]'") from None
    try:
        return fsspec.core.url_to_fs(url, **(storage_options or {}))[0]
    except (ImportError, ValueError, TypeError) as e:  # an unknown protocol or option, or its package missing
        raise InvalidParameterError(f"{url}: fsspec cannot open it ({str(e)[:200]})") from None


def open_source(source, storage_options: dict | None = None) -> Source:
    """The `Source` of ``source``: a local path (str or os.PathLike), a URL (a ``scheme://``
    string that is not a local path; ``storage_options`` go to fsspec), or an open binary file
    object (read, seek, tell)."""
    if isinstance(source, (str, os.PathLike)) and not is_url(source):
        if storage_options:
            raise InvalidParameterError(f"{source}: storage_options apply to URLs only (this is a local path)")
        s = os.fspath(source)
        return _Local(s[7:] if s.startswith("file://") else s)
    if isinstance(source, str):
        return _Fsspec(source, storage_options)
    if storage_options:
        raise InvalidParameterError("storage_options apply to URLs only; open the file object with them instead")
    return _FileObject(source)


class _RemoteFolder:
    """A collection (SPEC 9) at a URL, for `collection.Collection`: the index's bytes, a shard's
    size and a shard opened with ``opener`` (`container.Archive`) at its URL, ``storage_options``
    passed on. Shard names are checked before they become URLs, as local ones before they
    become paths."""

    def __init__(self, fs, base: str, root: str, index: bytes, storage_options: dict | None, opener):
        self.fs, self.base, self.root, self.index = fs, base, root, index
        self.options, self.opener = storage_options, opener

    def read_index(self) -> bytes:
        from .collection import INDEX_MAX_BYTES, INDEX_NAME

        if len(self.index) > INDEX_MAX_BYTES:
            raise FormatError(f"{self.root}/{INDEX_NAME}: the collection index is more than {INDEX_MAX_BYTES:,} bytes; "
                              f"not read")
        return self.index

    def path(self, name: str) -> str:
        from .names import is_shard_file

        if not is_shard_file(name):  # parse_index checked it; a second guard
            raise FormatError(f"{self.root}: shard name {name!r:.100} is not a plain file name")
        return f"{self.root}/{name}"

    def size(self, name: str) -> int:
        url = self.path(name)
        try:
            return int(self.fs.size(f"{self.base}/{name}"))
        except FileNotFoundError:
            raise CorruptDataError(f"{self.root}: shard {name} is missing (the index names it); its clips cannot be read") from None
        except (OSError, TypeError) as e:
            raise CorruptDataError(f"{url}: its size cannot be read ({str(e)[:200]})") from None

    def open(self, name: str):
        return self.opener(self.path(name), storage_options=self.options)


def remote_collection(url: str, storage_options: dict | None, opener) -> _RemoteFolder | None:
    """The collection at ``url`` (its folder, ending in ``/`` or not, or its index file), or None
    when ``url`` names a file. A URL ending in ``.mch5`` is a file; any other is a collection when
    ``index.mcc`` is there (one request)."""
    from .collection import INDEX_MAX_BYTES, INDEX_NAME

    root = url.rstrip("/")
    if root.endswith(".mch5"):
        return None
    if root.endswith("/" + INDEX_NAME):
        root = root[: -len(INDEX_NAME) - 1]
    fs = _filesystem(root, storage_options)
    base = fs._strip_protocol(root) if hasattr(fs, "_strip_protocol") else root
    try:  # the index itself, in one request (at most INDEX_MAX_BYTES + 1 of it: a longer one is refused)
        index = fs.cat_file(f"{base}/{INDEX_NAME}", start=0, end=INDEX_MAX_BYTES + 1)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        return None
    except (OSError, ValueError) as e:
        if url.endswith("/") or url.rstrip("/").endswith(INDEX_NAME):  # surely a collection
            raise InputNotFoundError(f"{root}/{INDEX_NAME}: cannot be read ({str(e)[:200]})", root) from None
        return None
    return _RemoteFolder(fs, base, root, index, storage_options, opener)
