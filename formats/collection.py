"""A collection (SPEC.md 9): a folder of mocodec files, the shards, named by one index file.

    COLLECTION/
        index.mcc           line 1: "mocodec-collection <version> <CRC-32 of the rest, 8 hex digits>"
                            then UTF-8 JSON: {"shards": [{"file", "bytes", "catalog_crc32",
                            "clips", "frames"}, ...], "writer": ...}
        shard-000000.mch5   an ordinary mocodec file (SPEC 2-8), written once, never changed
        shard-000001.mch5
        ...

A collection grows by whole shards: the new shard files first, under names no index has used,
then the index replaced in one rename. At every moment the index names complete shards only, so
a reader (or a crash) sees the collection before or after a growth, never between. Files the
index does not name (a shard of an interrupted run, a partial output) are not part of it.

A shard is reached only through the index: its name must be a plain file name (no separator,
no ``..``) of a regular file inside the folder, and its size and catalog checksum must be the
index's, so a truncated, swapped or replaced shard is reported, never read as another.
`Collection` reads the folder through `_Folder`, so a reader of another store (fsspec, HTTP)
needs only another `_Folder`.
"""

from __future__ import annotations

import json
import os
import re
import stat
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from ..codec.encoder import WRITER
from ..codec.errors import CorruptDataError, FormatError, InputNotFoundError, InvalidParameterError, UnsupportedVersionError
from .atomic import atomic_writer
from .names import is_safe_name, is_shard_file, name_problem, shown

__all__ = ["INDEX_NAME", "COLLECTION_FORMAT", "COLLECTION_VERSION", "Shard", "Collection", "is_collection",
           "read_index", "write_index", "shard_files", "SHARD_CLIPS"]

INDEX_NAME = "index.mcc"
COLLECTION_FORMAT = "mocodec-collection"
COLLECTION_VERSION = 1  # append-only history in SPEC.md 9; a reader reads the versions it knows
INDEX_MAX_BYTES = 1 << 30  # a sane bound before reading an index whole (10,000 clips take ~0.5 MB)
OPEN_SHARDS = 16  # shard files a reader keeps open at once
SHARD_CLIPS = 64  # clips a shard holds at most, by default (docs/archives.md: size, cluster balance)

_HEADER = re.compile(rb"mocodec-collection (\d{1,9}) ([0-9a-f]{8})")


@dataclass(frozen=True)
class Shard:
    """One index entry: a shard file's name, size, catalog CRC-32, and its clips in order with
    their frame counts."""

    file: str
    bytes: int
    catalog_crc32: int
    clips: tuple[str, ...]
    frames: tuple[int, ...]

    def to_json(self) -> dict:
        return {"file": self.file, "bytes": self.bytes, "catalog_crc32": self.catalog_crc32,
                "clips": list(self.clips), "frames": list(self.frames)}


def _is_int(v, lo: int, hi: int) -> bool:
    return type(v) is int and lo <= v <= hi


def _shard(entry, where: str) -> Shard:
    """An index entry checked (SPEC 9.2): FormatError naming what is wrong."""
    if not isinstance(entry, dict):
        raise FormatError(f"{where}: a shard entry is not an object ({entry!r:.100})")
    file = entry.get("file")
    if not is_shard_file(file):
        raise FormatError(f"{where}: shard file name {file!r:.100} is not a plain .mch5 file name "
                          "(letters, digits, _ . -, no separator or '..')")
    clips, frames = entry.get("clips"), entry.get("frames")
    if not (_is_int(entry.get("bytes"), 0, 1 << 62) and _is_int(entry.get("catalog_crc32"), 0, 0xFFFFFFFF)):
        raise FormatError(f"{where}: shard {file}: bytes and catalog_crc32 must be non-negative integers")
    bad = next((c for c in clips if not is_safe_name(c)), None) if isinstance(clips, list) else None
    if not (isinstance(clips, list) and clips and isinstance(frames, list) and len(frames) == len(clips)
            and bad is None and all(_is_int(t, 1, 1 << 62) for t in frames)):
        why = f" (clip {shown(repr(bad))}: {name_problem(bad)})" if bad is not None else ""
        raise FormatError(f"{where}: shard {file}: clips must be a non-empty list of clip names (no separator, "
                          f"'..' or control character) and frames one positive integer per clip{why}")
    return Shard(file, entry["bytes"], entry["catalog_crc32"], tuple(clips), tuple(frames))


def parse_index(data: bytes, where: str) -> tuple[list[Shard], dict]:
    """SPEC 9.1-9.2: the shards an index file's bytes name, checked, and its JSON object."""
    line, sep, body = data.partition(b"\n")
    m = _HEADER.fullmatch(line)
    if not sep or not m:
        raise FormatError(f"{where}: not a mocodec collection index (its first line is not "
                          f"'{COLLECTION_FORMAT} <version> <crc32>')")
    version = int(m.group(1))
    if not 1 <= version <= COLLECTION_VERSION:
        raise UnsupportedVersionError(f"{where}: collection format version {version}; this mocodec reads "
                                      f"version {COLLECTION_VERSION} (upgrade mocodec)")
    if zlib.crc32(body) != int(m.group(2), 16):
        raise CorruptDataError(f"{where}: checksum mismatch; the index is damaged (no shard is read through it)")
    try:
        doc = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise FormatError(f"{where}: its JSON does not parse ({str(e)[:100]})") from None
    entries = doc.get("shards") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise FormatError(f"{where}: no shards (the JSON needs a non-empty 'shards' list)")
    shards = [_shard(e, where) for e in entries]
    files, names = set(), set()
    for s in shards:
        if s.file in files:
            raise FormatError(f"{where}: shard {s.file} is listed twice")
        files.add(s.file)
        for n in s.clips:
            if n in names:
                raise FormatError(f"{where}: clip {n!r} is in two shards; clip names are unique in a collection")
            names.add(n)
    return shards, doc


def index_bytes(shards: list[Shard]) -> bytes:
    """The index file naming ``shards`` (SPEC 9.1)."""
    body = json.dumps({"shards": [s.to_json() for s in shards], "writer": WRITER}, separators=(",", ":"),
                      ensure_ascii=False).encode("utf-8") + b"\n"
    return f"{COLLECTION_FORMAT} {COLLECTION_VERSION} {zlib.crc32(body):08x}\n".encode() + body


def write_index(folder, shards: list[Shard]) -> int:
    """Replace the collection's index by one naming ``shards``, atomically (a temporary file,
    fsync, one rename); returns its size in bytes. Every shard must already be complete."""
    data = index_bytes(shards)
    _sync_folder(folder)  # the new shards' names on storage before an index names them
    with atomic_writer(Path(folder) / INDEX_NAME, "wb") as f:
        f.write(data)
    _sync_folder(folder)
    return len(data)


def _sync_folder(folder) -> None:
    """fsync a folder: the renames in it reach storage (where the system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # not every file system syncs a folder
        pass
    finally:
        os.close(fd)


class _Folder:
    """A collection's files on the local file system: the index's bytes, a shard's size, a
    shard opened with ``opener`` (`container.Archive`). Names are checked before they become paths."""

    def __init__(self, path: Path, opener):
        self.root = path
        self.real = path.resolve()
        self.opener = opener

    def read_index(self) -> bytes:
        p = self.root / INDEX_NAME
        try:
            st = os.stat(p)
            if not stat.S_ISREG(st.st_mode):
                raise FormatError(f"{p}: the collection index is not a regular file")
            if st.st_size > INDEX_MAX_BYTES:
                raise FormatError(f"{p}: the collection index is {st.st_size:,} bytes, more than a sane index "
                                  f"({INDEX_MAX_BYTES:,}); not read")
            with open(p, "rb") as f:  # the size it has, not the limit: read(n) allocates n first
                data = f.read(st.st_size + 1)
            if len(data) > st.st_size:
                raise FormatError(f"{p}: the collection index grew while it was read; not read")
            return data
        except FileNotFoundError:
            raise InputNotFoundError(f"{self.root}: no {INDEX_NAME} in it: not a mocodec collection", str(self.root)) from None

    def path(self, name: str) -> Path:
        """The shard file ``name`` of the index: a regular file inside the folder, else FormatError."""
        if not is_shard_file(name):  # parse_index checked it; a second guard
            raise FormatError(f"{self.root}: shard name {name!r:.100} is not a plain file name")
        p = self.root / name
        real = p.resolve()
        if real.parent != self.real:
            raise FormatError(f"{self.root}: shard {name} leads outside the collection folder (a link?); not read")
        try:
            st = os.stat(real)
        except FileNotFoundError:
            raise CorruptDataError(f"{self.root}: shard {name} is missing (the index names it); its clips cannot be read") from None
        if not stat.S_ISREG(st.st_mode):
            raise FormatError(f"{self.root}: shard {name} is not a regular file; not read")
        return real

    def size(self, name: str) -> int:
        return os.stat(self.path(name)).st_size

    def open(self, name: str):
        return self.opener(self.path(name))


def is_collection(path) -> bool:
    """True for a folder holding a collection index, or for the index file itself."""
    p = Path(path)
    return (p.is_dir() and (p / INDEX_NAME).exists()) or (p.name == INDEX_NAME and p.is_file())


def read_index(path) -> list[Shard]:
    """The shards of the collection at ``path`` (its folder), checked."""
    folder = Path(path)
    return parse_index(_Folder(folder, None).read_index(), str(folder / INDEX_NAME))[0]


def shard_files(shards: list[Shard], count: int) -> list[str]:
    """``count`` new shard file names, numbered after every shard of the index."""
    numbers = [int(m.group(1)) for s in shards if (m := re.fullmatch(r"shard-(\d{1,12})\.mch5", s.file))]
    first = max(numbers, default=-1) + 1
    return [f"shard-{n:06d}.mch5" for n in range(first, first + count)]




class Collection:
    """A collection read like one file: ``with Archive(folder) as a: a.decode(a.names[0])``
    (`container.Archive` makes one for a collection folder, ``opener`` itself: it opens a shard).

    ``names`` lists every clip, shard by shard; ``decode``, ``window``, ``pose``, ``keyframes``, ``info``
    and ``decoder`` take a clip name as `Archive`'s do. A shard is opened when one of its clips is first read
    (at most OPEN_SHARDS stay open), and checked then: size, catalog CRC-32, clip names.
    ``frames_of(name)`` and ``shard_of(name)`` answer from the index without opening a shard.
    """

    def __init__(self, path, opener, folder: _Folder | None = None):
        p = Path(path)
        if p.name == INDEX_NAME and p.is_file():
            p = p.parent
        if folder is None:
            if not p.exists():
                raise InputNotFoundError(f"{p}: no such collection", str(p))
            folder = _Folder(p, opener)
        self.path = str(p) if isinstance(folder, _Folder) else folder.root  # a URL stays as it is
        self._folder = folder
        data = folder.read_index()
        self.index_bytes = len(data)
        self.shards, _ = parse_index(data, f"{self.path}/{INDEX_NAME}")
        self._where = {n: i for i, s in enumerate(self.shards) for n in s.clips}
        self._frames = {n: t for s in self.shards for n, t in zip(s.clips, s.frames)}
        self.names = [n for s in self.shards for n in s.clips]
        self._open: OrderedDict = OrderedDict()
        self._files: dict | None = None  # stored source file -> shard (SPEC 11.1), found when first asked

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        while self._open:
            self._open.popitem()[1].close()

    def shard_of(self, name: str) -> Shard:
        i = self._where.get(name)
        if i is None:
            raise InvalidParameterError(f"{self.path}: no clip named {name!r}; it holds {', '.join(self.names[:10])}")
        return self.shards[i]

    def frames_of(self, name: str) -> int:
        self.shard_of(name)
        return self._frames[name]

    def archive(self, i: int):
        """Shard ``i`` open, checked against the index (kept open among the last OPEN_SHARDS)."""
        arc = self._open.get(i)
        if arc is not None:
            self._open.move_to_end(i)
            return arc
        s = self.shards[i]
        where = f"{self.path}: shard {s.file}"
        size = self._folder.size(s.file)
        if size != s.bytes:
            raise CorruptDataError(f"{where} is {size:,} bytes, the index says {s.bytes:,}: truncated or replaced; "
                                   "its clips are not read")
        arc = self._folder.open(s.file)
        try:
            if arc.catalog_crc32 != s.catalog_crc32:
                raise CorruptDataError(f"{where}: its catalog checksum is not the index's: another file than "
                                       "the one indexed (swapped or replaced); its clips are not read")
            if arc.names != list(s.clips):
                raise CorruptDataError(f"{where} holds other clips than the index says")
        except BaseException:
            arc.close()
            raise
        self._open[i] = arc
        if len(self._open) > OPEN_SHARDS:
            self._open.popitem(last=False)[1].close()
        return arc

    def _arc(self, name: str):
        self.shard_of(name)
        return self.archive(self._where[name])

    def decoder(self, name: str):
        return self._arc(name).decoder(name)

    def decode(self, name: str, start: int = 0, stop: int | None = None, tier: int | None = None):
        return self._arc(name).decode(name, start, stop, tier)

    def pose(self, name: str, time: float, tier: int | None = None):
        return self._arc(name).pose(name, time, tier)

    def tiers(self, name: str):
        return self._arc(name).tiers(name)

    def keyframes(self, name: str):
        return self._arc(name).keyframes(name)

    def window(self, name: str, start: int, stop: int):
        return self._arc(name).window(name, start, stop)

    def info(self, name: str) -> dict:
        return self._arc(name).info(name) | {"shard": self.shard_of(name).file}

    @property
    def files(self) -> list[str]:
        """Every stored source file (SPEC 11.1), shard by shard (opens each shard); a path is
        unique over the collection (FormatError when two shards store it)."""
        return list(self._file_shards())

    def _file_shards(self) -> dict:
        if self._files is None:
            where: dict = {}
            for i in range(len(self.shards)):
                for f in self.archive(i).files:
                    if f in where:
                        raise FormatError(f"{self.path}: file {f!r} is stored in two shards "
                                          f"({self.shards[where[f]].file} and {self.shards[i].file})")
                    where[f] = i
            self._files = where
        return self._files

    @property
    def text_bytes(self) -> int:
        return sum(self.archive(i).text_bytes for i in range(len(self.shards)))

    def read_file(self, path: str) -> bytes:
        """A stored source file's bytes, exactly, from the shard that holds it (`Archive.read_file`)."""
        i = self._file_shards().get(path)
        if i is None:
            raise InvalidParameterError(f"{self.path}: no stored file {path!r}")
        return self.archive(i).read_file(path)

    def shared_bytes(self) -> dict:
        """Stored bytes the clips share, over every shard (opens each)."""
        out = {"skeletons": 0, "dictionary": 0}
        for i in range(len(self.shards)):
            for k, v in self.archive(i).shared_bytes().items():
                out[k] += v
        return out

    @property
    def catalog_bytes(self) -> int:
        return sum(self.archive(i).catalog_bytes for i in range(len(self.shards)))

    @property
    def file_bytes(self) -> int:
        """The index and every shard, as the index says."""
        return self.index_bytes + sum(s.bytes for s in self.shards)
