"""The skeleton: joint names, hierarchy, rest offsets, end sites and the source's channel layout."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import InvalidClipError

__all__ = ["Skeleton", "ROTATION_CHANNELS", "POSITION_CHANNELS"]

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_ALL_CHANNELS = frozenset(ROTATION_CHANNELS + POSITION_CHANNELS)


def _float_array(value, shape_tail: tuple[int, ...], what: str) -> np.ndarray:
    a = np.ascontiguousarray(value, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise InvalidClipError(f"Expected `{what}` to have shape (n, {', '.join(map(str, shape_tail))}), got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidClipError(f"`{what}` holds NaN or infinite values")
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy.

    Attributes:
        names: joint names, unique, shape (J,).
        parents: parent index per joint, -1 for a root; every parent comes before its children.
        offsets: ``(J, 3)`` rest translation of each joint in its parent's frame (the BVH OFFSET).
        end_site_parents: ``(E,)`` joint each end site hangs from (BVH ``End Site``).
        end_site_offsets: ``(E, 3)`` end-site offsets in their joint's frame.
        channels: per joint, the source's channel names in file order (e.g. ``("Zrotation",
            "Xrotation", "Yrotation")``); this is what a BVH writer reproduces. The rotation
            order of a joint is the order of its rotation channels.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    end_site_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    end_site_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    channels: tuple[tuple[str, ...], ...] | None = None

    def __post_init__(self):
        names = tuple(str(n) for n in self.names)
        count = len(names)
        if count == 0:
            raise InvalidClipError("A skeleton needs at least one joint")
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if not n or n != n.strip() or "\n" in n:
                raise InvalidClipError(f"Joint {i} has an empty name or one that starts or ends with blanks: {n!r}")
            if n in seen:
                raise InvalidClipError(f"Joint name {n!r} is used twice (joints {seen[n]} and {i})")
            seen[n] = i
        parents = np.ascontiguousarray(self.parents, dtype=np.int64)
        if parents.shape != (count,):
            raise InvalidClipError(f"Expected `parents` to have shape ({count},), got {parents.shape}")
        bad = np.nonzero((parents < -1) | (parents >= np.arange(count)))[0]
        if bad.size:
            j = int(bad[0])
            raise InvalidClipError(
                f"Joint {names[j]!r} has parent index {int(parents[j])}: parents must come before their children"
            )
        offsets = _float_array(self.offsets, (3,), "offsets")
        if offsets.shape[0] != count:
            raise InvalidClipError(f"Expected `offsets` to have shape ({count}, 3), got {offsets.shape}")
        es_parents = np.ascontiguousarray(self.end_site_parents, dtype=np.int64).reshape(-1)
        es_offsets = _float_array(np.reshape(self.end_site_offsets, (-1, 3)), (3,), "end_site_offsets")
        if es_parents.shape[0] != es_offsets.shape[0]:
            raise InvalidClipError("`end_site_parents` and `end_site_offsets` differ in length")
        if es_parents.size and (es_parents.min() < 0 or es_parents.max() >= count):
            raise InvalidClipError("An end site hangs from a joint index that does not exist")
        channels = self.channels
        if channels is None:
            channels = tuple(
                POSITION_CHANNELS + ("Zrotation", "Yrotation", "Xrotation") if p < 0 else ("Zrotation", "Yrotation", "Xrotation")
                for p in parents
            )
        channels = tuple(tuple(str(c) for c in ch) for ch in channels)
        if len(channels) != count:
            raise InvalidClipError(f"Expected channels for {count} joints, got {len(channels)}")
        for n, ch in zip(names, channels):
            unknown = [c for c in ch if c not in _ALL_CHANNELS]
            if unknown:
                raise InvalidClipError(f"Joint {n!r} has unknown channel {unknown[0]!r}")
            if len(set(ch)) != len(ch):
                raise InvalidClipError(f"Joint {n!r} names a channel twice: {' '.join(ch)}")
        for attr, value in (
            ("names", names),
            ("parents", parents),
            ("offsets", offsets),
            ("end_site_parents", es_parents),
            ("end_site_offsets", es_offsets),
            ("channels", channels),
        ):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, attr, value)

    # -- derived, read-only views -------------------------------------------------------------
    @property
    def joint_count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InvalidClipError(f"No joint named {name!r}") from None

    @cached_property
    def depth(self) -> np.ndarray:
        """Depth of every joint, 0 for roots."""
        d = np.zeros(self.joint_count, dtype=np.int64)
        for j, p in enumerate(self.parents):
            if p >= 0:
                d[j] = d[p] + 1
        return d

    @cached_property
    def levels(self) -> tuple[np.ndarray, ...]:
        """Joint indices grouped by depth: forward kinematics runs one vectorized step per level."""
        return tuple(np.nonzero(self.depth == k)[0] for k in range(int(self.depth.max()) + 1))

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        kids: list[list[int]] = [[] for _ in range(self.joint_count)]
        for j, p in enumerate(self.parents):
            if p >= 0:
                kids[p].append(j)
        return tuple(tuple(k) for k in kids)

    @cached_property
    def rotation_orders(self) -> tuple[str, ...]:
        """Per joint, the axes of its rotation channels in file order, e.g. ``"ZXY"`` ('' if none)."""
        return tuple("".join(c[0] for c in ch if c in ROTATION_CHANNELS) for ch in self.channels)

    @cached_property
    def has_position(self) -> np.ndarray:
        """Boolean ``(J,)``: joints whose source has position channels (animated translation)."""
        return np.array([any(c in POSITION_CHANNELS for c in ch) for ch in self.channels], dtype=bool)

    @property
    def channel_count(self) -> int:
        return sum(len(ch) for ch in self.channels)

    @property
    def leaves(self) -> np.ndarray:
        return np.array([j for j in range(self.joint_count) if not self.children[j]], dtype=np.int64)

    def rest_positions(self, end_sites: bool = True) -> np.ndarray:
        """World positions of the rest pose (zero rotations, offsets as translations), ``(J[+E], 3)``."""
        pos = np.zeros((self.joint_count, 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        if end_sites and self.end_site_parents.size:
            pos = np.concatenate([pos, pos[self.end_site_parents] + self.end_site_offsets])
        return pos

    def to_dict(self) -> dict:
        """JSON-ready description (used by the container)."""
        return {
            "names": list(self.names),
            "parents": self.parents.tolist(),
            "offsets": self.offsets.tolist(),
            "end_site_parents": self.end_site_parents.tolist(),
            "end_site_offsets": self.end_site_offsets.tolist(),
            "channels": [list(c) for c in self.channels],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        return cls(
            names=tuple(d["names"]),
            parents=np.asarray(d["parents"], dtype=np.int64),
            offsets=np.asarray(d["offsets"], dtype=np.float64).reshape(-1, 3),
            end_site_parents=np.asarray(d["end_site_parents"], dtype=np.int64),
            end_site_offsets=np.asarray(d["end_site_offsets"], dtype=np.float64).reshape(-1, 3),
            channels=tuple(tuple(c) for c in d["channels"]),
        )
