"""Progressive keyframe tiers: a coarse set of engine keys first, then tiers that add keys.

Tier ``k`` is tiers ``0..k`` together: each tier only adds keys (or replaces a key's value on a
frame already keyed), and the keys of tiers ``0..k`` hold tier ``k``'s bound on their own, at
every source frame, on ACL's shell metric and the world position of every joint and end site,
computed as three.js computes glTF LINEAR interpolation (`engine.evaluate_tracks`). A client that
stops after tier 0 plays the coarse motion within its bound; one that reads on gets finer motion
without receiving any key twice.

How: tier ``k``'s keys are `engine.engine_keys` at its bound, merged into the keys of the tiers
before (a frame keyed there keeps its value, unless the new tier needs a float32 value where the
old one was a normalized short); the merged keys are then checked, and where a frame breaks the
bound every channel above the point that breaks it is keyed on that frame (float32), until
none does.

A tiered clip in a file (SPEC.md section 10) is its metadata frame, then one frame per tier, each
one zstd frame of the tier's key records (`keystream.pack_records`): reading tier ``k`` reads the
metadata and tiers ``0..k``, never a finer one. numpy only; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .clip import Clip, nominal_rate
from .engine import LINEAR, engine_error, engine_keys
from .errors import FormatError, InvalidParameterError
from .keystream import (FLOAT32, NORMALIZED_INT16, ROTATION, TRANSLATION, KeyHeader, KeyRecord, KeySet,
                        pack_records, unpack_records)
from .layout import FORMAT_VERSION, compress, decompress, pack_meta, unpack_meta
from .metrics import ACL_SHELL_MM
from .skeleton import Skeleton
from .units import Unit

__all__ = ["KIND", "Tier", "KeyTiers", "TierSettings", "build_tiers", "encode_tiers", "TieredDecoder", "DEFAULT_TIERS_MM",
           "parse_tiers", "TIERS_VERSION"]

KIND = "keys"  # the metadata's "kind" of a tiered clip (stored: never renamed)
DEFAULT_TIERS_MM = (10.0, 1.0, 0.1)
MAX_TIERS = 16
_MAX_REPAIRS = 100


@dataclass(frozen=True)
class Tier:
    """One tier: what it adds and what tiers ``0..k`` reach together.

    Attributes:
        max_error_mm: its bound; records: the key records it adds (`keystream.KeyRecord`).
        reached_mm: the worst error of tiers 0..k (three.js's arithmetic), at worst_point
            (a joint name, or ``name/end``) and worst_frame.
        key_count: keys of tiers 0..k; added: keys this tier adds (replaced values included);
        checked_keys: of those, keys the check after merging added.
    """

    max_error_mm: float
    records: tuple
    reached_mm: float
    worst_point: str
    worst_frame: int
    key_count: int
    added: int
    checked_keys: int


@dataclass(frozen=True)
class KeyTiers:
    """A clip's tiers: the header the keys hang on, and the tiers, coarse first."""

    header: KeyHeader
    tiers: tuple

    def keyset(self, tier: int = -1) -> KeySet:
        """The keys of tiers ``0..tier`` (default: all)."""
        ks = KeySet(self.header)
        for t in self.tiers[: len(self.tiers) if tier == -1 else tier + 1]:
            ks.apply(t.records)
        return ks


@dataclass(frozen=True)
class TierSettings:
    """How `encode --tiers` encodes a clip: its tier bounds (mm, coarse first) and shell distance.
    ``to_dict`` is the catalog's ``config.settings`` of a tiered clip."""

    tiers_mm: tuple = DEFAULT_TIERS_MM
    shell_mm: float = ACL_SHELL_MM

    def __post_init__(self):
        object.__setattr__(self, "tiers_mm", parse_tiers(self.tiers_mm))

    @property
    def max_error_mm(self) -> float:
        """The finest tier's bound: what the whole clip reaches."""
        return self.tiers_mm[-1]

    def to_dict(self) -> dict:
        return {"tiers_mm": list(self.tiers_mm), "interpolation": LINEAR, "shell_mm": self.shell_mm}


def parse_tiers(bounds) -> tuple:
    """Bounds in millimetres, coarse first (any order given; duplicates refused)."""
    try:
        b = [float(x) for x in bounds]
    except (TypeError, ValueError):
        raise InvalidParameterError(f"tier bounds must be numbers of millimetres, got {bounds!r}") from None
    if not b or len(b) > MAX_TIERS or any(not math.isfinite(x) or x <= 0 for x in b):
        raise InvalidParameterError(f"give 1 to {MAX_TIERS} positive tier bounds in millimetres, got {bounds!r}")
    if len(set(b)) != len(b):
        raise InvalidParameterError(f"tier bounds must differ from each other, got {bounds!r}")
    return tuple(sorted(b, reverse=True))


class _Source:
    """The clip in metres as float32 key values, and which channels lie above each point."""

    def __init__(self, clip: Clip):
        sk = clip.skeleton
        self.rot = clip.rotations.astype(np.float32)
        self.tr = (clip.translations * clip.unit.metres).astype(np.float32)
        J = sk.joint_count
        vertex_joint = np.concatenate([np.arange(J), sk.end_site_parents]).astype(np.int64)
        anc = np.zeros((J, J), dtype=bool)  # anc[v, a]: a is v or above it
        for v in range(J):
            a = v
            while a >= 0:
                anc[v, a] = True
                a = sk.parents[a]
        self.above = anc[vertex_joint]  # (V, J)
        # channels that move at all (others never need a key)
        self.moves = (np.ptp(self.rot, axis=0).max(axis=1) > 0, np.ptp(self.tr, axis=0).max(axis=1) > 0)

    def values(self, channel: int, joint: int, frames) -> np.ndarray:
        return (self.rot if channel == ROTATION else self.tr)[frames, joint]


def _frames_of(track, fps: float) -> np.ndarray:
    return np.rint(track.times.astype(np.float64) * fps).astype(np.int64)


def _group(adds: dict) -> list[KeyRecord]:
    """Records from ``{(joint, channel, encoding): {frame: value}}``, frames in order."""
    out = []
    for (j, ch, enc), keys in sorted(adds.items()):
        if not keys:
            continue
        frames = np.array(sorted(keys), dtype=np.int64)
        stored = np.stack([keys[f] for f in frames.tolist()])
        out.append(KeyRecord(j, ch, enc, frames, stored))
    return out


def _errors(clip: Clip, keys: KeySet, shell_mm: float) -> np.ndarray:
    rot, tr = keys.poses(np.arange(clip.frame_count) / keys.header.fps)
    return engine_error(clip, rot, tr, shell_mm)


def build_tiers(clip: Clip, bounds_mm=DEFAULT_TIERS_MM, shell_mm: float = ACL_SHELL_MM) -> KeyTiers:
    """The tiers of ``clip`` at ``bounds_mm`` (millimetres, coarse first; see the module docstring)."""
    if not isinstance(clip, Clip):
        raise InvalidParameterError(f"build_tiers needs a Clip, got {type(clip).__name__}")
    bounds = parse_tiers(bounds_mm)
    src = _Source(clip)
    header, state, tiers = None, None, []
    for bound in bounds:
        E = engine_keys(clip, bound, LINEAR, shell_mm)
        if header is None:
            header = KeyHeader.from_keys(E)
            state = KeySet(header)
        have = state.channels()
        adds: dict = {}
        for track in E.tracks:
            ch = ROTATION if track.path == "rotation" else TRANSLATION
            frames = _frames_of(track, E.fps)
            enc = NORMALIZED_INT16 if track.shorts is not None else FLOAT32
            stored = track.shorts if enc == NORMALIZED_INT16 else track.values
            old_f, _, old_e = have.get((track.joint, ch), (np.zeros(0, np.int64), None, np.zeros(0, np.int8)))
            pos = np.searchsorted(old_f, frames)
            keyed = (pos < old_f.size) & (old_f[np.minimum(pos, max(old_f.size - 1, 0))] == frames) if old_f.size \
                else np.zeros(frames.size, dtype=bool)
            # a float32 key replaces a normalized short on the same frame; a frame keyed keeps its value otherwise
            upgrade = keyed & (enc == FLOAT32)
            if upgrade.any():
                upgrade[upgrade] = old_e[pos[upgrade]] == NORMALIZED_INT16
            take = ~keyed | upgrade
            bucket = adds.setdefault((track.joint, ch, enc), {})
            for f, v in zip(frames[take].tolist(), stored[take]):
                bucket[f] = v
        records = _group(adds)
        state.apply(records)
        added = sum(r.key_count for r in records)
        checked = 0
        for _ in range(_MAX_REPAIRS):
            err = _errors(clip, state, shell_mm)
            bad_t, bad_v = np.nonzero(err > bound * (1.0 - 1e-9))
            if bad_t.size == 0:
                break
            fixes = _repair_keys(src, state, bad_t, bad_v, clip.frame_count)
            if not fixes:
                raise AssertionError("internal: a tier cannot be mended (every channel above is keyed in float32)")
            state.apply(fixes)
            n = sum(r.key_count for r in fixes)
            checked += n
            added += n
            records = _merge_records(records, fixes)
        else:
            raise AssertionError("internal: the tier check did not converge")
        worst = int(np.argmax(err))
        t, v = np.unravel_index(worst, err.shape)
        names = list(header.names) + [header.names[p] + "/end" for p in header.end_site_parents]
        tiers.append(Tier(bound, tuple(records), float(err.max()), names[v], int(t), state.key_count, added, checked))
    return KeyTiers(header, tuple(tiers))


def _repair_keys(src: _Source, state: KeySet, bad_t, bad_v, T: int) -> list[KeyRecord]:
    """Float32 keys on the frames that break the bound, on every channel above the points that
    break it which moves and has no float32 key there (a channel without keys gets its first and
    last frame too)."""
    have = state.channels()
    hit = np.zeros((T, src.above.shape[1]), dtype=bool)
    np.logical_or.at(hit, bad_t, src.above[bad_v])
    out = []
    for ch in (ROTATION, TRANSLATION):
        for j in np.nonzero(hit.any(axis=0) & src.moves[ch])[0].tolist():
            want = np.nonzero(hit[:, j])[0]
            f, _, e = have.get((j, ch), (None, None, None))
            if f is None:
                want = np.union1d(want, [0, T - 1])
            else:
                pos = np.searchsorted(f, want)
                at = (pos < f.size) & (f[np.minimum(pos, f.size - 1)] == want)
                exact = np.zeros(want.size, dtype=bool)
                exact[at] = e[pos[at]] == FLOAT32
                want = want[~exact]
            if want.size:
                out.append(KeyRecord(j, ch, FLOAT32, want, src.values(ch, j, want)))
    return out


def _merge_records(records: list, fixes: list) -> list:
    """Records with ``fixes`` folded in (a fix replaces a key of the same frame)."""
    adds: dict = {}
    for r in list(records) + list(fixes):
        bucket = adds.setdefault((r.joint, r.channel, r.encoding), {})
        for f, v in zip(r.frames.tolist(), r.stored):
            bucket[f] = v
    # a frame fixed in float32 is no longer a short of the same channel
    for (j, ch, enc), keys in adds.items():
        if enc == NORMALIZED_INT16 and (j, ch, FLOAT32) in adds:
            for f in list(keys):
                if f in adds[(j, ch, FLOAT32)]:
                    del keys[f]
    return _group(adds)


# -- in a file (SPEC 10) ---------------------------------------------------------------------------

def encode_tiers(clip: Clip, bounds_mm=DEFAULT_TIERS_MM, shell_mm: float = ACL_SHELL_MM, source: dict | None = None):
    """A tiered clip as frames for a container: an `encoder.EncodedClip` whose frames are the
    metadata frame and one frame per tier (SPEC 10), checked by decoding them back."""
    from .encoder import EncodedClip, WRITER

    tiers = build_tiers(clip, bounds_mm, shell_mm)
    h = tiers.header
    meta = {
        "kind": KIND,
        "name": clip.name,
        "frame_count": clip.frame_count,
        "frame_time": clip.frame_time,
        "unit": {"name": clip.unit.name, "metres": clip.unit.metres, "guessed": clip.unit_guessed},
        "skeleton": clip.skeleton.to_dict(),
        "fps": h.fps,
        "shell_mm": h.shell_mm,
        "interpolation": LINEAR,
        "rest_rotations": h.rest_rotations.tolist(),
        "rest_translations": h.rest_translations.tolist(),
        "tiers": [{"max_error_mm": t.max_error_mm, "reached_mm": t.reached_mm, "keys": t.key_count,
                   "worst_point": t.worst_point, "worst_frame": t.worst_frame} for t in tiers.tiers],
    }
    if source:
        meta["source"] = source
    frames = [compress(pack_meta(meta))]
    held = KeySet(h)
    for t in tiers.tiers:  # a refining tier's values are predicted from the keys of the tiers before
        frames.append(compress(pack_records(t.records, held)))
        held.apply(t.records)
    settings = TierSettings(tuple(t.max_error_mm for t in tiers.tiers), shell_mm).to_dict()
    config = {"settings": settings, "writer": WRITER, "format_version": TIERS_VERSION}
    enc = EncodedClip(clip.name, frames, [0] * len(frames), config, meta, clip.frame_count * clip.joint_count * 28)
    dec = TieredDecoder(frames[0], what="(tier check)")
    back = dec.keyset(frames[1:])
    want = tiers.keyset()
    if back.channels().keys() != want.channels().keys() or any(
            not (np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]))
            for a, b in zip(back.channels().values(), want.channels().values())):
        raise AssertionError("internal: the tier frames do not decode to the checked keys")  # never returned
    enc.tiers = tiers
    return enc


TIERS_VERSION = 3  # the format version that brought tiered clips (SPEC.md change log)
assert TIERS_VERSION <= FORMAT_VERSION


class TieredDecoder:
    """A tiered clip's decoder (SPEC 10), made from its metadata frame, which it checks.

    Attributes: ``meta``, ``skeleton``, ``frame_count``, ``rate`` (frames per second),
    ``header`` (`keystream.KeyHeader`), ``tiers`` (the metadata's list: bound, reached, keys),
    ``chunk_count`` (the number of tier frames). ``frames`` arguments are a list of tier frames
    (tier 0 first) or a function from a tier number to its frame; only tiers ``0..tier`` are read.
    """

    def __init__(self, meta_frame: bytes, skeletons=None, dctx=None, what: str = "clip", stored_bytes: int | None = None):
        from .decoder import EXPANSION, MAX_FRAMES, resolve_skeleton

        self.what = what
        self._dctx = dctx
        meta = unpack_meta(decompress(meta_frame, f"{what} metadata", dctx), what)
        resolve_skeleton(meta, what, skeletons)
        need = ("kind", "frame_count", "frame_time", "unit", "skeleton", "fps", "rest_rotations", "rest_translations",
                "tiers")
        missing = [k for k in need if k not in meta]
        if missing or meta.get("kind") != KIND:
            raise FormatError(f"{what}: tiered-clip metadata lacks {', '.join(missing) or 'kind keys'}")
        if meta.get("interpolation", LINEAR) != LINEAR:
            raise FormatError(f"{what}: interpolation {meta.get('interpolation')!r} is not one this decoder knows")
        try:
            sk = meta["skeleton"]  # a shared skeleton may come made already (container.Archive)
            self.skeleton = sk if isinstance(sk, Skeleton) else Skeleton.from_dict(sk)
            unit = Unit(str(meta["unit"]["name"]), float(meta["unit"]["metres"]))
            frame_time = float(meta["frame_time"])
        except (KeyError, TypeError, ValueError) as e:
            raise FormatError(f"{what}: malformed metadata ({e})") from None
        T = meta["frame_count"]
        if type(T) is not int or not 1 <= T <= MAX_FRAMES or not (math.isfinite(unit.metres) and unit.metres > 0) \
                or not (math.isfinite(frame_time) and frame_time > 0):
            raise FormatError(f"{what}: frame_count, frame_time or unit out of range")
        sk = self.skeleton
        if stored_bytes is not None and T * sk.joint_count > EXPANSION * stored_bytes:  # as SPEC 7.1 for any clip
            raise FormatError(f"{what}: metadata field frame_count {T:,} with {sk.joint_count} joints is more than the "
                              f"{stored_bytes:,} bytes the clip stores can hold ({EXPANSION:,} joint-frames a byte); "
                              f"the file is corrupt")
        self.header = KeyHeader.from_json({
            "names": list(sk.names), "parents": sk.parents.tolist(), "rest_rotations": meta["rest_rotations"],
            "rest_translations": meta["rest_translations"], "end_site_parents": sk.end_site_parents.tolist(),
            "end_site_offsets": (sk.end_site_offsets * unit.metres).tolist(), "fps": meta["fps"],
            "shell_mm": meta.get("shell_mm", ACL_SHELL_MM), "frame_count": T}, what)
        tiers = meta["tiers"]
        if not (isinstance(tiers, list) and 1 <= len(tiers) <= MAX_TIERS and all(
                isinstance(t, dict) and isinstance(t.get("max_error_mm"), (int, float)) for t in tiers)):
            raise FormatError(f"{what}: tiers must be 1 to {MAX_TIERS} objects with max_error_mm")
        self.meta = meta
        self.unit = unit
        self.frame_count = T
        self.frame_time = frame_time
        self.rate = nominal_rate(frame_time)
        self.tiers = tiers
        self.chunk_count = len(tiers)
        self._sets: dict = {}

    def tier_index(self, tier: int | None) -> int:
        """A tier number (None: the finest), checked."""
        n = len(self.tiers)
        if tier is None:
            return n - 1
        if type(tier) is not int or not -n <= tier < n:
            bounds = ", ".join(f"{k}: {t['max_error_mm']:g} mm" for k, t in enumerate(self.tiers))
            raise InvalidParameterError(f"{self.what}: no tier {tier!r}; it has tiers {bounds}")
        return tier % n

    def records(self, tier: int, frame: bytes, held: KeySet) -> list[KeyRecord]:
        """Tier ``tier``'s records, given the keys of the tiers before it (``held``)."""
        what = f"{self.what}, tier {tier}"
        return unpack_records(decompress(frame, what, self._dctx), self.header.joint_count, self.frame_count, what, held)

    def tier_records(self, frames, tier: int | None = None) -> list[list[KeyRecord]]:
        """Each tier's records, tiers ``0..tier`` (reads those tiers' frames only)."""
        k = self.tier_index(tier)
        get = frames if callable(frames) else (lambda i: frames[i])
        held, out = KeySet(self.header), []
        for i in range(k + 1):
            out.append(self.records(i, get(i), held))
            held.apply(out[-1])
        return out

    def keyset(self, frames, tier: int | None = None) -> KeySet:
        """The keys of tiers ``0..tier`` (reads those tiers' frames only; kept for poses)."""
        k = self.tier_index(tier)
        hit = self._sets.get(k)
        if hit is not None:
            return hit
        get = frames if callable(frames) else (lambda i: frames[i])
        ks = KeySet(self.header)
        for i in range(k + 1):
            ks.apply(self.records(i, get(i), ks))
        self._sets = {k: ks}  # the last tier asked for: poses come in runs
        return ks

    def keyframes(self, frames) -> np.ndarray:
        """``(K,)`` the frames the finest tier keys on any channel (as `ClipDecoder.keyframes`)."""
        ks = self.keyset(frames)
        keyed = [f for f, _, _ in ks.channels().values()]
        return np.unique(np.concatenate(keyed)) if keyed else np.zeros(0, dtype=np.int64)

    def frame_range(self, start: int = 0, stop: int | None = None) -> tuple[int, int]:
        r = range(self.frame_count)[slice(start, stop)]
        if len(r) == 0:
            raise InvalidParameterError(f"{self.what}: frame range {start}:{stop} is empty for {self.frame_count} frames")
        return r.start, r.stop

    def decode(self, frames, start: int = 0, stop: int | None = None, name: str | None = None,
               tier: int | None = None) -> Clip:
        """Frames ``start:stop`` of the clip at ``tier`` (default: the finest) as a `Clip`: the
        keys' LINEAR interpolation at each frame time, translations in the clip's unit."""
        a, b = self.frame_range(start, stop)
        rot, tr = self.keyset(frames, tier).poses(np.arange(a, b) / self.header.fps)
        return Clip(self.skeleton, rot, tr / self.unit.metres, self.frame_time, self.unit,
                    name=name or self.meta.get("name", ""), unit_guessed=bool(self.meta["unit"].get("guessed", False)))

    def pose(self, time: float, frames, tier: int | None = None):
        """Local rotations ``(J, 4)`` and translations ``(J, 3)`` (clip unit) at ``time`` seconds."""
        rot, tr = self.keyset(frames, tier).pose(float(time))
        return rot, tr / self.unit.metres
