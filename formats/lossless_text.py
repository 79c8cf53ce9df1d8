"""BVH and AMC text as a lossless model: header text, integer columns, and what does not fit.

`split` turns a file's bytes into a `TextModel`; `join` (and `render_frames`, for a run of
frames) gives the same bytes back, whatever the file holds:

- **head**: the bytes before the first frame (BVH: the hierarchy through ``Frame Time``; AMC: the
  ``:FULLY-SPECIFIED`` lines), and **tail**: the bytes after the last frame, both verbatim;
- **frames**: ``T`` frames of ``C`` numbers. A frame is one line (BVH) or a frame-number line and
  one line per bone (AMC); its text is ``gap_0 num_0 gap_1 num_1 ... num_{C-1} gap_C``, where each
  gap is whatever lies between two numbers (spaces, a line end, a bone name, stray lines);
- each column's numbers follow one style (`codec.decimal`): their integer form is what the
  integer coder stores, and the text is rendered back from it;
- **exceptions**, the exact side stream: every number whose text is not its column's rendering
  (mixed precision, ``+5``, ``1.#QNAN``, 40-digit numbers) and every gap that is not its slot's
  template (odd spacing, a CR missing, a comment line between frames, no final newline) is
  stored verbatim, by its index.

Nothing is lost if the model is a poor fit: only bytes. `split` renders what it built and
compares; in the (never observed) case of a mismatch the whole file becomes head.

Tokenizing, parsing and rendering are vectorized numpy over the bytes (no Python loop per
number or per line on regular files); see benchmarks/bench_lossless.py for the speed.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..codec.decimal import FIXED, GENERAL, MAX_DIGITS, POW10, STRIP, Columns, digit_count, general_from_parts, general_parts

__all__ = ["KINDS", "TextModel", "split", "join", "render_frames", "kind_of"]

KINDS = ("text", "bvh", "amc")  # stored by index: do not renumber

# byte classes: 0 separator (whitespace, line feed), 1 digit, 2 '.', 3 sign, 4 'e'/'E', 5 other
_CLASS = np.full(256, 5, dtype=np.uint8)
_CLASS[list(b" \t\r\n\x0b\x0c")] = 0
_CLASS[list(b"0123456789")] = 1
_CLASS[ord(".")] = 2
_CLASS[list(b"+-")] = 3
_CLASS[list(b"eE")] = 4
# one weight per class so that one reduceat counts dots, signs, e's and others per field
_WEIGHT = np.array([0, 0, 1, 1 << 8, 1 << 16, 1 << 24], dtype=np.uint32)
_MAX_FIELD = 255  # longer fields are never numbers (keeps the packed counts from carrying)
_WINDOW = 32  # bytes read per number when parsing (a number has at most 18 digits)
_P10F = np.array([10.0**k for k in range(20)])
_F53 = 2**53

_MOTION = re.compile(rb"^[ \t]*MOTION[ \t\r]*$", re.M | re.I)
_FRAME_TIME = re.compile(rb"^[ \t]*Frame[ \t]+Time[^\n]*(\n|$)", re.M | re.I)
_FRAME_NUMBER = re.compile(rb"^[ \t]*[0-9]+[ \t\r]*$", re.M)


def kind_of(name: str) -> str:
    """The text model for a file name: ``bvh``, ``amc``, or ``text`` (ASF and anything else)."""
    low = name.lower()
    return "bvh" if low.endswith(".bvh") else "amc" if low.endswith(".amc") else "text"


@dataclass(eq=False)
class TextModel:
    """A file as head, frames and tail (see the module docstring). ``T`` frames of ``C`` numbers.

    main, code, fine: ``(T, C)`` int64, the integer form (`codec.decimal`). gaps: the ``C + 1``
    template gaps. tok_idx / tok_raw: exception numbers, flat index ``t * C + c`` (sorted) and
    their text. gap_idx / gap_raw: exception gaps, flat index ``t * (C + 1) + slot`` (sorted).
    """

    kind: str
    head: bytes
    tail: bytes = b""
    columns: Columns | None = None
    gaps: list = field(default_factory=list)
    main: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))
    code: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))
    fine: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))
    tok_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    tok_raw: list = field(default_factory=list)
    gap_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gap_raw: list = field(default_factory=list)

    @property
    def frames(self) -> int:
        return int(self.main.shape[0])

    @property
    def width(self) -> int:
        return int(self.main.shape[1])


# --------------------------------------------------------------------------- tokenizing


@dataclass
class _Fields:
    """Every whitespace-separated field of a byte array, and what the numeric ones say."""

    start: np.ndarray
    end: np.ndarray
    numeric: np.ndarray  # matches [+-]?(digits[.digits]|.digits)([eE][+-]?digits)?
    neg: np.ndarray
    plus: np.ndarray
    ni: np.ndarray  # integer-part digits written
    nf: np.ndarray  # fraction digits written, -1 without a '.'
    has_e: np.ndarray
    upper: np.ndarray
    esign: np.ndarray  # 0 none, 1 '+', 2 '-'
    ne: np.ndarray  # exponent digits written
    ev: np.ndarray  # exponent value
    m: np.ndarray  # the digits as an integer (0 when long)
    long: np.ndarray  # over 18 digits, or over 4 exponent digits: kept only as text


def _groups(key: np.ndarray):
    """``(order, bounds)``: indices sorted by a small non-negative int key, and the run bounds."""
    order = np.argsort(key.astype(np.int16), kind="stable")  # a radix sort
    sk = key[order]
    cuts = np.flatnonzero(sk[1:] != sk[:-1]) + 1
    return order, np.concatenate(([0], cuts, [sk.size]))


def _scan(b: np.ndarray) -> _Fields:
    cls = _CLASS[b]
    inside = (cls != 0).view(np.int8)
    edges = np.flatnonzero(np.diff(inside, prepend=np.int8(0), append=np.int8(0)))
    start, end = edges[0::2], edges[1::2]
    n = start.size
    if n == 0:
        z = np.zeros(0, np.int64)
        zb = np.zeros(0, bool)
        return _Fields(z, z, zb, zb, zb, z, z, zb, zb, z, z, z, z, zb)
    counts = np.add.reduceat(_WEIGHT[cls], start)
    dots = counts & 0xFF
    signs = (counts >> 8) & 0xFF
    es = (counts >> 16) & 0xFF
    others = counts >> 24
    length = end - start
    cand = (others == 0) & (dots <= 1) & (es <= 1) & (signs <= 2) & (length <= _MAX_FIELD)
    owner = np.cumsum(np.diff(inside, prepend=np.int8(0)) == 1, dtype=np.int32) - 1  # field of each byte

    def position(kind: int, want: np.ndarray) -> np.ndarray:
        pos = np.flatnonzero(cls == kind)
        out = np.zeros(n, np.int64)
        if pos.size:
            f = owner[pos]
            keep = want[f]
            out[f[keep]] = pos[keep]
        return out

    has_dot = cand & (dots == 1)
    has_e = cand & (es == 1)
    dot_pos = position(2, has_dot)
    e_pos = position(4, has_e) if has_e.any() else np.zeros(n, np.int64)
    s0 = cls[start] == 3
    after_e = np.minimum(e_pos + 1, b.size - 1)
    esign_present = has_e & (cls[after_e] == 3) & (after_e < end)
    mant_end = np.where(has_e, e_pos, end)
    ni = np.where(has_dot, dot_pos, mant_end) - (start + s0)
    nf = np.where(has_dot, mant_end - dot_pos - 1, -1)
    ne = np.where(has_e, end - e_pos - 1 - esign_present, 0)
    nfe = np.maximum(nf, 0)
    numeric = cand & (ni >= 0) & (ni + nfe >= 1) & (signs == s0 + esign_present.astype(np.int64))
    if has_e.any():
        numeric &= ~has_e | ((ne >= 1) & (~has_dot | (dot_pos < e_pos)))
    digits = ni + nfe
    long = numeric & ((digits > MAX_DIGITS) | (ne > 4))
    ok = numeric & ~long
    m = np.zeros(n, np.int64)
    # numbers laid out alike (sign, integer digits, decimals) read their digits from the same
    # columns of a window of bytes starting at the number
    window = np.lib.stride_tricks.sliding_window_view(np.concatenate((b, np.zeros(_WINDOW, np.uint8))), _WINDOW)
    sel = np.flatnonzero(ok)
    key = s0[sel] * 1024 + ni[sel] * 32 + nfe[sel]
    order, bounds = _groups(key)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        rows = sel[order[lo:hi]]
        r0 = rows[0]
        lead, k_int, k_frac = int(s0[r0]), int(ni[r0]), int(nfe[r0])
        k = k_int + k_frac
        cols = np.concatenate((np.arange(k_int), k_int + 1 + np.arange(k_frac))) + lead
        dig = window[start[rows]][:, cols]
        if k <= 15:  # exact in binary64, and BLAS
            m[rows] = ((dig.astype(np.float64) - 48.0) @ _P10F[k - 1 - np.arange(k)]).astype(np.int64)
        else:
            m[rows] = (dig.astype(np.int64) - 48) @ POW10[k - 1 - np.arange(k)]
    ev = np.zeros(n, np.int64)
    eneg = np.zeros(n, bool)
    if has_e.any():
        for k in np.unique(ne[ok & has_e]):
            sel = np.flatnonzero(ok & has_e & (ne == k))
            j = np.arange(k)
            pos = (e_pos[sel] + 1 + esign_present[sel])[:, None] + j
            ev[sel] = (b[pos].astype(np.int64) - 48) @ POW10[k - 1 - j]
        eneg = esign_present & (b[after_e] == ord("-"))
        ev = np.where(eneg, -ev, ev)
    first = b[start]
    return _Fields(
        start=start,
        end=end,
        numeric=numeric,
        neg=numeric & s0 & (first == ord("-")),
        plus=numeric & s0 & (first == ord("+")),
        ni=ni,
        nf=nf,
        has_e=numeric & has_e,
        upper=has_e & (b[e_pos] == ord("E")),
        esign=np.where(esign_present, np.where(eneg, 2, 1), 0),
        ne=ne,
        ev=ev,
        m=m,
        long=long,
    )


def _name_hash(b: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """A 64-bit key of each field: its first 8 bytes and its length (tells bone names apart)."""
    j = np.arange(8)
    pos = start[:, None] + j
    v = np.where(pos < end[:, None], b[np.minimum(pos, b.size - 1)], 0).astype(np.uint64)
    packed = np.ascontiguousarray(v.astype(np.uint8)).view("<u8").reshape(-1)
    return packed ^ ((end - start).astype(np.uint64) << np.uint64(56))


# --------------------------------------------------------------------------- frame structure


def _frame_lines(kind: str, data: bytes, f: _Fields, b: np.ndarray, line_start: np.ndarray, line_of: np.ndarray):
    """``(T, R)`` line indices of each frame's rows (lines holding numbers), or None."""
    nlines = line_start.size
    nnum = np.bincount(line_of[f.numeric], minlength=nlines)
    non = ~f.numeric
    nnon = np.bincount(line_of[non], minlength=nlines)
    name = np.zeros(nlines, np.uint64)
    idx = np.flatnonzero(non)
    if idx.size:
        lines = line_of[idx]
        firsts = idx[np.r_[True, lines[1:] != lines[:-1]]]
        name[line_of[firsts]] = _name_hash(b, f.start[firsts], f.end[firsts])
    rows = np.flatnonzero(nnum > 0)
    if rows.size == 0:
        return None
    if kind == "bvh":
        plain = rows[nnon[rows] == 0]
        if plain.size == 0:
            return None
        width = np.bincount(nnum[plain]).argmax()
        frames = plain[nnum[plain] == width]
        return frames.reshape(-1, 1)
    # AMC: a frame is a line holding one unsigned integer, then the lines until the next one
    first = rows[0]
    key = (nnum[first], nnon[first], name[first])
    same = rows[(nnum[rows] == key[0]) & (nnon[rows] == key[1]) & (name[rows] == key[2])]
    if same.size > 1:
        period = int(np.searchsorted(rows, same[1]))
    else:
        period = rows.size
    rk = (nnum[rows[:period]], nnon[rows[:period]], name[rows[:period]])
    whole = rows.size // period
    grid = rows[: whole * period].reshape(whole, period)
    match = (nnum[grid] == rk[0]) & (nnon[grid] == rk[1]) & (name[grid] == rk[2])
    good = match.all(axis=1)
    if good.all():
        return grid
    return _frames_slow(rows, (nnum[rows], nnon[rows], name[rows]), rk, period)


def _frames_slow(rows, keys, rk, period):
    """Frames by walking the row lines: a line that is not the next row expected is stray; a
    frame-start line in the middle of a frame abandons the incomplete frame."""
    k0, k1, k2 = (k.tolist() for k in keys)
    r0, r1, r2 = (k.tolist() for k in rk)
    frames, cur = [], []
    for i, line in enumerate(rows.tolist()):
        r = len(cur)
        key = (k0[i], k1[i], k2[i])
        if key == (r0[r], r1[r], r2[r]):
            cur.append(line)
        elif key == (r0[0], r1[0], r2[0]):
            cur = [line]
        else:
            continue
        if len(cur) == period:
            frames.append(cur)
            cur = []
    if not frames:
        return None
    return np.array(frames, dtype=np.int64)


# --------------------------------------------------------------------------- number styles


def _trailing_zeros(a: np.ndarray, limit) -> np.ndarray:
    """Trailing decimal zeros of ``a`` (``limit`` for 0), at most ``limit`` (per value)."""
    tz = np.zeros(a.shape, np.int64)
    limit = np.broadcast_to(limit, a.shape)
    top = int(limit.max()) if limit.size else 0
    for k in range(1, top + 1):
        p = POW10[k]
        more = (tz == k - 1) & (a // p * p == a) & (k <= limit)  # int64 // scalar is fast; % is not
        if not more.any():
            break
        tz += more
    return tz


@dataclass
class _Display:
    """How numbers are written (flat arrays): sign, the digits ``a`` zero-padded to ``intd + nf``
    digits with a '.' before the last ``nf``, and an exponent ``e10`` where ``has_e``."""

    neg: np.ndarray
    a: np.ndarray
    nf: np.ndarray
    intd: np.ndarray
    has_e: np.ndarray | None = None  # None: no exponents at all
    e10: np.ndarray | None = None
    ew: np.ndarray | None = None
    upper: np.ndarray | None = None

    def length(self) -> np.ndarray:
        n = self.neg + self.intd + self.nf + (self.nf > 0)
        return n if self.has_e is None else n + np.where(self.has_e, 2 + self.ew, 0)


def _shift_down(a: np.ndarray, k) -> np.ndarray:
    """``a // 10^k`` for int64 ``a >= 0`` and ``0 <= k <= 18`` (per value): in binary64 when
    ``a < 2^53``, where the quotient's floor is exact and much faster than int64 division."""
    k = np.clip(k, 0, MAX_DIGITS)
    if a.size == 0 or int(a.max()) < _F53:
        return np.floor(a / _P10F[k]).astype(np.int64)
    return a // POW10[k]


def _int_digits(a: np.ndarray, nf: np.ndarray, lead: np.ndarray) -> np.ndarray:
    ip = _shift_down(a, nf)
    return np.where(ip > 0, digit_count(ip), np.where(nf > 0, lead, 1))


def _display(main, code, fine, cols: Columns) -> _Display:
    """How ``(L, k)`` numbers of ``k`` columns that share one style are written (flat)."""
    style = int(cols.style[0])
    d = cols.digits[None, :]
    lead = cols.lead[None, :]
    if style != GENERAL:
        a = np.abs(main)
        drop = d - cols.least[None, :]
        if (drop > 0).any():
            tz = _trailing_zeros(a, drop)
            a = _shift_down(a, tz)
            nf = np.broadcast_to(d, a.shape) - tz
        else:
            nf = np.broadcast_to(d, a.shape)
        neg = (main < 0) | ((main == 0) & (code & 1).astype(bool))
        return _Display(neg.reshape(-1).astype(np.int64), a.reshape(-1), nf.reshape(-1), _int_digits(a, nf, lead).reshape(-1))
    neg, mant, dec = general_from_parts(main, code, fine, d, cols.scale[None, :])
    e10 = d - 1 - dec
    zero = mant == 0
    tz = _trailing_zeros(mant, np.where(zero, 0, d - 1))
    expo = ~zero & ((e10 < -4) | (e10 >= d))
    cut = np.where(expo, tz, np.minimum(tz, np.maximum(dec, 0)))
    a = _shift_down(mant, cut)
    nf = np.where(zero, 0, np.where(expo, d - 1 - tz, np.maximum(dec - cut, 0)))
    intd = np.where(expo, 1, _int_digits(a, nf, lead))
    disp = _Display(neg.reshape(-1).astype(np.int64), a.reshape(-1), nf.reshape(-1), intd.reshape(-1))
    if expo.any():
        e10 = np.where(expo, e10, 0)
        disp.has_e = expo.reshape(-1)
        disp.e10 = e10.reshape(-1)
        disp.ew = np.maximum(np.broadcast_to(cols.expw[None, :], e10.shape), digit_count(np.abs(e10))).reshape(-1)
        disp.upper = np.broadcast_to(cols.upper[None, :], e10.shape).reshape(-1).astype(bool)
    return disp


def _write_numbers(out: np.ndarray, at: np.ndarray, disp: _Display, sel: np.ndarray | None = None) -> None:
    """Write numbers (those ``sel`` of ``disp``, all when None) at offsets ``at`` (one per number)."""
    neg, a, nf, intd = disp.neg, disp.a, disp.nf, disp.intd
    if sel is not None:
        neg, a, nf, intd = neg[sel], a[sel], nf[sel], intd[sel]
    out[at[neg == 1]] = ord("-")
    body = at + neg
    ndig = intd + nf
    out[(body + intd)[nf > 0]] = ord(".")
    # numbers with the same digit count and decimals share one position pattern
    key = (ndig * 32 + nf).astype(np.int16)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    cuts = np.flatnonzero(np.diff(sk)) + 1
    bounds = np.concatenate(([0], cuts, [sk.size]))
    big = bool((a >= _F53).any())
    af = a.astype(np.float64)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        rows = order[lo:hi]
        k = int(ndig[rows[0]])
        f = int(nf[rows[0]])
        j = np.arange(k)
        place = k - 1 - j
        if big:
            q = a[rows, None] // POW10[place]
            digit = q - q // 10 * 10
        else:
            q = np.floor(af[rows, None] / _P10F[place])
            digit = q - 10.0 * np.floor(q / 10.0)
        out[body[rows, None] + (j + (j >= k - f) * (f > 0))] = digit.astype(np.uint8) + 48
    if disp.has_e is None:
        return
    has_e = disp.has_e if sel is None else disp.has_e[sel]
    rows = np.flatnonzero(has_e)
    if rows.size == 0:
        return
    pick = rows if sel is None else sel[rows]
    e10, ew, upper = disp.e10[pick], disp.ew[pick], disp.upper[pick]
    ep = (body + ndig + (nf > 0))[rows]
    out[ep] = np.where(upper, ord("E"), ord("e"))
    out[ep + 1] = np.where(e10 < 0, ord("-"), ord("+"))
    ea = np.abs(e10)
    for k in np.unique(ew):
        r = np.flatnonzero(ew == k)
        j = np.arange(k)
        q = ea[r, None] // POW10[k - 1 - j]
        out[ep[r, None] + 2 + j] = (q - q // 10 * 10).astype(np.uint8) + 48


def _copy_segments(out: np.ndarray, dst: np.ndarray, pool: np.ndarray, src: np.ndarray, length: np.ndarray) -> None:
    total = int(length.sum())
    if total == 0:
        return
    inner = np.arange(total) - np.repeat(np.cumsum(length) - length, length)
    out[np.repeat(dst, length) + inner] = pool[np.repeat(src, length) + inner]


def _pool(parts: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lengths = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts))
    starts = np.cumsum(lengths) - lengths
    return np.frombuffer(b"".join(parts), dtype=np.uint8), starts, lengths


def _style_groups(cols: Columns):
    """Column index arrays, one per style present, with that style's `Columns`."""
    out = []
    for style in np.unique(cols.style):
        cs = np.flatnonzero(cols.style == style)
        out.append((cs, Columns(**{k: getattr(cols, k)[cs] for k in Columns.FIELDS})))
    return out


def render_frames(main, code, fine, cols: Columns, gaps: list, tok_idx, tok_raw, gap_idx, gap_raw) -> bytes:
    """The text of ``L`` frames: ``main``, ``code``, ``fine`` ``(L, C)``; exceptions indexed
    within these frames (``t * C + c``, ``t * (C + 1) + slot``)."""
    L, C = main.shape
    if L == 0:
        return b""
    out = _render_cells(main, code, fine, cols, gaps, tok_idx, tok_raw, gap_idx, gap_raw)
    if out is None:
        out = _render_scatter(main, code, fine, cols, gaps, tok_idx, tok_raw, gap_idx, gap_raw)
    return out


def _number_parts(main, code, fine, cols: Columns):
    """Per number ``(L, C)``: sign, integer part, the ``digits`` decimals after the point (not yet
    stripped), the fewest decimals kept, and the exponent; None past binary64's exact range."""
    L, C = main.shape
    neg = np.empty((L, C), bool)
    ip = np.empty((L, C), np.float64)
    fr = np.empty((L, C), np.float64)
    digits = np.empty((L, C), np.int64)
    least = np.empty((L, C), np.int64)
    expo = np.zeros((L, C), bool)
    e10 = np.zeros((L, C), np.int64)
    for cs, sub in _style_groups(cols):
        d = sub.digits[None, :]
        if int(sub.style[0]) != GENERAL:
            a = np.abs(main[:, cs])
            n = np.broadcast_to(d, a.shape)
            keep = np.broadcast_to(np.where(sub.style == STRIP, sub.least, sub.digits)[None, :], a.shape)
            neg[:, cs] = (main[:, cs] < 0) | ((main[:, cs] == 0) & (code[:, cs] & 1).astype(bool))
        else:
            g, a, dec = general_from_parts(main[:, cs], code[:, cs], fine[:, cs], d, sub.scale[None, :])
            e = d - 1 - dec
            ex = (a != 0) & ((e < -4) | (e >= d))
            n = np.where(ex, d - 1, np.where(a == 0, 0, np.maximum(dec, 0)))
            keep = np.zeros(a.shape, np.int64)
            neg[:, cs] = g
            expo[:, cs] = ex
            e10[:, cs] = np.where(ex, e, 0)
        if a.size and int(a.max()) >= _F53:
            return None
        af = a.astype(np.float64)
        p = _P10F[np.clip(n, 0, MAX_DIGITS)]
        whole = np.floor(af / p)
        ip[:, cs] = whole
        fr[:, cs] = af - whole * p
        digits[:, cs] = n
        least[:, cs] = keep
    return neg, ip, fr, digits, least, expo, e10


def _render_cells(main, code, fine, cols: Columns, gaps: list, tok_idx, tok_raw, gap_idx, gap_raw) -> bytes | None:
    """`render_frames` through a ``(L * C, W)`` grid of byte cells, one row per number and the
    gap after it, NUL where a row is shorter; the NULs then go. Every step is a whole-array
    operation with a constant digit place per cell column. None when the fast path does not
    apply (a NUL in a template gap, more than 15 decimals, digits beyond 2^53)."""
    L, C = main.shape
    if any(b"\0" in g for g in gaps):
        return None
    parts = _number_parts(main, code, fine, cols)
    if parts is None:
        return None
    neg, ip, fr, digits, least, expo, e10 = (x.reshape(-1) for x in parts)
    N = L * C
    wf = int(digits.max()) if N else 0
    if wf > 15:
        return None
    lead = np.broadcast_to(cols.lead[None, :], (L, C)).reshape(-1)
    # decimals: left-aligned in wf cells, trailing zeros dropped down to `least`; digits come
    # right to left by integer division by 10 (libdivide: faster than binary64 division)
    small = np.int32 if wf <= 9 else np.int64
    q = (fr * _P10F[wf - digits]).astype(small) if wf else fr.astype(small)
    fd = np.empty((wf, N), np.uint8)  # built column by column (contiguous), transposed at the end
    tz = np.zeros(N, small)
    for j in range(wf - 1, -1, -1):
        nq = q // 10
        d = q - nq * 10
        fd[j] = d
        tz += (tz == wf - 1 - j) & (d == 0)
        q = nq
    nf = np.minimum(np.maximum(wf - tz, least), digits)
    ipi = ip.astype(np.int64)
    intd = np.where(ipi > 0, digit_count(ipi), np.where(nf > 0, lead, 1))
    intd = np.where(expo, 1, intd)
    wi = int((intd + neg).max())
    has_e = bool(expo.any())
    if has_e:
        ew = np.maximum(np.broadcast_to(cols.expw[None, :], (L, C)).reshape(-1), digit_count(np.abs(e10)))
        we = 2 + int(ew.max())
    else:
        we = 0
    gap_rows, wg, prefix = _gap_cells(gaps, L, C)
    W = wi + 1 + wf + we + wg
    grid = np.zeros((W, N), np.uint8)
    # integer part, right-aligned before the point, and the sign
    q = ipi.astype(np.int32) if wi <= 9 else ipi
    sign = np.where(neg, 45, 0).astype(np.uint8)
    for k in range(wi):
        nxt = q // 10
        digit = (q - nxt * 10).astype(np.uint8) + 48
        grid[wi - 1 - k] = np.where(k < intd, digit, np.where(k == intd, sign, 0))
        q = nxt
    grid[wi] = np.where(nf > 0, 46, 0)
    if wf:
        grid[wi + 1 : wi + 1 + wf] = np.where(np.arange(wf)[:, None] < nf[None, :], fd + 48, 0)
    if has_e:
        at = wi + 1 + wf
        upper = np.broadcast_to(cols.upper[None, :], (L, C)).reshape(-1).astype(bool)
        grid[at] = np.where(expo, np.where(upper, 69, 101), 0)
        grid[at + 1] = np.where(expo, np.where(e10 < 0, 45, 43), 0)
        ea = np.abs(e10)
        for j in range(we - 2):
            place = ew - 1 - j
            digit = (ea // POW10[np.clip(place, 0, MAX_DIGITS)]) % 10 + 48
            grid[at + 2 + j] = np.where(expo & (place >= 0), digit, 0)
    cells = np.empty((N, W), np.uint8)
    cells[:, : W - wg] = grid[: W - wg].T
    if wg:
        cells[:, W - wg :] = gap_rows
    tok_idx = np.asarray(tok_idx, dtype=np.int64)
    gap_idx = np.asarray(gap_idx, dtype=np.int64)
    if tok_idx.size == 0 and gap_idx.size == 0:
        flat = cells.reshape(-1)
        return prefix + flat[flat != 0].tobytes()
    return _splice(cells, W - wg, gaps, L, C, prefix, tok_idx, tok_raw, gap_idx, gap_raw)


def _gap_cells(gaps: list, L: int, C: int):
    """The gap cells of every row, their width, and the text before the first number: a frame's
    lead gap (slot 0) is written after the previous frame's last gap."""
    lead = gaps[0]
    after = [gaps[c + 1] + (lead if c == C - 1 else b"") for c in range(C)]
    wg = max(map(len, after)) if after else 0
    table = np.zeros((C, wg), np.uint8)
    for c, g in enumerate(after):
        table[c, : len(g)] = np.frombuffer(g, np.uint8)
    rows = np.tile(table, (L, 1))
    if lead:  # the last frame's last gap has no next frame's lead after it
        rows[-1] = 0
        rows[-1, : len(gaps[C])] = np.frombuffer(gaps[C], np.uint8)
    return rows, wg, lead


def _splice(cells, gap_at, gaps, L, C, prefix, tok_idx, tok_raw, gap_idx, gap_raw) -> bytes:
    """Compact the cells with the exceptions written in: a number's row part blanked and its text
    inserted; a gap's likewise (a lead gap lives in the previous row's gap cells)."""
    N, W = cells.shape
    raw_gap = dict(zip(gap_idx.tolist(), gap_raw))
    inserts = []  # (row, after the number?, bytes)
    cells[tok_idx, :gap_at] = 0
    for k, raw in zip(tok_idx.tolist(), tok_raw):
        inserts.append((k, 0, raw))
    rows = set()
    for g in raw_gap:
        t, slot = divmod(g, C + 1)
        if slot == 0 and t == 0:
            prefix = raw_gap[g]
            continue
        rows.add(t * C + slot - 1 if slot else t * C - 1)
    lead = gaps[0]
    for r in sorted(rows):
        t, c = divmod(r, C)
        text = raw_gap.get(t * (C + 1) + c + 1, gaps[c + 1])
        if c == C - 1 and t + 1 < L and (lead or (t + 1) * (C + 1) in raw_gap):
            text = text + raw_gap.get((t + 1) * (C + 1), lead)
        cells[r, gap_at:] = 0
        inserts.append((r, 1, text))
    filled = cells != 0
    row_len = filled.sum(axis=1)
    start = np.cumsum(row_len) - row_len
    inserts.sort(key=lambda x: (x[0], x[1]))
    pos = []
    for r, part, text in inserts:
        at = int(start[r]) + (int(filled[r, :gap_at].sum()) if part else 0)
        pos.append(np.full(len(text), at, np.int64))
    flat = cells.reshape(-1)
    body = flat[filled.reshape(-1)]
    if inserts:
        body = np.insert(body, np.concatenate(pos), np.frombuffer(b"".join(t for _, _, t in inserts), np.uint8))
    return prefix + body.tobytes()


def _render_scatter(main, code, fine, cols: Columns, gaps: list, tok_idx, tok_raw, gap_idx, gap_raw) -> bytes:
    """`render_frames` number by number at computed offsets: any input (NUL bytes in gaps,
    digits beyond 2^53); the slower path."""
    L, C = main.shape
    if L == 0:
        return b""
    tok_idx = np.asarray(tok_idx, dtype=np.int64)
    gap_idx = np.asarray(gap_idx, dtype=np.int64)
    groups = []
    tok_len = np.empty((L, C), np.int64)
    for cs, sub in _style_groups(cols):
        disp = _display(main[:, cs], code[:, cs], fine[:, cs], sub)
        tok_len[:, cs] = disp.length().reshape(L, cs.size)
        groups.append((cs, disp))
    tok_len = tok_len.reshape(-1)
    epool, estart, elen = _pool(list(tok_raw))
    gpool, gstart, glen = _pool(list(gap_raw))
    tlen = np.fromiter(map(len, gaps), dtype=np.int64, count=len(gaps))
    tok_len[tok_idx] = elen
    gap_len = np.tile(tlen, L)
    gap_len[gap_idx] = glen
    pieces = np.empty((L, 2 * C + 1), dtype=np.int64)
    pieces[:, 0::2] = gap_len.reshape(L, C + 1)
    pieces[:, 1::2] = tok_len.reshape(L, C)
    flat = pieces.reshape(-1)
    offsets = np.cumsum(flat) - flat
    total = int(offsets[-1] + flat[-1])
    spare = int(tlen.max()) if tlen.size else 0
    out = np.empty(total + spare, dtype=np.uint8)  # exception gaps' template writes land past the end
    offsets = offsets.reshape(L, 2 * C + 1)
    gap_at = offsets[:, 0::2].copy()
    gap_at.reshape(-1)[gap_idx] = total
    for text, slots in _gap_classes(gaps):
        if text:
            pos = gap_at[:, slots].reshape(-1)
            out[pos[:, None] + np.arange(len(text))] = np.frombuffer(text, dtype=np.uint8)
    _copy_segments(out, offsets[:, 0::2].reshape(-1)[gap_idx], gpool, gstart, glen)
    tok_at = offsets[:, 1::2]
    plain = np.ones((L, C), bool)
    plain.reshape(-1)[tok_idx] = False
    for cs, disp in groups:
        keep = plain[:, cs].reshape(-1)
        at = tok_at[:, cs].reshape(-1)
        if keep.all():
            _write_numbers(out, at, disp)
        else:
            sel = np.flatnonzero(keep)
            _write_numbers(out, at[sel], disp, sel)
    _copy_segments(out, tok_at.reshape(-1)[tok_idx], epool, estart, elen)
    return out[:total].tobytes()


def _gap_classes(gaps: list):
    """The distinct template gaps, each with the slots that use it."""
    where: dict[bytes, list[int]] = {}
    for i, g in enumerate(gaps):
        where.setdefault(g, []).append(i)
    return [(g, np.array(s)) for g, s in where.items()]


def join(model: TextModel) -> bytes:
    """The file's bytes, exactly."""
    if model.columns is None or model.frames == 0:
        return model.head + model.tail
    body = render_frames(
        model.main, model.code, model.fine, model.columns, model.gaps, model.tok_idx, model.tok_raw, model.gap_idx, model.gap_raw
    )
    return model.head + body + model.tail


# --------------------------------------------------------------------------- the encoder


def _choose_styles(tok: dict, T: int, C: int):
    """Per column: the style that writes most of its numbers, the integer form, and ``fit``
    ``(T, C)``: whether each number is its column's rendering (the rest become exceptions)."""
    numeric = tok["numeric"] & ~tok["long"]
    neg, plus, ni, nf, has_e, m = (tok[k] for k in ("neg", "plus", "ni", "nf", "has_e", "m"))
    nfe = np.maximum(nf, 0)
    ok = numeric & ~plus
    big = np.iinfo(np.int64).max
    lead = np.where((numeric & (ni == 0)).any(axis=0), 0, 1)
    ip = _shift_down(m, nfe)
    nd_ip = digit_count(ip)
    int_ok = ni == np.where(ip > 0, nd_ip, np.where(nfe > 0, lead[None, :], 1))
    # FIXED / STRIP: d decimals at most, ``least`` at least, trailing zeros dropped down to it
    plain = ok & ~has_e & (nf != 0)  # "5." (a dot and no digits) is never canonical
    d = np.maximum(np.where(plain, nfe, -1).max(axis=0), 0)
    least = np.minimum(np.where(plain, nfe, big).min(axis=0), d)
    base = plain & int_ok & (nd_ip + d[None, :] <= MAX_DIGITS)
    fixed_fit = base & (nfe == d[None, :])
    style = np.full(C, FIXED)
    fit = fixed_fit
    main = np.where(neg, -m, m) * POW10[np.clip(d[None, :] - nfe, 0, MAX_DIGITS)]
    code = (neg & (m == 0)).astype(np.int64)
    fine = np.zeros((T, C), np.int64)
    prec = np.zeros(C, np.int64)
    scale = d.copy()
    expw = np.zeros(C, np.int64)
    upper = np.zeros(C, np.int64)
    rest = np.flatnonzero(~fixed_fit.all(axis=0))  # only these columns can gain from another style
    if rest.size:
        sub = {k: v[:, rest] for k, v in tok.items() if isinstance(v, np.ndarray) and v.ndim == 2}
        strip_fit = (base & ((nfe == least[None, :]) | (m // 10 * 10 != m)))[:, rest]
        g = _general_style(sub, ok[:, rest], int_ok[:, rest])
        counts = np.stack([fixed_fit[:, rest].sum(axis=0), strip_fit.sum(axis=0), g["fit"].sum(axis=0)])
        # most numbers written exactly; among equals the coarsest integers (GENERAL's scale is
        # that of the column's largest value, not of its smallest), then the simpler style
        coarse = np.stack([d[rest], d[rest], g["scale"]])
        choice = (counts * 64 - np.clip(coarse, -31, 31)).argmax(axis=0)
        style[rest] = choice
        fit = fit.copy()
        fit[:, rest] = np.choose(choice[None, :], [fixed_fit[:, rest], strip_fit, g["fit"]])
        gen = choice == GENERAL
        gc = rest[gen]
        main[:, gc] = g["main"][:, gen]
        code[:, gc] = g["code"][:, gen]
        fine[:, gc] = g["fine"][:, gen]
        prec[gc], scale[gc], expw[gc], upper[gc] = g["prec"][gen], g["scale"][gen], g["expw"][gen], g["upper"][gen]
    cols = Columns.of(
        style=style,
        digits=np.where(style == GENERAL, prec, d),
        least=np.where(style == STRIP, least, np.where(style == FIXED, d, 0)),
        scale=scale,
        lead=lead,
        expw=expw,
        upper=upper,
    )
    main, code, fine = _carry(fit, main, code, fine)
    return cols, main, code, fine, fit


def _general_style(tok: dict, ok: np.ndarray, int_ok: np.ndarray) -> dict:
    """The %.Pg style of each column, and which numbers it writes exactly as their text."""
    big = np.iinfo(np.int64).max
    neg, ni, nf, has_e, m, ev = (tok[k] for k in ("neg", "ni", "nf", "has_e", "m", "ev"))
    nfe = np.maximum(nf, 0)
    nd = digit_count(m)
    nonzero = m > 0
    sd = nd - _trailing_zeros(np.where(nonzero, m, 1), np.where(nonzero, nd - 1, 0))
    e10 = nd - 1 - (nfe - ev)
    nonexp_int = np.where(ok & nonzero & ~has_e & (e10 >= 0), e10 + 1, 1)
    prec = np.clip(np.maximum(np.where(ok, sd, 1).max(axis=0), nonexp_int.max(axis=0)), 1, 17)
    P = prec[None, :]
    eneed = np.where(ok & has_e, tok["ne"], big).min(axis=0)
    expw = np.where(eneed == big, 2, np.clip(eneed, 1, 4))
    upper = (ok & has_e & tok["upper"]).any(axis=0).astype(np.int64)
    expo = (e10 < -4) | (e10 >= P)
    exp_fit = (
        has_e
        & expo
        & (ni == 1)
        & (ni + nfe == nd)
        & (nfe == sd - 1)
        & (tok["esign"] == np.where(ev < 0, 2, 1))
        & (tok["ne"] == np.maximum(expw[None, :], digit_count(np.abs(ev))))
        & (tok["upper"] == upper[None, :].astype(bool))
    )
    plain_fit = ~has_e & ~expo & (nfe == np.maximum(sd - 1 - e10, 0)) & int_ok
    fit = ok & (nd <= MAX_DIGITS) & (sd <= P) & (nf != 0) & np.where(nonzero, exp_fit | plain_fit, (ni == 1) & (nf == -1) & ~has_e)
    mant = np.where(nonzero, m * POW10[np.clip(P - nd, 0, MAX_DIGITS)], 0)
    dec = np.where(nonzero, nfe - ev + (P - nd), 0)
    scale = np.where(fit & nonzero, dec, big).min(axis=0)
    scale = np.where(scale == big, 0, scale)
    main, code, fine, rep_ok = general_parts(neg, mant, dec, P, scale[None, :])
    return {"fit": fit & rep_ok, "main": main, "code": code, "fine": fine, "prec": prec, "scale": scale, "expw": expw, "upper": upper}


def _carry(fit, main, code, fine):
    """Numbers that do not fit take their column's previous integer (keeps prediction smooth);
    a carried GENERAL value has zeros in its fine digits."""
    if fit.all():
        return main, code, fine
    T = fit.shape[0]
    last = np.maximum.accumulate(np.where(fit, np.arange(T)[:, None], -1), axis=0)
    carried = np.take_along_axis(main, np.maximum(last, 0), axis=0)
    main = np.where(fit, main, np.where(last >= 0, carried, 0))
    return main, np.where(fit, code, 0), np.where(fit, fine, 0)


def _token_mismatch(model: "TextModel", b: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """``(T, C)`` True where a number's rendering differs from its text (the slow path)."""
    T, C = model.main.shape
    bad = np.zeros((T, C), bool)
    for cs, sub in _style_groups(model.columns):
        disp = _display(model.main[:, cs], model.code[:, cs], model.fine[:, cs], sub)
        length = disp.length()
        src = starts[:, cs].reshape(-1)
        same = length == (ends[:, cs].reshape(-1) - src)
        sel = np.flatnonzero(same)
        ln = length[sel]
        at = np.cumsum(ln) - ln
        out = np.zeros(int(ln.sum()), np.uint8)
        _write_numbers(out, at, disp, sel)
        inner = np.arange(out.size) - np.repeat(at, ln)
        diff = out != b[np.repeat(src[sel], ln) + inner]
        wrong = np.zeros(sel.size, bool)
        nonempty = ln > 0
        if out.size:
            wrong[nonempty] = np.add.reduceat(diff.astype(np.int32), at[nonempty]) > 0
        same[sel[wrong]] = False
        bad[:, cs] = ~same.reshape(T, cs.size)
    return bad


def split(data: bytes, kind: str, verify: bool = True) -> TextModel:
    """The model of ``data`` read as ``kind`` (one of `KINDS`); `join` gives ``data`` back.

    ``verify``: render the model and compare (a number the style rules admit but the renderer
    writes otherwise becomes an exception; anything else wrong keeps the whole file as head).
    Callers that check the decoded bytes themselves pass False and split again on a mismatch.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown text kind {kind!r}")
    model = _split(data, kind, verify) if kind != "text" else None
    return model if model is not None else TextModel(kind, head=bytes(data))


def _body_start(data: bytes, kind: str) -> int | None:
    if kind == "bvh":
        m = _MOTION.search(data)
        if m is None:
            return None
        t = _FRAME_TIME.search(data, m.end())
        return None if t is None else t.end()
    m = _FRAME_NUMBER.search(data)
    return None if m is None else m.start()


def _split(data: bytes, kind: str, verify: bool = True) -> TextModel | None:
    s0 = _body_start(data, kind)
    if s0 is None or s0 >= len(data):
        return None
    b = np.frombuffer(data, dtype=np.uint8)[s0:]
    f = _scan(b)
    if not f.numeric.any():
        return None
    nl = np.flatnonzero(b == 10)
    line_start = np.concatenate(([0], nl + 1))
    line_of = np.searchsorted(nl, f.start)
    frames = _frame_lines(kind, data, f, b, line_start, line_of)
    if frames is None:
        return None
    T = frames.shape[0]
    in_frame = np.zeros(line_start.size, bool)
    in_frame[frames.reshape(-1)] = True
    sel = np.flatnonzero(f.numeric & in_frame[line_of])
    C = sel.size // T
    if C == 0 or C * T != sel.size:
        return None
    starts = f.start[sel].reshape(T, C)
    ends = f.end[sel].reshape(T, C)
    last_line = frames[-1, -1]
    body_end = int(nl[last_line] + 1) if last_line < nl.size else b.size
    frame_start = line_start[frames[:, 0]]
    tok = {
        "numeric": f.numeric[sel].reshape(T, C),
        "long": f.long[sel].reshape(T, C),
        "len": ends - starts,
        "start": starts,
        "bytes": b,
    }
    for name in ("neg", "plus", "ni", "nf", "has_e", "upper", "esign", "ne", "ev", "m"):
        tok[name] = getattr(f, name)[sel].reshape(T, C)
    cols, main, code, fine, fit = _choose_styles(tok, T, C)
    bad = np.flatnonzero(~fit.reshape(-1))
    tok_raw = [data[s0 + int(s) : s0 + int(e)] for s, e in zip(starts.reshape(-1)[bad], ends.reshape(-1)[bad])]
    # gaps: lead gap of each frame, then the text after each number up to the next one
    gstart = np.empty((T, C + 1), np.int64)
    gend = np.empty((T, C + 1), np.int64)
    gstart[:, 0] = frame_start
    gend[:, 0] = starts[:, 0]
    gstart[:, 1:] = ends
    gend[:, 1:C] = starts[:, 1:]
    gend[:-1, C] = frame_start[1:]
    gend[-1, C] = body_end
    template = _gap_template(data, s0, gstart, gend)
    gap_bad = _gap_exceptions(b, gstart, gend, template)
    gap_raw = [data[s0 + int(s) : s0 + int(e)] for s, e in zip(gstart.reshape(-1)[gap_bad], gend.reshape(-1)[gap_bad])]
    model = TextModel(
        kind=kind,
        head=data[: s0 + int(frame_start[0])],
        tail=data[s0 + body_end :],
        columns=cols,
        gaps=template,
        main=main,
        code=code,
        fine=fine,
        tok_idx=bad.astype(np.int64),
        tok_raw=tok_raw,
        gap_idx=gap_bad.astype(np.int64),
        gap_raw=gap_raw,
    )
    if not verify or join(model) == data:
        return model
    # a number the style rules let through but the renderer writes otherwise: an exception
    wrong = _token_mismatch(model, b, starts, ends) & fit
    if not wrong.any():
        return None
    fit &= ~wrong
    model.main, model.code, model.fine = _carry(fit, main, code, fine)
    bad = np.flatnonzero(~fit.reshape(-1))
    model.tok_idx = bad.astype(np.int64)
    model.tok_raw = [data[s0 + int(s) : s0 + int(e)] for s, e in zip(starts.reshape(-1)[bad], ends.reshape(-1)[bad])]
    return model if join(model) == data else None


def _gap_template(data: bytes, s0: int, gstart: np.ndarray, gend: np.ndarray) -> list:
    """Each slot's usual gap: the first frame's where most frames have its length, else the
    most common among 16 frames spread over the clip."""
    T = gstart.shape[0]
    length = gend - gstart
    usual = (length == length[0]).mean(axis=0) > 0.5
    sample = np.unique(np.linspace(0, T - 1, min(T, 16)).astype(np.int64))
    out = []
    for slot in range(gstart.shape[1]):
        if usual[slot]:
            out.append(data[s0 + int(gstart[0, slot]) : s0 + int(gend[0, slot])])
            continue
        seen = Counter(data[s0 + int(s) : s0 + int(e)] for s, e in zip(gstart[sample, slot], gend[sample, slot]))
        out.append(seen.most_common(1)[0][0])
    return out


def _gap_exceptions(b: np.ndarray, gstart: np.ndarray, gend: np.ndarray, template: list) -> np.ndarray:
    """Flat indices of the gaps that differ from their slot's template."""
    T, S = gstart.shape
    tpool, tst, tln = _pool(template)
    length = (gend - gstart).reshape(-1)
    slot = np.tile(np.arange(S), T)
    same = length == tln[slot]
    idx = np.flatnonzero(same & (length > 0))
    if idx.size:
        ln = length[idx]
        total = int(ln.sum())
        at = np.cumsum(ln) - ln
        inner = np.arange(total) - np.repeat(at, ln)
        diff = b[np.repeat(gstart.reshape(-1)[idx], ln) + inner] != tpool[np.repeat(tst[slot[idx]], ln) + inner]
        bad = np.add.reduceat(diff.astype(np.int32), at) > 0
        same[idx[bad]] = False
    return np.flatnonzero(~same)


# --------------------------------------------------------------------------- chunks


def chunk_of(model: TextModel, first: int, stop: int):
    """Frames ``first`` to ``stop - 1`` of the model as a `codec.lossless.Chunk`."""
    from ..codec.lossless import Chunk

    C = model.width
    a, b = np.searchsorted(model.tok_idx, [first * C, stop * C])
    g0, g1 = np.searchsorted(model.gap_idx, [first * (C + 1), stop * (C + 1)])
    return Chunk(
        model.main[first:stop],
        model.code[first:stop],
        model.fine[first:stop],
        model.tok_idx[a:b] - first * C,
        model.tok_raw[a:b],
        model.gap_idx[g0:g1] - first * (C + 1),
        model.gap_raw[g0:g1],
    )


def render_chunk(chunk, model: TextModel) -> bytes:
    """The text of a decoded chunk, with the clip's columns and template gaps from ``model``."""
    return render_frames(chunk.main, chunk.code, chunk.fine, model.columns, model.gaps, chunk.tok_idx, chunk.tok_raw, chunk.gap_idx, chunk.gap_raw)
