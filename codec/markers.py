"""Marker clips: points without a hierarchy (C3D), as contiguous arrays.

The skeletal `Clip` is what mocodec encodes; a `Markers` clip is what optical capture files
hold. Missing samples (a marker not seen on a frame) are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .clip import nominal_rate
from .errors import InvalidClipError
from .units import Unit

__all__ = ["Markers"]


@dataclass(frozen=True, eq=False)
class Markers:
    """Marker trajectories.

    Attributes:
        positions: ``(T, M, 3)`` float64 in ``unit``; NaN where a marker is missing.
        labels: ``(M,)`` marker names.
        frame_time: seconds per frame as the file states it.
        unit: the length unit.
        name: a label (usually the file's stem).
    """

    positions: np.ndarray
    labels: tuple[str, ...]
    frame_time: float
    unit: Unit
    name: str = ""

    def __post_init__(self):
        pos = np.ascontiguousarray(self.positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InvalidClipError(f"Expected `positions` to have shape (T, M, 3), got {pos.shape}")
        if pos.shape[0] < 1:
            raise InvalidClipError("A marker clip needs at least one frame")
        if np.isinf(pos).any():
            raise InvalidClipError("`positions` holds infinite values (missing samples are NaN)")
        labels = tuple(str(x) for x in self.labels)
        if len(labels) != pos.shape[1]:
            raise InvalidClipError(f"{len(labels)} labels for {pos.shape[1]} markers")
        if not np.isfinite(self.frame_time) or self.frame_time <= 0:
            raise InvalidClipError(f"`frame_time` must be a positive number of seconds, got {self.frame_time!r}")
        pos.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "frame_time", float(self.frame_time))

    @property
    def frame_count(self) -> int:
        return self.positions.shape[0]

    @property
    def marker_count(self) -> int:
        return self.positions.shape[1]

    @property
    def fps(self) -> float:
        return nominal_rate(self.frame_time)

    @property
    def missing_fraction(self) -> float:
        """Share of marker samples that are missing."""
        return float(np.isnan(self.positions[..., 0]).mean())
