"""Decimal numbers as a text file wrote them: per-column styles and their integer form.

A lossless clip keeps every number of a BVH or AMC file as integers at the precision the file
wrote it. Each column (channel) has one **style**, the printf-like rule its numbers follow:

- ``FIXED``: ``d`` decimals always (``%.4f``: ``-33.8986``, ``0.0000``, ``-0.0000``);
- ``STRIP``: up to ``d`` decimals, trailing zeros dropped down to ``least`` decimals (CMU's
  ``12.313`` beside ``12.3130``; ``0.0``);
- ``GENERAL``: ``%.<P>g``, ``P`` significant digits, trailing zeros dropped, exponent notation
  below 1e-4 and from 10^P on (``127.659``, ``5.1072e-06``, ``-0``; MSVC's ``3.97569e-015``).

The integer form of a column's values (what the integer coder predicts and stores):

- ``FIXED`` / ``STRIP``: ``main = value * 10^d``, an integer; ``code = 1`` for ``-0``;
- ``GENERAL``: ``main = trunc(value * 10^scale)`` (sign and magnitude) at the column's ``scale``
  (the decimals its largest value has), and the digits below that scale in ``fine``: a value of
  ``n = P - digits(|main|)`` more digits (``n <= 0``: none). A value whose ``main`` is 0 has a
  ``code``: ``0`` zero, ``1`` minus zero, ``2 (1 + z) + sign`` a value below ``10^-scale``
  whose P digits (``fine``, ``n = P``) start ``z`` places below it.

Everything here is arrays; no text (formats/lossless_text.py reads and writes the characters).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FIXED",
    "STRIP",
    "GENERAL",
    "Columns",
    "POW10",
    "digit_count",
    "fine_digits",
    "general_parts",
    "general_from_parts",
    "values",
]

# Column styles (stored in files: do not renumber).
FIXED = 0
STRIP = 1
GENERAL = 2

MAX_DIGITS = 18  # a number of up to 18 digits fits an int64 exactly
POW10 = 10 ** np.arange(19, dtype=np.int64)
_POW10F = np.array([10.0**k for k in range(309)])  # exact up to 10^22


@dataclass(frozen=True, eq=False)
class Columns:
    """The number styles of a clip's ``C`` columns, one entry per column (numpy arrays).

    style: FIXED, STRIP or GENERAL. digits: ``d`` (FIXED, STRIP) or ``P`` (GENERAL).
    least: STRIP's fewest decimals. scale: the decimals of ``main`` (``d``, or GENERAL's
    scale). lead: 1 writes ``0.5``, 0 writes ``.5``. expw: GENERAL's fewest exponent digits.
    upper: 1 writes ``E``.
    """

    style: np.ndarray
    digits: np.ndarray
    least: np.ndarray
    scale: np.ndarray
    lead: np.ndarray
    expw: np.ndarray
    upper: np.ndarray

    FIELDS = ("style", "digits", "least", "scale", "lead", "expw", "upper")

    @property
    def count(self) -> int:
        return int(self.style.shape[0])

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in self.FIELDS}

    @classmethod
    def from_dict(cls, d: dict) -> "Columns":
        return cls(**{k: np.asarray(d[k], dtype=np.int64) for k in cls.FIELDS})

    @classmethod
    def of(cls, **fields) -> "Columns":
        return cls(**{k: np.asarray(fields[k], dtype=np.int64) for k in cls.FIELDS})


def digit_count(a: np.ndarray) -> np.ndarray:
    """Decimal digits of non-negative int64 ``a`` (0 has 0 digits)."""
    a = np.asarray(a)
    count = np.zeros(a.shape, np.int64)
    top = int(a.max()) if a.size else 0
    for p in POW10:  # one comparison per digit of the largest value beats a binary search
        if p > top:
            break
        count += a >= p
    return count


def general_parts(neg: np.ndarray, mant: np.ndarray, decimals: np.ndarray, precision, scale):
    """The integer form of GENERAL values ``(-1)^neg * mant * 10^-decimals``.

    ``mant`` has exactly ``precision`` digits (or is 0 for zero); ``precision`` and ``scale`` are
    per value (broadcast). Returns ``(main, code, fine)``; entries that do not fit (``z`` over
    126, or ``main`` beyond 18 digits) get ``ok = False`` as a fourth result.
    """
    n = decimals - scale  # digits below the scale
    below = n >= precision  # |value| < 10^-scale: main is 0
    shift = np.clip(n, 0, MAX_DIGITS)
    up = np.clip(-n, 0, MAX_DIGITS)
    c = np.where(n >= 0, mant // POW10[shift], mant * POW10[up])
    fine = np.where(n > 0, mant % POW10[shift], 0)
    c = np.where(below, 0, c)
    fine = np.where(below, mant, fine)
    z = n - precision
    zero = mant == 0
    code = np.where(zero, neg, np.where(below, 2 * (1 + z) + neg, 0))
    ok = zero | np.where(below, z <= 126, -n <= MAX_DIGITS - precision)
    c = np.where(neg & ~below & ~zero, -c, c)
    return c.astype(np.int64), code.astype(np.int64), fine.astype(np.int64), ok


def fine_digits(main: np.ndarray, code: np.ndarray, cols: Columns) -> np.ndarray:
    """``(L, C)`` how many fine digits each value has (0 outside GENERAL columns)."""
    out = np.zeros(main.shape, np.int64)
    gc = np.flatnonzero(cols.style == GENERAL)
    if gc.size:
        m, p = main[:, gc], cols.digits[gc][None, :]
        n = np.where(m != 0, p - digit_count(np.abs(m)), np.where(code[:, gc] >= 2, p, 0))
        out[:, gc] = np.maximum(n, 0)
    return out


def general_from_parts(main, code, fine, precision, scale):
    """Inverse of `general_parts`: ``(neg, mant, decimals)``; ``mant`` 0 for zero."""
    a = np.abs(main)
    nd = digit_count(a)
    n = precision - nd
    mant = a * POW10[np.clip(n, 0, MAX_DIGITS)] + fine
    over = n < 0  # more digits than the precision: trailing zeros to drop (rare)
    if over.any():
        mant = np.where(over, a // POW10[np.clip(-n, 0, MAX_DIGITS)], mant)
    decimals = scale + n
    small = (main == 0) & (code >= 2)
    mant = np.where(main == 0, np.where(small, fine, 0), mant)
    decimals = np.where(small, scale + precision + (code >> 1) - 1, decimals)
    neg = np.where(main == 0, code & 1, main < 0).astype(bool)
    return neg, mant, decimals


def values(main: np.ndarray, code: np.ndarray, fine: np.ndarray, cols: Columns) -> np.ndarray:
    """``(L, C)`` float64 channel values: each number's decimal value correctly rounded to
    binary64, as ``float()`` of its text gives it (``-0.0`` for a minus zero)."""
    gen = cols.style[None, :] == GENERAL
    neg, mant, dec = general_from_parts(main, code, fine, cols.digits[None, :], cols.scale[None, :])
    fixed_dec = np.broadcast_to(cols.scale[None, :], main.shape)
    m = np.where(gen, mant, np.abs(main))
    d = np.where(gen, dec, fixed_dec)
    neg = np.where(gen, neg, (main < 0) | ((main == 0) & (code & 1).astype(bool)))
    p = _POW10F[np.clip(np.abs(d), 0, 308)]
    mf = m.astype(np.float64)
    v = np.where(d >= 0, mf / p, mf * p)  # one correctly rounded operation on exact operands
    # where an operand is not exact in binary64, the decimal string is converted instead
    odd = (m != 0) & ((m >= 2**53) | (np.abs(d) > 22) | ((d < 0) & (mf * p >= 2**53)))
    if odd.any():
        for i in zip(*np.nonzero(odd)):
            v[i] = float(f"{int(m[i])}e{-int(d[i])}")
    return np.where(neg, -v, v)
