"""One entry point for reading any supported mocap file."""

from __future__ import annotations

from pathlib import Path

from ..codec.clip import Clip
from ..codec.errors import InvalidParameterError
from ._text import check_input
from .acclaim import read_amc
from .bvh import read_bvh

__all__ = ["load_clip", "load_motion", "MOCAP_SUFFIXES", "find_mocap_files"]

MOCAP_SUFFIXES = (".bvh", ".amc", ".c3d")


def load_clip(path, *, asf=None, fps: float | None = None, units: str | None = None) -> Clip:
    """Read a BVH or AMC file (by its suffix) into a `Clip`.

    Args:
        asf: AMC only: the skeleton file (default: found beside the AMC, see `find_asf`).
        fps: AMC only: frames per second (default 120, as CMU and HDM05 record).
        units: BVH only: the length unit (default: guessed from the skeleton's height).
    """
    p = check_input(path)
    suffix = p.suffix.lower()
    if suffix == ".c3d":
        raise InvalidParameterError(
            f"{p}: C3D holds marker points without a skeleton; `mocodec info` reads it, but encoding, "
            "keyframes and reports need a skeletal clip (BVH or ASF/AMC)")
    if suffix == ".bvh":
        if asf is not None:
            raise InvalidParameterError(f"{p}: --asf applies to AMC files only")
        return read_bvh(p, units=units)
    if suffix == ".amc":
        return read_amc(p, asf=asf, fps=120.0 if fps is None else fps)
    raise InvalidParameterError(f"{p}: unknown file type {p.suffix!r}; mocodec reads {', '.join(MOCAP_SUFFIXES)}")


def find_mocap_files(paths) -> list[Path]:
    """Files given, and the mocap files inside folders given (recursively, sorted)."""
    out: list[Path] = []
    for path in paths:
        p = Path(path)
        if p.is_dir():
            out.extend(sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in MOCAP_SUFFIXES))
        else:
            out.append(p)
    return out


def load_motion(path, *, asf=None, fps: float | None = None, units: str | None = None):
    """A `Clip` for BVH and AMC files, a `Markers` clip for C3D files."""
    p = check_input(path)
    if p.suffix.lower() == ".c3d":
        from .c3d import read_c3d

        return read_c3d(p)
    return load_clip(p, asf=asf, fps=fps, units=units)
