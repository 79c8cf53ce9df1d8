"""One entry point for reading any supported mocap file, and a record of what it chose.

Options that do not apply to a file's format are not errors: they are ignored with a warning,
``warnings.warn(..., IgnoredOptionWarning)``, so that one command line can name ``--units`` for
a folder of mixed BVH and AMC files. Callers who want them as errors use
``warnings.simplefilter("error", IgnoredOptionWarning)``; the command line prints each as one
line. Which options apply:

    ========  =====================================  ==========================================
    option    applies to                             ignored for
    ========  =====================================  ==========================================
    asf       AMC (the skeleton file)                BVH (its skeleton is inside), C3D (none)
    fps       AMC (the file has no rate)             BVH (``Frame Time``), C3D (the header's)
    units     BVH (the file has no unit)             AMC (the ASF says), C3D (``POINT:UNITS``)
    ========  =====================================  ==========================================
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

from ..codec.clip import Clip
from ..codec.errors import InvalidParameterError
from ._text import check_input
from .acclaim import AsfSkeleton, check_fps, choose_asf, read_amc, read_asf
from .bvh import read_bvh

__all__ = ["load_clip", "load_motion", "load_with_source", "Source", "IgnoredOptionWarning", "MOCAP_SUFFIXES",
           "find_mocap_files"]

MOCAP_SUFFIXES = (".bvh", ".amc", ".c3d")

_IGNORED = {
    ".bvh": {"asf": "a BVH file holds its own skeleton", "fps": "a BVH file states its frame time"},
    ".amc": {"units": "the ASF skeleton states the unit"},
    ".c3d": {"asf": "a C3D file holds markers, not a skeleton", "fps": "the C3D header states the frame rate",
             "units": "the C3D file states its unit (POINT:UNITS)"},
}


class IgnoredOptionWarning(UserWarning):
    """An option given for a file whose format does not use it (``units`` for an AMC, ...)."""


@dataclass(frozen=True)
class Source:
    """Where a clip came from and what the loader chose to read it.

    Attributes:
        path: the file read.
        format: ``"bvh"``, ``"amc"`` or ``"c3d"``.
        skeleton: for an AMC, the ASF file it was read with; else None.
        skeleton_found: how that ASF was chosen: ``"given"``, or `choose_asf`'s reason
            (``"found beside the AMC"``, ``"named in the AMC's header"``, ...).
        ignored: the options given that do not apply to this format (each also warned about).
    """

    path: Path
    format: str
    skeleton: Path | None = None
    skeleton_found: str | None = None
    ignored: tuple[str, ...] = ()

    def describe(self) -> list[str]:
        """Lines for `info`: ``skeleton: HDM_bd.asf (found beside the AMC)``."""
        out = []
        if self.skeleton is not None:
            how = "given with --asf" if self.skeleton_found == "given" else self.skeleton_found
            out.append(f"skeleton: {self.skeleton.name} ({how})")
        return out


def load_with_source(path, *, asf=None, fps: float | None = None, units: str | None = None):
    """``(motion, Source)``: a `Clip` for BVH and AMC files, a `Markers` clip for C3D files,
    and what was chosen to read it (the ASF of an AMC, the options ignored).

    Args:
        asf: AMC only: the skeleton file, or an `AsfSkeleton` already read (default: found
            near the AMC, see `acclaim.find_asf`).
        fps: AMC only: frames per second, 1/60 to 100,000 (default 120, as CMU and HDM05 record).
        units: BVH only: the length unit (default: guessed from the skeleton's height).

    An option given for a format it does not apply to is ignored with an `IgnoredOptionWarning`
    (see the module docstring). Errors: InputNotFoundError, ParseError (file and line),
    InvalidParameterError (an unknown suffix, an fps out of range, an ambiguous ASF).
    """
    p = check_input(path)
    suffix = p.suffix.lower()
    if suffix not in MOCAP_SUFFIXES:
        raise InvalidParameterError(f"{p}: unknown file type {p.suffix!r}; mocodec reads {', '.join(MOCAP_SUFFIXES)}")
    given = {"asf": asf, "fps": fps, "units": units}
    ignored = tuple(k for k in _IGNORED[suffix] if given[k] is not None)
    for k in ignored:
        warnings.warn(IgnoredOptionWarning(f"{p}: --{k} does not apply here and is ignored: {_IGNORED[suffix][k]}"),
                      stacklevel=2)
    if suffix == ".bvh":
        return read_bvh(p, units=units), Source(p, "bvh", ignored=ignored)
    if suffix == ".c3d":
        from .c3d import read_c3d

        return read_c3d(p), Source(p, "c3d", ignored=ignored)
    rate = check_fps(120.0 if fps is None else fps)
    if isinstance(asf, AsfSkeleton):  # already read
        skel = asf
    else:
        asf_path, found = choose_asf(p) if asf is None else (check_input(asf), "given")
        skel = read_asf(asf_path, found=found)
    clip = read_amc(p, asf=skel, fps=rate)
    return clip, Source(p, "amc", skeleton=Path(skel.path), skeleton_found=skel.found, ignored=ignored)


def load_clip(path, *, asf=None, fps: float | None = None, units: str | None = None) -> Clip:
    """Read a BVH or AMC file (by its suffix) into a `Clip` (`load_with_source` without the record).

    A C3D file is an InvalidParameterError here: it holds markers, not a skeleton.
    """
    p = check_input(path)
    if p.suffix.lower() == ".c3d":
        raise InvalidParameterError(
            f"{p}: C3D holds marker points without a skeleton; `mocodec info` reads it, but encoding, "
            "keyframes and reports need a skeletal clip (BVH or ASF/AMC)")
    return load_with_source(p, asf=asf, fps=fps, units=units)[0]


def load_motion(path, *, asf=None, fps: float | None = None, units: str | None = None):
    """A `Clip` for BVH and AMC files, a `Markers` clip for C3D files (`load_with_source`)."""
    return load_with_source(path, asf=asf, fps=fps, units=units)[0]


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
