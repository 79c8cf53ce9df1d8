"""The clip: a skeleton animated over time, as contiguous arrays."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import quat
from .errors import InvalidClipError, InvalidParameterError
from .skeleton import Skeleton
from .units import Unit, UNITS

__all__ = ["Clip", "nominal_rate"]


def nominal_rate(frame_time: float) -> float:
    """The frame rate a file obviously means: 1 / 0.008333 = 120.005 Hz means 120 Hz.

    Rounds to the nearest integer rate when that is within 0.1 %, otherwise keeps the exact value.
    """
    exact = 1.0 / frame_time
    near = round(exact)
    return float(near) if near > 0 and abs(exact - near) <= 1e-3 * exact else exact


@dataclass(frozen=True, eq=False)
class Clip:
    """A skeletal motion clip.

    Attributes:
        skeleton: the joint hierarchy and the source's channel layout.
        rotations: ``(T, J, 4)`` local joint rotations, unit quaternions ``(x, y, z, w)``, signs
            made continuous over time at construction.
        translations: ``(T, J, 3)`` local joint translations in the parent's frame, in ``unit``.
            For joints without position channels this is the rest offset on every frame.
        frame_time: seconds per frame exactly as the source states it (``1 / exact_fps``).
        unit: the length unit of offsets and translations.
        name: a label (usually the source file's stem).
        euler_hint: optional ``(T, J, 3)`` Euler angles in degrees as the source file wrote them,
            so that a BVH writer can pick the same one of the many equivalent angle triples;
            dropped by anything that changes rotations.
        unit_guessed: True when the unit was guessed from the skeleton's height.
    """

    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    frame_time: float
    unit: Unit = UNITS["m"]
    name: str = ""
    euler_hint: np.ndarray | None = None
    unit_guessed: bool = False

    def __post_init__(self):
        if not isinstance(self.skeleton, Skeleton):
            raise InvalidClipError(f"`skeleton` must be a Skeleton, got {type(self.skeleton).__name__}")
        count = self.skeleton.joint_count
        rot = np.asarray(self.rotations, dtype=np.float64)
        if rot.ndim != 3 or rot.shape[1:] != (count, 4):
            raise InvalidClipError(f"Expected `rotations` to have shape (T, {count}, 4), got {rot.shape}")
        frames = rot.shape[0]
        if frames < 1:
            raise InvalidClipError("A clip needs at least one frame")
        tr = np.asarray(self.translations, dtype=np.float64)
        if tr.shape != (frames, count, 3):
            raise InvalidClipError(f"Expected `translations` to have shape ({frames}, {count}, 3), got {tr.shape}")
        for what, a in (("rotations", rot), ("translations", tr)):
            bad = ~np.isfinite(a)
            if bad.any():
                t, j = np.argwhere(bad)[0][:2]
                raise InvalidClipError(
                    f"`{what}` holds NaN or infinite values (first at frame {t}, joint {self.skeleton.names[j]!r})"
                )
        norms = np.linalg.norm(rot, axis=-1)
        off = np.abs(norms - 1.0) > 1e-3
        if off.any():
            t, j = np.argwhere(off)[0]
            raise InvalidClipError(
                f"`rotations` must be unit quaternions; frame {t}, joint {self.skeleton.names[j]!r} has norm {norms[t, j]:.6g}"
            )
        if np.abs(norms - 1.0).max() > 1e-12:  # leave already-unit data bit-exact
            rot = rot / norms[..., None]
        rot = np.ascontiguousarray(quat.continuous(rot, axis=0))
        tr = np.ascontiguousarray(tr)
        ft = float(self.frame_time)
        if not np.isfinite(ft) or ft <= 0:
            raise InvalidClipError(f"`frame_time` must be a positive number of seconds, got {self.frame_time!r}")
        if not isinstance(self.unit, Unit):
            raise InvalidClipError(f"`unit` must be a Unit, got {self.unit!r}")
        hint = self.euler_hint
        if hint is not None:
            hint = np.ascontiguousarray(hint, dtype=np.float64)
            if hint.shape != (frames, count, 3):
                raise InvalidClipError(f"Expected `euler_hint` to have shape ({frames}, {count}, 3), got {hint.shape}")
            hint.setflags(write=False)
        for a in (rot, tr):
            a.setflags(write=False)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "translations", tr)
        object.__setattr__(self, "frame_time", ft)
        object.__setattr__(self, "euler_hint", hint)

    @classmethod
    def _trusted(cls, skeleton, rotations, translations, frame_time, unit, name="", unit_guessed=False) -> "Clip":
        """A clip from arrays mocodec itself produced and knows to be valid (the decoder's
        output): no checks, no copies. Rotations must already be sign-continuous unit
        quaternions. Public constructors validate; this is for the decode hot path only."""
        clip = object.__new__(cls)
        for k, v in (("skeleton", skeleton), ("rotations", rotations), ("translations", translations),
                     ("frame_time", float(frame_time)), ("unit", unit), ("name", name), ("euler_hint", None),
                     ("unit_guessed", unit_guessed)):
            object.__setattr__(clip, k, v)
        return clip

    # -- sizes and rates ----------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        return self.rotations.shape[0]

    @property
    def joint_count(self) -> int:
        return self.skeleton.joint_count

    @property
    def exact_fps(self) -> float:
        """``1 / frame_time``: 120.0048 for a file that says ``Frame Time: 0.008333``."""
        return 1.0 / self.frame_time

    @property
    def fps(self) -> float:
        """The rate the source obviously means (120 for 120.005); see `nominal_rate`."""
        return nominal_rate(self.frame_time)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame at the nominal rate."""
        return (self.frame_count - 1) / self.fps

    # -- derived clips ------------------------------------------------------------------------
    def frames(self, start: int, stop: int) -> "Clip":
        """The frames ``start:stop`` (Python slice rules, step 1) as a new clip."""
        s = slice(start, stop)
        idx = range(self.frame_count)[s]
        if len(idx) == 0:
            raise InvalidParameterError(f"Frame range {start}:{stop} is empty for a clip of {self.frame_count} frames")
        hint = None if self.euler_hint is None else self.euler_hint[s]
        return replace(self, rotations=self.rotations[s], translations=self.translations[s], euler_hint=hint)

    def with_motion(self, rotations: np.ndarray, translations: np.ndarray) -> "Clip":
        """The same skeleton and timing with new motion (the Euler hint is dropped)."""
        return replace(self, rotations=rotations, translations=translations, euler_hint=None)

    def constant_tracks(self, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
        """Boolean ``(J,)`` pairs: joints whose rotation, and whose translation, never change."""
        rot_const = np.all(np.abs(self.rotations - self.rotations[:1]).max(axis=0) <= tol, axis=-1)
        tr_const = np.all(np.abs(self.translations - self.translations[:1]).max(axis=0) <= tol, axis=-1)
        return rot_const, tr_const
