"""The mocodec container (SPEC.md 2-3): HDF5 through h5py, every frame with a CRC-32.

    /                       attrs: format = "mocodec", format_version = 1 (3 with a tiered clip), writer
    /frames                 uint8 dataset: every clip's zstd frames back to back
        attrs: catalog      uint8: one zstd frame: JSON naming the clips, their rows of the
                            index and the encoder settings, then the index, uint64 (F, 4):
                            byte offset in /frames, byte length, CRC-32, first frame
               catalog_crc32
    /skeletons/<id>         uint8 dataset: a skeleton two or more clips share (attr crc32)
    /dictionary             uint8 dataset: the zstd dictionary of every clip frame, if any (attr crc32)

A clip's first row is its metadata frame, the rest are its chunks, each decodable on its own, so
a frame range reads only the bytes of its chunks. Any number of clips costs the same few HDF5
objects. The frames are the codec's (`codec.encoder.encode` makes them, `codec.decoder` reads
them); this module only stores, finds and checks them.
"""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from collections import Counter, OrderedDict
from contextlib import contextmanager
from functools import partial

import numpy as np

from ..codec.clip import Clip
from ..codec.clips import open_decoder
from ..codec.decoder import EXPANSION, ClipDecoder, make_skeleton, read_skeleton
from ..codec.skeleton import Skeleton
from ..codec.encoder import WRITER, EncodedClip
from ..codec.errors import CorruptDataError, FormatError, InvalidParameterError, UnsupportedVersionError
from ..codec.layout import (DICTIONARY_MIN_CLIPS, FORMAT_VERSION, compress, decompress, dictionary_decompressor, pack_meta,
                             parse_json, train_dictionary, unpack_meta, zstd_level)
from ..codec.tiers import KIND as TIERED, TIERS_VERSION, TieredDecoder
from .atomic import atomic_writer, check_output
from .lossless import LOSSLESS_VERSION
from .names import clip_name, name_problem, shown
from .sources import is_url, open_source

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "write_archive", "read_encoded", "Archive", "SUFFIX"]

FORMAT_NAME = "mocodec"
SUFFIX = ".mch5"


TEXT_EXPANSION = 4096  # a text file holds at most this many bytes per stored byte, plus 1 MiB (SPEC 11.1)

def _fixed(text: str):
    import h5py

    b = text.encode("utf-8")
    return np.array(b, dtype=h5py.string_dtype("utf-8", max(1, len(b))))


def _text(value) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return _text(value[()])
    return str(value)


def write_archive(path, clips: list[EncodedClip], dictionary: bool | None = None, names: list[str] | None = None,
                  share_skeletons: bool = True, texts: list | None = None) -> dict:
    """Write clips into one new file at ``path`` atomically; returns what each part costs in it.

    ``dictionary``: compress the clips' frames with a zstd dictionary trained on them, stored
    once in the file (SPEC 3.1). None (default): for 8 clips or more, when that makes the file
    1 % smaller; True: whenever one can be trained; False: never. ``names``: the stored name of
    each clip (unique; default: each clip's name made safe by `clip_name`, numbered past
    repeats). ``share_skeletons``: store a skeleton two or more clips share once (SPEC 4.1);
    False keeps every clip's frames exactly as the encoder made them (with ``dictionary=False``).
    ``texts``: source files kept as bytes (``.path``, ``.data``: `formats.lossless.TextFile`),
    which `Archive.read_file` gives back beside the lossless clips' sources (SPEC 11).

    Returns ``{"names": [...], "clip_bytes": [...]`` (each clip's stored frames, after shared
    skeletons and the dictionary), ``"skeletons", "skeleton_count", "dictionary", "catalog"``
    (stored bytes of what the clips share), ``"text_bytes"`` (the text files' frames),
    ``"catalog_crc32", "file_bytes"}``; the file's size less all those is HDF5's own structure.

    The file is made in memory (libhdf5's core driver), then written with plain file I/O
    through `atomic.atomic_writer` (and on storage before its name is: a collection's index may
    name it next): a full disk, a read-only folder or an interrupt is one clean error naming
    ``path``, and ``path`` keeps what it held before.
    """
    texts = list(texts or [])
    if not clips and not texts:
        raise InvalidParameterError("nothing to write: no clips")
    if names is None:
        taken: set = set()
        names = [clip_name(enc.name, taken) for enc in clips]
    elif len(names) != len(clips) or len(set(names)) != len(names) or any(clip_name(n, set()) != n for n in names):
        raise InvalidParameterError(f"{path}: the stored names must be one per clip, unique and safe (names.clip_name), "
                                    f"got {names!r:.200}")
    check_output(path)  # before the work: a folder that cannot be written, or another writer
    costs, image = _archive_image(clips, dictionary, list(names), share_skeletons, texts)
    with atomic_writer(path, "wb") as f:  # flushed and fsynced before the rename
        f.write(image)
    return costs | {"file_bytes": len(image)}


def _archive_image(clips: list[EncodedClip], dictionary: bool | None, names: list[str],
                   share_skeletons: bool, texts: list) -> tuple[dict, bytes]:
    """(what each part costs, `write_archive` less file_bytes; the bytes of the HDF5 file)."""
    import h5py

    # one configuration in the catalog when every clip shares it (an archive made by
    # one command), else one per clip
    configs = {json.dumps(enc.config, sort_keys=True, separators=(",", ":")) for enc in clips}
    shared = len(configs) == 1
    # a skeleton that two or more clips share is stored once, in /skeletons
    skeleton_of = [json.dumps(enc.meta["skeleton"], sort_keys=True) for enc in clips]
    counts = Counter(skeleton_of) if share_skeletons else Counter()
    refs = {key: str(n) for n, key in enumerate(k for k, c in counts.items() if c >= 2)}
    skeleton_frames = {ref: compress(pack_meta({"skeleton": json.loads(key)})) for key, ref in refs.items()}
    levels = [zstd_level(enc.config["settings"].get("effort")) for enc in clips]
    stored = []
    for enc, key, level in zip(clips, skeleton_of, levels):
        frames = enc.frames
        if key in refs:
            meta = {k: v for k, v in enc.meta.items() if k != "skeleton"}
            meta["skeleton_ref"] = refs[key]
            frames = [enc.meta_frame(meta, level)] + frames[1:]
        stored.append(frames)
    # many clips: a zstd dictionary trained on their own frames, stored once (SPEC 3.1)
    # (a lossless chunk's zstd frame is the frame its stored bytes hold: SPEC 11)
    use = len(clips) >= DICTIONARY_MIN_CLIPS if dictionary is None else dictionary
    shaped = [_zstd_frames(enc, frames) for enc, frames in zip(clips, stored)]
    trained = train_dictionary([z for z, _ in shaped], max(levels), always=dictionary is True) if use and clips else None
    dictionary_frame = None
    if trained is not None:
        content, recompressed = trained
        stored = [rebuild(new) for (_, rebuild), new in zip(shaped, recompressed)]
        dictionary_frame = compress(content)
    for enc, frames in zip(clips, stored):  # SPEC 7.1: what a decoder accepts
        joint_frames = enc.meta["frame_count"] * len(enc.meta["skeleton"]["names"])
        if joint_frames > EXPANSION * sum(len(b) for b in frames):
            raise InvalidParameterError(
                f"clip {shown(repr(enc.name))}: {joint_frames:,} joint-frames stored in {sum(len(b) for b in frames):,} "
                f"bytes, more than the format's {EXPANSION:,} a byte (a long constant clip in long chunks): encode it "
                f"with shorter chunks (--chunk-frames)")
    # every clip's frames back to back in /frames, and one catalog frame naming each
    # clip's rows of the index: one dataset for any number of clips (SPEC 2)
    entries, rows, parts, offset = [], [], [], 0
    for enc, frames, name in zip(clips, stored, names):
        entry = {"name": name, "rows": [len(rows), len(rows) + len(frames)]}
        if not shared:
            entry["config"] = enc.config
        entries.append(entry)
        for b, first in zip(frames, enc.first_frames):
            rows.append((offset, len(b), zlib.crc32(b), first))
            offset += len(b)
        parts.append(b"".join(frames))
    clip_bytes = [len(p) for p in parts]
    files, offset = _source_rows(clips, entries, texts, rows, parts, offset)
    catalog = {"clips": entries} | ({"config": clips[0].config} if shared and clips else {})
    if files:
        catalog["files"] = files
    text = json.dumps(catalog, sort_keys=True, separators=(",", ":")).encode("utf-8")
    index = np.array(rows, dtype="<u8").reshape(-1, 4)
    frame = compress(len(text).to_bytes(4, "little") + text + index.tobytes(), max(levels, default=9))
    # 1.10 object headers (the newest that SPEC.md promises readers: no later feature slips in with
    # a newer libhdf5) and no metadata block aggregation keep a small file small;
    # fixed-length strings stay in the object header (variable-length ones cost a 4 KiB heap)
    with h5py.File("archive.mch5", "w", driver="core", backing_store=False, libver=("v110", "v110"),
                   meta_block_size=0) as f:
        if refs:
            sg = f.create_group("skeletons")
            for ref, sk in skeleton_frames.items():
                _write_frame(sg, ref, sk)
        if dictionary_frame is not None:
            _write_frame(f, "dictionary", dictionary_frame)
        # the catalog is an attribute of /frames, in the header space HDF5 reserves anyway.
        # Every object header, the catalog and the root's attributes come before the frames'
        # bytes (HDF5 places a contiguous dataset's storage at its first write): a remote
        # reader fetches what it needs to open the file in one range from its start
        ds = _byte_dataset(f, "frames", parts, write=False)
        ds.attrs["catalog"] = np.frombuffer(frame, dtype=np.uint8)
        ds.attrs["catalog_crc32"] = np.uint64(zlib.crc32(frame))
        # the root's attributes are written last, once its links exist: 128 bytes less
        # unused header space in a one-clip file
        for key, value in (("format", _fixed(FORMAT_NAME)), ("format_version", np.int64(_version_of(clips, texts))),
                           ("writer", _fixed(WRITER))):
            f.attrs[key] = value
        _write_parts(ds, parts)
        f.flush()
        image = f.id.get_file_image()
    costs = {"names": names, "clip_bytes": clip_bytes, "skeletons": sum(map(len, skeleton_frames.values())),
             "skeleton_count": len(refs), "dictionary": 0 if dictionary_frame is None else len(dictionary_frame),
             "catalog": len(frame), "text_bytes": sum(map(len, parts[len(clips):])), "catalog_crc32": zlib.crc32(frame)}
    return costs, image


def read_encoded(archive: "Archive", name: str) -> EncodedClip:
    """A clip of a file written with ``dictionary=False, share_skeletons=False`` (a partial
    output, see `tools.codec_cmd`) as the `EncodedClip` the encoder made: its frames exactly as
    stored. FormatError for a clip whose frames were changed by sharing (a dictionary or a
    shared skeleton): those are not the encoder's bytes."""
    where = f"{archive.path}: clip {shown(repr(name))}"
    if archive._dctx is not None:
        raise FormatError(f"{archive.path}: its frames use a zstd dictionary; not a partial output")
    dec = archive.decoder(name)  # checks the metadata
    _, index, _ = archive._dataset(name)
    frames = [archive._frame(name, r) for r in range(index.shape[0])]
    meta = unpack_meta(decompress(frames[0], where), where)
    if "skeleton_ref" in meta:
        raise FormatError(f"{where} shares its skeleton; not a partial output")
    config = archive._entries[name].get("config", archive._config)
    if not isinstance(config, dict) or not isinstance(config.get("settings"), dict):
        raise FormatError(f"{where}: the catalog does not say which settings made it; not a partial output")
    return EncodedClip(meta["name"], frames, [int(x) for x in index[:, 3]], config, meta,
                       raw_bytes=dec.frame_count * dec.skeleton.joint_count * 7 * 4)


def _zstd_frames(enc, frames):
    """A clip's frames as plain zstd frames (a lossless chunk's inner one), and the function
    that puts recompressed ones back in place."""
    if not enc.lossless:
        return frames, lambda new: new
    from ..codec.lossless import join_blob, split_blob

    parts = [split_blob(b) for b in frames[1:]]
    return [frames[0]] + [z for z, _ in parts], lambda new: [new[0]] + [join_blob(z, low) for z, (_, low) in zip(new[1:], parts)]


def _version_of(clips, texts) -> int:
    """The lowest format version whose features these clips and files use: lossless clips and
    source files came with version 2 (SPEC 11), tiered clips with version 3 (SPEC 10); a file
    with neither stays readable by version 1."""
    if any(enc.meta.get("kind") == TIERED for enc in clips):
        return TIERS_VERSION
    return LOSSLESS_VERSION if texts or any(getattr(enc, "lossless", False) for enc in clips) else 1


def text_limit(stored: int) -> int:
    """The most bytes a text file's frame of ``stored`` bytes may hold (SPEC 11.1)."""
    return TEXT_EXPANSION * stored + (1 << 20)


def _source_rows(clips, entries, texts, rows, parts, offset):
    """The catalog's ``files`` (SPEC 11): each lossless clip's source, then each text file as one
    more frame of /frames (a zstd frame of its bytes) after every clip's rows."""
    files, seen = [], set()
    for enc, entry in zip(clips, entries):
        if enc.lossless:
            files.append({"path": enc.path, "clip": entry["name"], "sha256": enc.sha256})
            seen.add(enc.path)
    for t in texts:
        if t.path in seen:
            raise InvalidParameterError(f"two source files would be stored as {t.path!r}")
        seen.add(t.path)
        frame = compress(t.data, 19)
        if len(t.data) > text_limit(len(frame)):
            raise InvalidParameterError(f"{t.path}: {len(t.data):,} bytes that compress to {len(frame):,}: more repetitive than "
                                        f"a text file the format keeps ({TEXT_EXPANSION:,} bytes a stored byte)")
        files.append({"path": t.path, "row": len(rows), "sha256": hashlib.sha256(t.data).hexdigest()})
        rows.append((offset, len(frame), zlib.crc32(frame), 0))
        offset += len(frame)
        parts.append(frame)
    return files, offset


# A dataset this small is kept in its object header (HDF5's compact layout): no block of its
# own, and none carved from libhdf5's 2 KiB small-data block, whose unused rest would stay in the
# file. Header messages are limited to 64 KiB, so larger ones are contiguous.
COMPACT_MAX = 60_000


def _layout(nbytes: int):
    """A dataset creation property list for the compact layout, or None (h5py's default)."""
    import h5py

    if not 0 < nbytes <= COMPACT_MAX:
        return None
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_layout(h5py.h5d.COMPACT)
    return dcpl


def _byte_dataset(group, name: str, parts: list[bytes], write: bool = True):
    """A new 1-D uint8 dataset holding ``parts`` back to back, written part by part (no copy of
    the whole; ``write=False``: later, by `_write_parts`). The layout does not change what a
    decoder reads."""
    size = sum(len(b) for b in parts)
    ds = group.create_dataset(name, shape=(size,), dtype=np.uint8, dcpl=_layout(size))
    if write:
        _write_parts(ds, parts)
    return ds


def _write_parts(ds, parts: list[bytes]) -> None:
    offset = 0
    for b in parts:
        if b:
            ds[offset : offset + len(b)] = np.frombuffer(b, dtype=np.uint8)
        offset += len(b)


def _write_frame(group, name: str, frame: bytes) -> None:
    """A dataset holding one zstd frame, with its CRC-32 (shared skeletons, the dictionary)."""
    ds = _byte_dataset(group, name, [frame])
    ds.attrs["crc32"] = np.uint64(zlib.crc32(frame))


# -- reading ------------------------------------------------------------------------------------

RAW_CACHE_BYTES = 16 << 20  # stored (compressed) chunk frames a pose read once, kept for its second touch
PRELOAD_SKELETONS = 8  # shared skeletons read on opening (a file of many skeletons reads each on first use)
CHUNK_CACHE = 64  # decoded chunks an open file keeps for poses (~250 KB each for 31 joints)

# Limits of SPEC 7 (the metadata's are in codec.layout and codec.decoder)
CATALOG_JSON_MAX = 64 << 20  # the catalog's JSON
DICTIONARY_MAX = 16 << 20  # the dictionary, decompressed
SMALLEST_FRAME = 9  # bytes of the smallest zstd frame: no index row is shorter


def clip_name_problem(name) -> str | None:
    """Why ``name`` cannot be a clip name (SPEC 2.1), or None: `names.name_problem`."""
    return name_problem(name)


@contextmanager
def _hdf5_errors(path: str):
    """libhdf5 reports a damaged object (a header checksum, an address past the end) through
    h5py as KeyError, OSError or RuntimeError; they become CorruptDataError naming the file."""
    try:
        yield
    except (KeyError, OSError, RuntimeError, ValueError, TypeError) as e:
        if isinstance(e, (FormatError, InvalidParameterError)):
            raise
        raise CorruptDataError(f"{path}: the file is damaged: HDF5 cannot read part of it ({str(e)[:200]}); "
                               f"that part is not decoded") from None


def _verified(frame: bytes, crc: int, what: str) -> bytes:
    if zlib.crc32(frame) != crc:
        raise CorruptDataError(f"{what}: checksum mismatch; the file is damaged (this part is not decoded)")
    return frame


class _Reader:
    """The HDF5 objects of one open file, reached only through hard links and only when their
    bytes are in the file itself (SPEC 2): no external or soft link, no external raw storage,
    no virtual dataset, no filter; no dataset or attribute larger than the file."""

    def __init__(self, path: str, file, size: int):
        import h5py

        self.h5py = h5py
        self.path, self.file, self.size = path, file, size

    def child(self, group, name: str, kind: str, where: str):
        """``group/name`` (a dataset or a group, ``kind``), None when there is no such link."""
        h5py = self.h5py
        key = name.encode("utf-8")
        if not group.id.links.exists(key):
            return None
        link = group.id.links.get_info(key).type
        if link != h5py.h5l.TYPE_HARD:
            how = {h5py.h5l.TYPE_SOFT: "a soft link", h5py.h5l.TYPE_EXTERNAL: "an external link (to another file)"}.get(
                link, "a user-defined link")
            raise FormatError(f"{self.path}: {where} is {how}; a mocodec file is read from its own bytes only, "
                              f"through hard links (refusing to follow it)")
        oid = h5py.h5o.open(group.id, key)
        got = h5py.h5i.get_type(oid)
        if kind == "group":
            if got != h5py.h5i.GROUP:
                raise FormatError(f"{self.path}: {where} is not a group")
            return h5py.Group(oid)
        if got != h5py.h5i.DATASET:
            raise FormatError(f"{self.path}: {where} is not a dataset")
        return self.bytes_dataset(h5py.Dataset(oid), where)

    def bytes_dataset(self, ds, where: str):
        """``ds`` when it is a 1-D uint8 dataset whose bytes are in this file (SPEC 2, 7)."""
        h5py = self.h5py
        if ds.dtype != np.uint8 or ds.ndim != 1:
            raise FormatError(f"{self.path}: {where} is not a 1-D uint8 dataset ({ds.dtype}, {ds.ndim}-D)")
        dcpl = ds.id.get_create_plist()
        layout = dcpl.get_layout()
        if layout == h5py.h5d.VIRTUAL:
            raise FormatError(f"{self.path}: {where} is a virtual dataset, its bytes outside the file (in "
                              f"{shown(dcpl.get_virtual_filename(0)) if dcpl.get_virtual_count() else 'other files'}); "
                              f"a mocodec file is read from its own bytes only")
        if layout not in (h5py.h5d.COMPACT, h5py.h5d.CONTIGUOUS, h5py.h5d.CHUNKED):
            raise FormatError(f"{self.path}: {where} has an HDF5 storage layout mocodec does not read")
        if dcpl.get_external_count():
            name = dcpl.get_external(0)[0]
            raise FormatError(f"{self.path}: {where} keeps its bytes outside the file (HDF5 external storage in "
                              f"{shown(name.decode('utf-8', 'replace') if isinstance(name, bytes) else name)}); "
                              f"a mocodec file is read from its own bytes only")
        if dcpl.get_nfilters():
            raise FormatError(f"{self.path}: {where} has an HDF5 filter ({shown(dcpl.get_filter(0)[3])}); "
                              f"mocodec files use none (their frames are zstd already)")
        if ds.shape[0] > self.size:
            raise CorruptDataError(f"{self.path}: {where} claims {ds.shape[0]:,} bytes, larger than the file "
                                   f"({self.size:,} bytes); the file is corrupt")
        return ds

    def attribute(self, obj, name: str, where: str, limit: int):
        """The attribute ``name`` of ``obj``, or None; FormatError when it would take more than
        ``limit`` bytes (checked before it is read)."""
        h5py = self.h5py
        key = name.encode("utf-8")
        if not h5py.h5a.exists(obj.id, key):
            return None
        aid = h5py.h5a.open(obj.id, key)
        count = int(np.prod(aid.shape, dtype=np.int64)) if aid.shape else 1
        if aid.get_storage_size() > limit or count * max(1, aid.dtype.itemsize) > limit:
            raise FormatError(f"{self.path}: {where} attribute {name} is larger than it can be ({limit:,} bytes at most)")
        return obj.attrs[name]

    def integer(self, obj, name: str, where: str):
        """An integer scalar attribute (a CRC, the format version), or None."""
        value = self.attribute(obj, name, where, 64)
        if value is None:
            return None
        a = np.asarray(value)
        if a.shape != () or not np.issubdtype(a.dtype, np.integer):
            raise FormatError(f"{self.path}: {where} attribute {name} must be an integer, got {shown(repr(value), 60)}")
        return int(a)

    def frame(self, ds, where: str, limit: int | None = None) -> bytes:
        """The checked frame of a `_write_frame` dataset (still compressed)."""
        crc = self.integer(ds, "crc32", where)
        if crc is None:
            raise FormatError(f"{where} has no crc32")
        return _verified(ds[()].tobytes(), crc, where)


def _check_rows(where: str, clip_rows: list, index: np.ndarray, size: int) -> None:
    """SPEC 2.1: the clips' rows of the index do not overlap, nor do the bytes their frames
    name in /frames, and every frame is at least as long as the smallest zstd frame: so the
    bytes a clip stores are its own, and a clip's size bounds what it decodes to (SPEC 7)."""
    spans = np.array(sorted(clip_rows), dtype=np.int64).reshape(-1, 2)
    if (spans[1:, 0] < spans[:-1, 1]).any():
        raise FormatError(f"{where} is malformed: two clips' rows overlap")
    rows = np.concatenate([np.arange(a, b) for a, b in spans])
    off, length = index[rows, 0], index[rows, 1]
    if (length < SMALLEST_FRAME).any():
        raise CorruptDataError(f"{where}: a frame is {int(length.min())} bytes long, shorter than any zstd frame; "
                               f"the file is corrupt")
    inside = (off <= size) & (length <= size)  # others lie past the end: their clip is truncated (`_dataset`)
    off, end = off[inside].astype(np.int64), (off[inside] + length[inside]).astype(np.int64)
    off, end = off[end <= size], end[end <= size]
    order = np.argsort(off, kind="stable")
    if (end[order][:-1] > off[order][1:]).any():
        raise FormatError(f"{where} is malformed: two frames of its index overlap in /frames")


class Archive:
    """A mocodec file open for reading: ``with Archive(path) as a: clip = a.decode(a.names[0])``;
    for a collection folder, a `collection.Collection`, which reads the same way.

    ``source``: a local path; a URL, read without downloading the file (any fsspec URL, e.g.
    ``https://``, ``s3://``, with ``storage_options`` for fsspec; needs the `remote` extra); or
    an open binary file object (read, seek, tell), which the caller closes. See
    `formats.sources` and docs/archives.md: a clip, a frame range or a pose reads only its
    frames' bytes, beside the file's structure read on opening.

    Opening checks the format name and version and the catalog (SPEC 2, 7); every frame's CRC-32
    is checked before it is decompressed, and every HDF5 object is checked to hold its bytes in
    the file itself before it is read. Decoded chunks of the last few clips are cached for `pose`.

    An open Archive belongs to one process: in worker processes (a DataLoader's) open one in each
    (`formats.dataset` does), never one opened before a fork.
    """

    def __new__(cls, source, *args, **kwargs):
        # a collection folder (formats/collection.py) reads like one file, local or remote
        from .collection import Collection, is_collection

        if cls is Archive:
            if is_url(source):
                from .sources import remote_collection

                folder = remote_collection(source, kwargs.get("storage_options") or (args[0] if args else None), Archive)
                if folder is not None:
                    return Collection(folder.root, Archive, folder)
            elif isinstance(source, (str, os.PathLike)) and is_collection(source):
                return Collection(source, Archive)
        return super().__new__(cls)

    def __init__(self, source, storage_options: dict | None = None):
        # libhdf5 never follows an external link here (`_Reader.child` refuses every link that
        # is not a hard one before it is traversed; the link access list is not used)
        self._source = open_source(source, storage_options)
        self.path = self._source.name
        self._file = self._source.h5
        self._decoders: dict[str, ClipDecoder] = {}
        self._datasets: dict = {}
        self._skeletons: dict = {}
        self._cache: OrderedDict = OrderedDict()
        self._touched: OrderedDict = OrderedDict()  # {(clip, chunk): its frame}: read once by a pose, not yet decoded whole
        self._touched_bytes = 0
        try:
            with _hdf5_errors(self.path):
                self._h5 = _Reader(self.path, self._file, self._source.size)
                self._open()
        except BaseException:
            self._source.close()
            raise

    def _open(self):
        """Check the format name and version, read the catalog and the dictionary."""
        h5, root = self._h5, self._file
        try:
            raw = h5.attribute(root, "format", "the root's", 1024)
        except FormatError:
            raise FormatError(f"{self.path}: not a mocodec file (its format attribute is longer than 1,024 bytes)") from None
        try:
            name = None if raw is None else _text(raw)
        except UnicodeDecodeError:
            name = repr(raw)
        if name != FORMAT_NAME:
            raise FormatError(f"{self.path}: not a mocodec file (format attribute is {shown(repr(name), 60)})")
        try:
            version = h5.integer(root, "format_version", "the root's")
        except FormatError:
            raise FormatError(f"{self.path}: no valid format_version (it must be an integer scalar)") from None
        if version is None:
            raise FormatError(f"{self.path}: no valid format_version")
        if version > FORMAT_VERSION or version < 1:
            raise UnsupportedVersionError(
                f"{self.path}: format version {version}; this mocodec reads version {FORMAT_VERSION} (upgrade mocodec)"
            )
        frames = h5.child(root, "frames", "dataset", "/frames")
        if frames is None:
            raise FormatError(f"{self.path}: missing the /frames dataset (an incomplete or damaged file)")
        self._frames = frames  # found once: every h5py lookup costs tens of microseconds
        self._size = int(frames.shape[0])
        self._entries, self._index, self._config = self._catalog()
        self.names = list(self._entries)
        self._files = self._source_files()
        self.files = list(self._files)
        self._dctx = self._dictionary()
        self._bytes_of = self._frames_reader(frames)
        self._preload_skeletons()

    def _frames_reader(self, ds):
        """A function (lo, hi) -> bytes lo:hi of /frames. Contiguous storage (what mocodec
        writes for more than 60 KB of frames) is read as plain byte ranges of the file, at the
        offset libhdf5 gives; compact storage (a small file) lives in its object header, read
        once; any other layout through h5py."""
        import h5py

        size = ds.shape[0]
        layout = ds.id.get_create_plist().get_layout()  # filters and external storage: refused by _Reader
        if layout == h5py.h5d.CONTIGUOUS:
            base = ds.id.get_offset()
            if base is None:  # never written: no storage, every byte reads as zero
                return lambda lo, hi: bytes(hi - lo)
            if base + size > self._source.size:
                raise CorruptDataError(f"{self.path}: /frames lies past the end of the file ({base + size:,} > "
                                       f"{self._source.size:,} bytes): the file is truncated")
            read = self._source.read
            return lambda lo, hi: read(base + lo, hi - lo)
        if layout == h5py.h5d.COMPACT:
            whole = ds[()].tobytes()
            return lambda lo, hi: whole[lo:hi]
        return lambda lo, hi: ds[lo:hi].tobytes()

    @property
    def file_bytes(self) -> int:
        """The file's size in bytes."""
        return self._source.size

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._source.close()

    def _catalog(self):
        """({clip name: its entry} in stored order, the index (F, 4), the shared config or
        None), checked (SPEC 2.1, 7)."""
        where = f"{self.path}: the catalog"
        h5, ds = self._h5, self._frames
        raw = h5.attribute(ds, "catalog", "/frames", h5.size)
        crc = None if raw is None else h5.integer(ds, "catalog_crc32", "/frames")
        for key, value in (("catalog", raw), ("catalog_crc32", crc)):
            if value is None:
                raise FormatError(f"{self.path}: /frames has no {key} attribute (an incomplete or damaged file)")
        raw = np.asarray(raw)
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise FormatError(f"{where} is malformed: catalog must be 1-D uint8 and catalog_crc32 an integer")
        # JSON, then at most one 32-byte row per smallest frame of /frames (rows do not overlap)
        limit = 4 + CATALOG_JSON_MAX + 32 * (self._size // SMALLEST_FRAME)
        data = decompress(_verified(raw.tobytes(), crc, where), where, limit=limit)
        self.catalog_bytes = int(raw.size)  # stored, compressed
        self.catalog_crc32 = crc  # what a collection's index records of this file
        n = int.from_bytes(data[:4], "little")
        if len(data) < 4 or len(data) < 4 + n or (len(data) - 4 - n) % 32:
            raise FormatError(f"{where} is malformed: its index is not whole rows of 4 u64")
        if n > CATALOG_JSON_MAX:
            raise FormatError(f"{where} is malformed: its JSON is longer than {CATALOG_JSON_MAX:,} bytes")
        catalog = parse_json(data[4 : 4 + n], f"{where} is malformed")
        index = np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4)
        clips = catalog.get("clips") if isinstance(catalog, dict) else None
        entries: dict = {}
        for e in clips if isinstance(clips, list) and (clips or catalog.get("files")) else [None]:
            ok = isinstance(e, dict) and "name" in e
            problem = clip_name_problem(e["name"]) if ok else None
            if problem:
                raise FormatError(f"{where} is malformed: clip name {shown(repr(e['name']), 60)} is not allowed: {problem}")
            ok = ok and e["name"] not in entries
            rows = e.get("rows") if ok else None
            if not (isinstance(rows, list) and len(rows) == 2 and all(type(r) is int for r in rows)
                    and 0 <= rows[0] and rows[0] + 2 <= rows[1] <= index.shape[0]):
                raise FormatError(f"{where} is malformed: each clip needs a unique name and rows [a, b] "
                                  f"with 0 <= a, a + 2 <= b <= {index.shape[0]} (entry {shown(repr(e), 120)})")
            if "config" in e and not isinstance(e["config"], dict):
                raise FormatError(f"{where} is malformed: clip {shown(repr(e['name']))}'s config must be an object")
            entries[e["name"]] = e
        if "config" in catalog and not isinstance(catalog["config"], dict):
            raise FormatError(f"{where} is malformed: its config must be an object, got {shown(repr(catalog['config']), 40)}")
        if entries:
            _check_rows(where, [e["rows"] for e in entries.values()], index, self._size)
        self._catalog_json = catalog
        return entries, index, catalog.get("config")


    def _source_files(self) -> dict:
        """{stored path: its entry} of the catalog's ``files`` (SPEC 11), checked: each path a
        safe relative name, once; a clip that is in the catalog, or a row of no clip."""
        from .lossless import check_relative

        where = f"{self.path}: the catalog"
        files = self._catalog_json.get("files", [])
        if not isinstance(files, list):
            raise FormatError(f"{where} is malformed: files must be a list")
        taken = np.zeros(self._index.shape[0], bool)
        for e in self._entries.values():
            taken[e["rows"][0] : e["rows"][1]] = True
        out: dict = {}
        for e in files:
            ok = isinstance(e, dict) and isinstance(e.get("path"), str) and e["path"] not in out
            clip, row = (e.get("clip"), e.get("row")) if ok else (None, None)
            ok = ok and ((isinstance(clip, str) and clip in self._entries and row is None)
                         or (type(row) is int and clip is None and 0 <= row < taken.size and not taken[row]))
            if not ok:
                raise FormatError(f"{where} is malformed: each file needs a unique path and a clip of the catalog "
                                  f"or a row of no clip (entry {e!r:.200})")
            try:
                check_relative(e["path"])
            except CorruptDataError as err:
                raise FormatError(f"{where}: {err}") from None
            if row is not None:
                taken[row] = True
            out[e["path"]] = e
        return out

    @property
    def text_bytes(self) -> int:
        """Stored bytes of the text files (the source files that are no clip: an ASF)."""
        return int(sum(int(self._index[e["row"], 1]) for e in self._files.values() if "row" in e))

    def read_file(self, path: str) -> bytes:
        """A stored source file's bytes, exactly (SPEC 11): a text file's frame, or a lossless
        clip's source rendered from its chunks."""
        from .lossless import render_clip

        entry = self._files.get(path)
        if entry is None:
            raise InvalidParameterError(f"{self.path}: no stored file {path!r}")
        if "row" in entry:
            row = entry["row"]
            off, length, crc, _ = (int(x) for x in self._index[row])
            what = f"{self.path}: file {path!r}"
            if off + length > self._size:
                raise CorruptDataError(f"{what}: its frame lies past the end of the data (truncated file?)")
            with _hdf5_errors(self.path):
                raw = self._frames[off : off + length].tobytes()
            data = decompress(_verified(raw, crc, what), what, None, text_limit(length))
        else:
            name = entry["clip"]
            dec = self.decoder(name)
            if not getattr(dec, "text_parts", None):
                raise FormatError(f"{self.path}: file {path!r} names clip {name!r}, which is not lossless")
            block = self._span(name, 0, dec.chunk_count - 1)
            data = render_clip(dec, lambda c: self._frame(name, c + 1, block))
        digest = entry.get("sha256")
        if isinstance(digest, str) and hashlib.sha256(data).hexdigest() != digest:
            raise CorruptDataError(f"{self.path}: file {path!r} does not restore to the bytes stored (sha256 mismatch); "
                                   f"it is not written")
        return data

    def _dataset(self, name: str):
        """(/frames, the clip's index rows, /frames' length), checked once."""
        hit = self._datasets.get(name)
        if hit is not None:
            return hit
        if name not in self._entries:
            raise InvalidParameterError(f"{self.path}: no clip named {shown(repr(name))}; it holds "
                                        f"{', '.join(shown(n) for n in self.names[:10])}")
        a, b = self._entries[name]["rows"]
        index = self._index[a:b]
        size = self._size
        if (index[:, 0] > size).any() or (index[:, 1] > size).any() or int((index[:, 0] + index[:, 1]).max()) > size:
            raise CorruptDataError(f"{self.path}: clip {shown(repr(name))} is truncated (its index points past /frames)")
        self._datasets[name] = (self._frames, index, size)
        return self._datasets[name]

    def _frame(self, name: str, row: int, block: tuple[int, bytes] | None = None) -> bytes:
        """Frame ``row`` of a clip as stored, its CRC-32 checked; read from ``block = (offset,
        bytes)`` when the caller has already read the span that holds it."""
        ds, index, size = self._dataset(name)
        off, length, crc, _ = (int(x) for x in index[row])
        what = f"{self.path}: clip {shown(repr(name))}" + (" metadata" if row == 0 else f", chunk {row - 1}")
        if off + length > size:
            raise CorruptDataError(f"{what}: the frame lies past the end of the data (truncated file?)")
        if block is None:
            with _hdf5_errors(self.path):
                raw = self._bytes_of(off, off + length)
        else:
            raw = block[1][off - block[0] : off - block[0] + length]
        return _verified(raw, crc, what)

    def _span(self, name: str, first: int, last: int) -> tuple[int, bytes]:
        """The stored bytes of chunks ``first..last`` in one read (one h5py call, not one a chunk)."""
        ds, index, size = self._dataset(name)
        rows = index[first + 1 : last + 2]
        lo = int(rows[:, 0].min())
        hi = min(size, int((rows[:, 0] + rows[:, 1]).max()))
        with _hdf5_errors(self.path):
            return lo, self._bytes_of(lo, hi)

    def decoder(self, name: str) -> ClipDecoder | TieredDecoder:
        """The clip's `ClipDecoder`, or `tiers.TieredDecoder` for a tiered clip (made once):
        decode its chunks (tiers) with ``self._frame``'s bytes."""
        dec = self._decoders.get(name)
        if dec is None:
            what = f"{self.path}: clip {shown(repr(name))}"
            _, index, _ = self._dataset(name)
            dec = open_decoder(self._frame(name, 0), self._shared_skeleton, self._dctx, what,
                               stored_bytes=int(index[:, 1].sum()), skeleton_fields=self._shared_skeleton_fields)
            if index.shape[0] != dec.chunk_count + 1:
                raise FormatError(f"{what}: its index has {index.shape[0] - 1} chunks, its metadata {dec.chunk_count}")
            self._decoders[name] = dec
        return dec

    def shared_bytes(self) -> dict:
        """Stored bytes the clips share: ``{"skeletons": ..., "dictionary": ...}``."""
        h5 = self._h5
        with _hdf5_errors(self.path):
            group = h5.child(self._file, "skeletons", "group", "/skeletons")
            skeletons = 0
            for ref in (group.keys() if group is not None else ()):
                skeletons += int(h5.child(group, ref, "dataset", f"/skeletons/{shown(ref)}").shape[0])
            ds = h5.child(self._file, "dictionary", "dataset", "/dictionary")
            return {"skeletons": skeletons, "dictionary": 0 if ds is None else int(ds.shape[0])}

    def _dictionary(self):
        """A decompressor with the file's zstd dictionary (SPEC 3.1), or None (the default one)."""
        ds = self._h5.child(self._file, "dictionary", "dataset", "/dictionary")
        if ds is None:
            return None
        where = f"{self.path}: the zstd dictionary"
        return dictionary_decompressor(decompress(self._h5.frame(ds, where), where, limit=DICTIONARY_MAX), where)

    def _shared_skeleton(self, ref: str) -> Skeleton | None:
        """A skeleton stored once in /skeletons for the clips that share it (checked and made
        once), or None when there is no such dataset."""
        hit = self._skeletons.get(ref)
        if hit is not None:
            return hit
        frame = self._skeleton_frame(ref)
        if frame is None:
            return None
        self._skeletons[ref] = make_skeleton(frame, f"{self.path}: skeleton {shown(repr(ref))}")
        return self._skeletons[ref]

    def _shared_skeleton_fields(self, ref: str) -> dict | None:
        """A shared skeleton's fields as stored (a lossless AMC clip needs its ``acclaim`` dofs
        and axes, which a made `Skeleton` does not keep), or None when there is none."""
        frame = self._skeleton_frame(ref)
        return None if frame is None else read_skeleton(frame, f"{self.path}: skeleton {shown(repr(ref))}")

    def _skeleton_frame(self, ref: str) -> bytes | None:
        h5 = self._h5
        with _hdf5_errors(self.path):
            group = h5.child(self._file, "skeletons", "group", "/skeletons")
            ds = None if group is None or clip_name_problem(ref) else h5.child(group, ref, "dataset", f"/skeletons/{shown(ref)}")
            return None if ds is None else h5.frame(ds, f"{self.path}: skeleton {shown(repr(ref))}")

    def _preload_skeletons(self) -> None:
        """Read a few shared skeletons with the rest of the structure, so that no clip's first
        pose waits on HDF5; a damaged one is left for the clip that uses it to report."""
        try:
            group = self._h5.child(self._file, "skeletons", "group", "/skeletons")
            refs = list(group.keys()) if group is not None and len(group) <= PRELOAD_SKELETONS else []
            for ref in refs:
                self._shared_skeleton(ref)
        except (FormatError, CorruptDataError, KeyError, OSError, RuntimeError, ValueError, TypeError):
            self._skeletons.clear()  # read again, and reported, by the clip that needs it

    def info(self, name: str) -> dict:
        _, index, _ = self._dataset(name)
        dec = self.decoder(name)
        meta = dict(dec.meta)
        meta.pop("skeleton")
        for k in ("constant_rotations", "constant_translations", "rotation_steps", "translation_steps", "columns", "motion",
                  "value_columns", "text_lengths", "rest_rotations", "rest_translations"):
            meta.pop(k, None)
        if isinstance(dec, TieredDecoder):  # the finest tier's figures, as a lattice clip states its own
            finest = dec.tiers[-1]
            meta.update(keyframe_count=finest.get("keys"), max_error_mm=finest.get("reached_mm"), residuals=False,
                        worst_joint=finest.get("worst_point"), worst_frame=finest.get("worst_frame"))
        meta["bytes"] = int(index[:, 1].sum())
        meta["chunk_count"] = int(index.shape[0] - 1)
        meta["config"] = self._entries[name].get("config", self._config)
        meta["joint_count"] = dec.skeleton.joint_count
        return meta

    def _rows(self, name: str, c: int, k: int, n: int):
        """Frames ``k .. k + n - 1`` of chunk c (views of a kept chunk: read, do not write). The
        first touch of a chunk reads only its frame and decodes only those rows; a chunk touched
        again is decoded whole (from the frame kept since) and kept, so nearby poses are cheap."""
        key = (name, c)
        if key in self._cache or key in self._touched:
            r, t = self._chunk(name, c)
            return r[k : k + n], t[k : k + n]
        frame = self._frame(name, c + 1)
        self._touched[key] = frame
        self._touched_bytes += len(frame)
        while len(self._touched) > 4 * CHUNK_CACHE or self._touched_bytes > RAW_CACHE_BYTES:
            self._touched_bytes -= len(self._touched.popitem(last=False)[1])
        return self.decoder(name).rows(c, frame, range(k, k + n))

    def _chunk(self, name: str, c: int):
        key = (name, c)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        frame = self._touched.pop(key, None)
        if frame is None:
            frame = self._frame(name, c + 1)
        else:
            self._touched_bytes -= len(frame)
        out = self.decoder(name).chunk(c, frame)
        self._cache[key] = out
        if len(self._cache) > CHUNK_CACHE:
            self._cache.popitem(last=False)
        return out

    def tiers(self, name: str) -> list[float] | None:
        """A tiered clip's tier bounds in millimetres, coarse first (SPEC 10); None for other clips."""
        dec = self.decoder(name)
        return [float(t["max_error_mm"]) for t in dec.tiers] if isinstance(dec, TieredDecoder) else None

    def _tiered(self, name: str, tier, need: bool = False) -> TieredDecoder | None:
        dec = self.decoder(name)
        if isinstance(dec, TieredDecoder):
            return dec
        if tier is not None or need:
            raise InvalidParameterError(f"{self.path}: clip {shown(repr(name))} has no tiers (it was not encoded with --tiers)")
        return None

    def keyset(self, name: str, tier: int | None = None):
        """A tiered clip's keys of tiers ``0..tier`` (default: every tier) as a `keystream.KeySet`,
        reading only those tiers' frames."""
        return self._tiered(name, tier, True).keyset(lambda k: self._frame(name, k + 1), tier)

    def tier_records(self, name: str, tier: int | None = None) -> list:
        """A tiered clip's key records, one list per tier ``0..tier`` (default: every tier)."""
        return self._tiered(name, tier, True).tier_records(lambda k: self._frame(name, k + 1), tier)

    def decode(self, name: str, start: int = 0, stop: int | None = None, tier: int | None = None) -> Clip:
        """The clip, or its frames ``start:stop``, as a `Clip` (reads only the chunks needed, in one read).
        ``tier``: of a tiered clip, that tier (default: the finest), reading tiers 0..tier only."""
        tiered = self._tiered(name, tier)
        if tiered is not None:
            return tiered.decode(lambda k: self._frame(name, k + 1), start, stop, name, tier)
        dec = self.decoder(name)
        chunks = dec.chunks_of(*dec.frame_range(start, stop))
        block = self._span(name, chunks[0], chunks[-1])
        return dec.decode(lambda c: self._frame(name, c + 1, block), start, stop, name)

    def keyframes(self, name: str) -> np.ndarray:
        """``(K,)`` the clip's keyframes as frame indices (`ClipDecoder.keyframes`)."""
        dec = self.decoder(name)
        block = self._span(name, 0, dec.chunk_count - 1)
        return dec.keyframes(lambda c: self._frame(name, c + 1, block))

    def frames_of(self, name: str) -> int:
        """The clip's frame count (from its metadata, read once)."""
        return self.decoder(name).frame_count

    def window(self, name: str, start: int, stop: int):
        """Frames ``start:stop`` of a clip as arrays: local rotations ``(n, J, 4)`` (sign-continuous)
        and translations ``(n, J, 3)``. Unlike `decode`, the chunks decoded are kept (as for
        `pose`), so windows that overlap them later cost a copy (`formats.dataset`). A tiered
        clip's window is its finest tier's decode."""
        if self._tiered(name, None) is not None:
            clip = self.decode(name, start, stop)
            return clip.rotations, clip.translations
        dec = self.decoder(name)
        a, b = dec.frame_range(start, stop)
        bounds = dec.starts.tolist() + [dec.frame_count]
        chunks = dec.chunks_of(a, b)
        if len(chunks) == 1:
            lo = bounds[chunks[0]]
            r, t = self._chunk(name, chunks[0])
            return r[a - lo : b - lo].copy(), t[a - lo : b - lo].copy()
        J = dec.skeleton.joint_count
        rot, tr = np.empty((b - a, J, 4)), np.empty((b - a, J, 3))
        for c in chunks:
            lo, hi = bounds[c], bounds[c + 1]
            x, y = max(a, lo), min(b, hi)
            r, t = self._chunk(name, c)
            rot[x - a : y - a] = r[x - lo : y - lo]
            tr[x - a : y - a] = t[x - lo : y - lo]
        dec.continue_signs(rot, a)
        return rot, tr

    def pose(self, name: str, time: float, tier: int | None = None):
        """Local rotations ``(J, 4)`` and translations ``(J, 3)`` at ``time`` seconds, interpolated
        between the two nearest frames (normalised lerp of rotations). Decoded chunks are kept,
        so poses near each other cost a few array operations. A tiered clip's pose is its keys'
        glTF LINEAR interpolation at ``tier`` (default: the finest)."""
        tiered = self._tiered(name, tier)
        if tiered is not None:
            return tiered.pose(time, lambda k: self._frame(name, k + 1), tier)
        dec = self._decoders.get(name) or self.decoder(name)
        return dec.interpolate(time, partial(self._rows, name))
