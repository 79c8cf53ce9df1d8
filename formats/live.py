"""BVH read as it is written: a capture system's output, a growing file, a pipe.

`BVHStream` takes text in whatever pieces it arrives (a pipe hands over any number of bytes) and
returns the frames each piece completes. The hierarchy and the ``MOTION`` header come first, as
in a BVH file; ``Frames:`` may say anything (a capture does not know its length); then one frame
a line. Each frame is read exactly as `bvh.read_bvh` reads a file's frames. Anything malformed
(a line with the wrong number of values, a value that is not a number, NaN or infinity) is a
`ParseError` naming the source and the line, in ``error``; the frames before it are returned.
"""

from __future__ import annotations

import numpy as np

from ..codec.clip import Clip
from ..codec.errors import ParseError
from ..codec.units import Unit
from .bvh import channels_to_motion, read_bvh_bytes

__all__ = ["BVHStream", "MAX_HEADER_LINES", "MAX_LINE"]

MAX_HEADER_LINES = 100_000  # a hierarchy longer than this is not one
MAX_LINE = 1 << 20  # characters in one frame line


class BVHStream:
    """Frames of a BVH text stream, as they complete.

    ``label`` names the source in errors; ``units`` as `bvh.read_bvh`; ``name`` the clip.
    ``first`` is the first frame as a one-frame `Clip` (skeleton, unit, frame time) once read;
    ``frames`` counts the frames returned; ``line`` the lines read.
    """

    def __init__(self, label: str, units: str | Unit | None = None, name: str = "live"):
        self.label = label
        self.units = units
        self.name = name
        self.first: Clip | None = None
        self.frames = 0
        self.line = 0
        self._partial = ""
        self._head: list[str] = []
        self._frames_line: int | None = None
        self._motion_done = False
        self.error: ParseError | None = None  # the first bad line; the frames before it were returned

    def feed(self, text: str) -> tuple[np.ndarray, np.ndarray]:
        """Rotations ``(n, J, 4)`` and translations ``(n, J, 3)`` of the frames ``text`` completes
        (``n`` may be 0; before the first frame the skeleton is unknown and both are None). After
        a bad line, the frames before it, and ``error`` is set; feeding more raises it."""
        if self.error is not None:
            raise self.error
        text = self._partial + text
        lines = text.split("\n")
        self._partial = lines.pop()
        if len(self._partial) > MAX_LINE:
            raise ParseError(f"a line longer than {MAX_LINE} characters", self.label, self.line + 1)
        return self._lines([ln.rstrip("\r") for ln in lines])

    def finish(self) -> tuple[np.ndarray, np.ndarray]:
        """The source has ended: its last line, if it had no line break."""
        rest, self._partial = self._partial, ""
        return self._lines([rest.rstrip("\r")] if rest.strip() else [])

    def _empty(self):
        if self.first is None:
            return None, None
        J = self.first.joint_count
        return np.zeros((0, J, 4)), np.zeros((0, J, 3))

    def _lines(self, lines: list[str]):
        start = self.line
        self.line += len(lines)
        i = 0
        out_r, out_t = [], []
        while i < len(lines) and self.first is None:
            ln = lines[i]
            n = start + i + 1
            i += 1
            if not self._motion_done:
                self._head.append(ln)
                word = ln.strip().lower()
                if word.startswith("frames:"):
                    self._frames_line = len(self._head) - 1
                elif word.startswith("frame time:"):
                    self._motion_done = True
                if len(self._head) > MAX_HEADER_LINES:
                    raise ParseError(f"no 'Frame Time:' line in the first {MAX_HEADER_LINES} lines: not a BVH stream",
                                     self.label, n)
                continue
            if not ln.strip():
                self._head.append(ln)
                continue
            head = list(self._head)
            if self._frames_line is not None:
                head[self._frames_line] = "Frames: 1"  # a capture cannot know its length
            clip = read_bvh_bytes(("\n".join(head + [ln]) + "\n").encode("utf-8"), self.label, self.units, self.name)
            self.first = clip
            self.frames = 1
            out_r.append(clip.rotations)
            out_t.append(clip.translations)
        if self.first is None:
            return None, None
        body = [(start + k + 1, ln) for k, ln in enumerate(lines[i:], start=i) if ln.strip()]
        if body and self.error is None:
            r, t = self._values(body)
            out_r.append(r)
            out_t.append(t)
        if not out_r:
            return self._empty()
        return np.concatenate(out_r), np.concatenate(out_t)

    def _values(self, body):
        """Frames of data lines ``[(line number, text)]``, checked as `bvh.read_bvh` checks them:
        the frames before a bad line, and that line's error in ``self.error``."""
        sk = self.first.skeleton
        nchan = sk.channel_count
        rows = []
        for n, text in body:
            toks = text.split()
            frame = self.frames + len(rows)
            if len(toks) != nchan:
                word = "few" if len(toks) < nchan else "many"
                self.error = ParseError(f"frame {frame} has {len(toks)} values, too {word} for the {nchan} channels "
                                        f"of the hierarchy", self.label, n)
                break
            try:
                row = np.array(toks, dtype=np.float64)
            except ValueError:
                bad = next(t for t in toks if not _is_number(t))
                self.error = ParseError(f"frame {frame}: {bad!r} is not a number", self.label, n)
                break
            if not np.isfinite(row).all():
                self.error = ParseError(f"frame {frame} holds NaN or infinity", self.label, n)
                break
            rows.append(row)
        values = np.array(rows, dtype=np.float64).reshape(len(rows), nchan)
        rot, tr = channels_to_motion(sk, values)
        self.frames += len(rows)
        return rot, tr


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False
