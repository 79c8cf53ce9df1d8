"""Reading source files as text, in one place: existence checks, binary detection, decoding,
line splitting, strict numbers, and a vectorized tokenizer for the number-heavy sections.

Every reader goes through here, so that on any input, however hostile, the same rules hold:

- a file is called binary from its first 4 KiB, before the rest is read, and a NUL byte anywhere
  is an error, not a number;
- lines end at ``\\n``, ``\\r\\n`` or a lone ``\\r`` (what editors count), and tokens are separated
  by ASCII whitespace (space, tab, vertical tab, form feed), everywhere in every format;
- numbers are plain ASCII decimals (``-12.5``, ``.0083333``, ``1e-3``); integers plain ASCII
  digits; anything else (``²``, ``1_000``, ``0x10``, ``١``) is "not a number", and a finite value
  beyond `MAX_ABS` is refused: no capture holds one, and the codec's lattices could not store it;
- big sections are parsed in chunks of whole lines, so that memory stays a small multiple of the
  file's size whatever its shape, and nothing is allocated for a count a file claims before the
  bytes holding it are known to be there.
"""

from __future__ import annotations

import codecs
import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from ..codec.errors import InputNotFoundError, ParseError

__all__ = [
    "MAX_ABS", "MIN_FRAME_TIME", "MAX_FRAME_TIME", "check_input", "read_bytes", "read_text", "decode", "encoding_of",
    "iter_lines", "line_count", "parse_int", "parse_number", "check_frame_time", "check_magnitude",
    "Chunk", "chunks", "floats", "first_bad_number",
]

# No real capture holds a coordinate or an angle this large in any unit a mocap file uses
# (1e9 mm is 1,000 km; 1e9 degrees is 2.8 million turns); larger ones are damage or attack.
MAX_ABS = 1e9
# Frame times a capture can have: 100 kHz (the fastest optical systems at reduced resolution)
# down to one frame a minute.
MIN_FRAME_TIME = 1e-5
MAX_FRAME_TIME = 60.0

HEAD = 4096  # bytes read to decide "binary" before reading the rest
CHUNK = 1 << 18  # bytes of whole lines tokenized at a time
WHITESPACE = b" \t\n\r\x0b\x0c"  # what bytes.split() and numpy's text parser split on

_BREAK = re.compile(rb"\r\n|\r|\n")
_BREAK_STR = re.compile(r"\r\n|\r|\n")
_INT = re.compile(r"[0-9]+")
_NUMBER = re.compile(rb"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NUMBER_STR = re.compile(_NUMBER.pattern.decode())
_NONFINITE = re.compile(rb"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_WS = np.zeros(256, dtype=bool)
_WS[list(WHITESPACE)] = True
# bytes that never occur in a text file (control characters other than tab, line ends, form
# feed, vertical tab and escape)
_CONTROL = np.zeros(256, dtype=bool)
_CONTROL[[b for b in range(32) if b not in (9, 10, 11, 12, 13, 27)] + [127]] = True


def check_input(path) -> Path:
    """``path`` as a Path, or InputNotFoundError when it is missing or not a regular file."""
    p = Path(path)
    if not p.exists():
        raise InputNotFoundError(f"{p}: no such file", path=str(p))
    if p.is_dir():
        raise InputNotFoundError(f"{p}: is a folder, expected a file", path=str(p))
    if not p.is_file():
        raise InputNotFoundError(f"{p}: not a regular file (a device, pipe or socket?)", path=str(p))
    if not os.access(p, os.R_OK):
        raise InputNotFoundError(f"{p}: not readable (check its permissions)", path=str(p))
    return p


def _binary(head: bytes, path: str) -> None:
    codes = np.frombuffer(head, dtype=np.uint8)
    nul = head.find(b"\0")
    if nul >= 0:
        raise ParseError(f"the file is binary, not text (a NUL byte at byte offset {nul})", path)
    if codes.size and _CONTROL[codes].mean() > 0.05:
        raise ParseError("the file is binary, not text (control bytes in its first 4 KiB)", path)


def read_bytes(path) -> tuple[Path, bytes]:
    """The bytes of a text file (a UTF-8 byte-order mark removed), after checking it is text.

    The first 4 KiB decide whether it is binary before the rest is read: a 2 GB binary file
    costs 4 KiB. A NUL byte anywhere, or an empty file, is a ParseError.
    """
    p = check_input(path)
    spath = str(p)
    with open(p, "rb") as f:
        _binary(f.read(HEAD), spath)
        f.seek(0)
        data = f.read()
    if not data or data.isspace():
        raise ParseError("the file is empty", spath)
    nul = data.find(b"\0", HEAD)
    if nul >= 0:
        raise ParseError(f"the file is binary, not text (a NUL byte at byte offset {nul})", spath)
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark, as some Windows tools write
        data = data[3:]
    return p, data


def decode(data: bytes) -> str:
    """UTF-8 where valid, else latin-1 (HDM05 AMC headers hold latin-1 bytes)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def encoding_of(data: bytes) -> str:
    """``"utf-8"`` when all of ``data`` is valid UTF-8, else ``"latin-1"`` (as `decode` reads it),
    checked a piece at a time: the file is never decoded whole."""
    if data.isascii():
        return "utf-8"
    dec = codecs.getincrementaldecoder("utf-8")()
    try:
        for i in range(0, len(data), CHUNK):
            dec.decode(data[i: i + CHUNK])
        dec.decode(b"", final=True)
    except UnicodeDecodeError:
        return "latin-1"
    return "utf-8"


def read_text(path) -> tuple[Path, str]:
    """The file's text (`read_bytes`, then `decode`)."""
    p, data = read_bytes(path)
    return p, decode(data)


def iter_lines(text, start: int = 0, first_line: int = 1, size: int = 1 << 20):
    """``(line number, line)`` of ``text`` (str or bytes) from offset ``start``, lazily: split a
    piece of about ``size`` characters at a time, so that a huge text costs one piece."""
    nl, cr, crlf = ("\n", "\r", "\r\n") if isinstance(text, str) else (b"\n", b"\r", b"\r\n")
    pos, n, end = start, first_line, len(text)
    while pos < end:
        stop = min(pos + size, end)
        if stop < end:
            k = text.find(nl, stop - 1)  # cut after a LF: a CRLF is never split
            stop = end if k < 0 else k + 1
        piece = text[pos:stop]
        if cr in piece:
            piece = piece.replace(crlf, nl).replace(cr, nl)
        lines = piece.split(nl)
        if piece.endswith(nl):
            lines.pop()
        for line in lines:
            yield n, line
            n += 1
        pos = stop


def line_count(data: bytes, start: int = 0, stop: int | None = None) -> int:
    """Line breaks in ``data[start:stop]`` (``\\r\\n`` counts once)."""
    stop = len(data) if stop is None else stop
    return data.count(b"\n", start, stop) + data.count(b"\r", start, stop) - data.count(b"\r\n", start, stop)


def parse_int(text: str, what: str, path: str, line: int | None, limit: int = 10**12) -> int:
    """A count written as plain ASCII digits, at most ``limit``."""
    text = text.strip()
    if not _INT.fullmatch(text):
        raise ParseError(f"{what} must be a whole number written in digits 0-9, got {text!r}", path, line)
    if len(text) > len(str(limit)) or int(text) > limit:
        raise ParseError(f"{what} {text[:20]}{'...' if len(text) > 20 else ''} is beyond {limit:,}", path, line)
    return int(text)


def parse_number(token, what: str, path: str, line: int | None, limit: float = MAX_ABS) -> float:
    """A plain ASCII decimal (str or bytes), finite and at most ``limit`` in magnitude."""
    grammar = _NUMBER_STR if isinstance(token, str) else _NUMBER
    if not grammar.fullmatch(token):
        shown = token if isinstance(token, str) else token.decode("latin-1")
        if _NONFINITE.fullmatch(shown.encode("latin-1", "replace")):
            raise ParseError(f"{what} holds NaN or infinity", path, line)
        raise ParseError(f"{what}: {shown!r} is not a number", path, line)
    value = float(token)
    if not -limit <= value <= limit:  # also inf: a decimal like 1e999 overflows
        check_magnitude(value, what, path, line, limit)
    return value


def check_magnitude(value: float, what: str, path: str, line: int | None, limit: float = MAX_ABS) -> None:
    """A ParseError unless ``value`` is finite and at most ``limit`` in magnitude."""
    if not math.isfinite(value):
        raise ParseError(f"{what} holds NaN or infinity", path, line)
    if abs(value) > limit:
        raise ParseError(f"{what}: {value:.6g} is beyond ±{limit:g}, more than any capture holds", path, line)


def check_frame_time(seconds: float, what: str, path: str | None, line: int | None) -> float:
    """``seconds`` when it is a frame time a capture can have (`MIN_FRAME_TIME`..`MAX_FRAME_TIME`)."""
    if not (MIN_FRAME_TIME <= seconds <= MAX_FRAME_TIME):
        raise ParseError(
            f"{what} {seconds:.6g} s is not a frame time a capture has: it must be a positive number of "
            f"seconds from {MIN_FRAME_TIME:g} to {MAX_FRAME_TIME:g} (a rate of 1/{MAX_FRAME_TIME:g} Hz to "
            f"{1 / MIN_FRAME_TIME:,.0f} Hz)", path, line)
    return seconds


class Chunk:
    """Whole lines ``data[start:stop]``, tokenized: byte spans and line numbers of its tokens.

    Attributes:
        starts, ends: ``(N,)`` token byte offsets relative to ``start``.
        line_first: ``(L,)`` index of the first token of each line that holds one (sorted).
        line_tokens: ``(L,)`` tokens on each of those lines; ``line_number``: their 1-based
            line numbers in the file.
        breaks: line breaks in the chunk (the next chunk's first line is ``first_line + breaks``).

    About 40 bytes per token at the peak (a dense chunk of one-character tokens: 20 times its
    size), which is why chunks are small.
    """

    def __init__(self, data: bytes, start: int, stop: int, first_line: int):
        self.data, self.start, self.stop, self.first_line = data, start, stop, first_line
        arr = np.frombuffer(data, dtype=np.uint8, count=stop - start, offset=start)
        edge = np.diff((~_WS[arr]).view(np.int8), prepend=np.int8(0), append=np.int8(0))
        self.starts = np.flatnonzero(edge == 1)
        self.ends = np.flatnonzero(edge == -1)
        del edge
        lf = arr == 10
        cr = arr == 13
        cr[:-1] &= ~lf[1:]  # a CR right before LF is part of that line break
        lf |= cr
        del cr
        brk = np.flatnonzero(lf)
        del lf
        self.breaks = int(brk.size)
        token_line = np.searchsorted(brk, self.starts)
        del brk
        if token_line.size:
            new = np.empty(token_line.size, dtype=bool)
            new[0] = True
            np.not_equal(token_line[1:], token_line[:-1], out=new[1:])
            self.line_first = np.flatnonzero(new)
            del new
        else:
            self.line_first = np.zeros(0, dtype=np.int64)
        self.line_tokens = np.diff(self.line_first, append=self.starts.size)
        self.line_number = token_line[self.line_first]
        self.line_number += first_line

    def token(self, i: int) -> bytes:
        return self.data[self.start + self.starts[i]: self.start + self.ends[i]]


def chunks(data: bytes, start: int, first_line: int, size: int | None = None):
    """`Chunk` objects covering ``data[start:]``, each about ``size`` (default `CHUNK`) bytes
    of whole lines."""
    size = size or CHUNK
    end = len(data)
    pos, line = start, first_line
    while pos < end:
        stop = min(pos + size, end)
        if stop < end:
            m = _BREAK.search(data, stop - 1)  # cut after a line break at or beyond ``stop``
            stop = m.end() if m else end
        chunk = Chunk(data, pos, stop, line)
        yield chunk
        pos, line = stop, line + chunk.breaks


def floats(data: bytes, start: int, stop: int, count: int) -> np.ndarray | None:
    """The ``count`` numbers of ``data[start:stop]`` (whitespace-separated), or None when that is
    not exactly ``count`` plain decimals (the caller then finds the token at fault).

    numpy's text parser (correctly rounded, like float()) accepts a superset of `_NUMBER`
    (``nan``, ``inf``) and never splits one whitespace-separated token into two values without
    failing, so a full parse with the expected count means every token was one number.
    """
    if count == 0:
        return np.zeros(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # older numpy warns (and stops) where newer raises
        try:
            values = np.fromstring(data[start:stop], dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            return None
    return values if values.size == count else None


def first_bad_number(tokens) -> int | None:
    """Index of the first token that is not a plain decimal, NaN or infinity, or None."""
    for i, t in enumerate(tokens):
        if not _NUMBER.fullmatch(t) and not _NONFINITE.fullmatch(t):
            return i
    return None
