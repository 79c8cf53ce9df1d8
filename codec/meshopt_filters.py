"""EXT_meshopt_compression's filters and attribute codec, as its specification defines them, in numpy.

The glTF exporter stores animation data through meshoptimizer's attribute codec (per-byte deltas
between consecutive elements) after one of two lossy filters, and must know *exactly* what an
engine's decoder gives back, because the error bound is checked on those values:

- QUATERNION (8-byte elements): three components of a unit quaternion, the largest one left out,
  as K-bit integers scaled by sqrt(2), and K's 1.0 with the left-out index in its low two bits;
  the decoder rebuilds the fourth as a square root and writes four normalized signed shorts.
  The decoder computes in float32 and rounds to the nearest short; implementations differ in
  the order of their float32 operations and in how they round halves (meshoptimizer's scalar,
  SSE, NEON and WebAssembly decoders all do), so `quat_encode` only emits elements whose four
  results are at least ``TIE_MARGIN`` of a short away from a rounding tie: every decoder that
  computes in IEEE float32 (its errors stay under 0.01 of a short) then gives the same shorts,
  which `quat_decode` computes.
- EXPONENTIAL (4 bytes a component): a 24-bit mantissa m and an 8-bit exponent e, decoded as
  ``m * 2**e``, exact in float32 for every decoder. With one exponent per component of a track
  the stored values are fixed-point numbers, which delta-code far better than float32.

`attribute_size` is the byte count of meshoptimizer's attribute codec (version 0, the one
EXT_meshopt_compression specifies) for given rows, computed from the bitstream's rules, so the
exporter can choose keys by the bytes they compress to without the encoder at hand.
numpy only; no I/O.
"""

from __future__ import annotations

import numpy as np

__all__ = ["QUATERNION", "EXPONENTIAL", "TIE_MARGIN", "quat_encode", "quat_decode", "quat_one", "exp_encode",
           "exp_decode", "exp_fits", "attribute_size"]

QUATERNION = "QUATERNION"
EXPONENTIAL = "EXPONENTIAL"
TIE_MARGIN = 0.02  # of a short: the least distance of a decoded value from a rounding tie
_SQRT_HALF = np.sqrt(0.5)
_NEIGHBOURS = np.array([(a, b, c) for a in (0, -1, 1) for b in (0, -1, 1) for c in (0, -1, 1)][1:], dtype=np.int64)
# the rounded encoding and its neighbours: the decoder rounds again (to shorts), so the one whose
# decoding is closest is often a neighbour, not the rounding itself
_AROUND = np.vstack([np.zeros((1, 3), dtype=np.int64), _NEIGHBOURS])
# near the identity the rebuilt component depends on the others' squares only, barely moved by a
# step: further moves along one axis
_FURTHER = np.array([tuple(d if k == axis else 0 for k in range(3)) for axis in range(3)
                     for m in range(2, 17) for d in (m, -m)], dtype=np.int64)


def quat_one(bits) -> np.ndarray:
    """The K-bit integer of 1.0: ``2**(bits - 1) - 1``."""
    return (np.int64(1) << (np.asarray(bits, dtype=np.int64) - 1)) - 1


def _quat_raw(enc: np.ndarray):
    """The decoder's four results before rounding, ``(N, 4)`` in the element's cyclic order (the
    left-out component first), computed exactly (float64 holds every product of these integers)."""
    e = enc.astype(np.int64)
    one = (e[:, 3] | 3).astype(np.float64)
    x, y, z = (e[:, k].astype(np.float64) for k in range(3))
    ww = 2.0 * one * one - x * x - y * y - z * z
    w = np.sqrt(np.maximum(ww, 0.0))
    ss = 32767.0 * _SQRT_HALF / one
    return np.stack([w * ss, x * ss, y * ss, z * ss], axis=1), ww


def _robust(raw: np.ndarray, ww: np.ndarray) -> np.ndarray:
    """Elements whose every result is at least TIE_MARGIN from a half (and whose rebuilt
    component is not near zero, where the square root would magnify float32 errors)."""
    frac = np.abs(raw) - np.floor(np.abs(raw))
    return (np.abs(frac - 0.5) >= TIE_MARGIN).all(axis=1) & (raw[:, 0] >= 0.25 * 32767.0)


def _round_half_away(v: np.ndarray) -> np.ndarray:
    return np.sign(v) * np.floor(np.abs(v) + 0.5)


def quat_decode(enc: np.ndarray) -> np.ndarray:
    """The shorts ``(N, 4)`` (x, y, z, w order) a decoder gives for filter input ``enc (N, 4)`` int16."""
    raw, _ = _quat_raw(enc)
    out = _round_half_away(raw).astype(np.int16)
    qc = enc.astype(np.int64)[:, 3] & 3
    res = np.empty_like(out)
    rows = np.arange(enc.shape[0])
    for k in range(4):
        res[rows, (qc + k) & 3] = out[:, k]
    return res


def quat_encode(q: np.ndarray, bits) -> tuple[np.ndarray, np.ndarray]:
    """Filter input ``(N, 4)`` int16 for unit quaternions ``q (N, 4)`` (x, y, z, w) at ``bits``
    (4 to 16, scalar or per element), and ``(N,)`` whether each element's decoding is the same in
    every float32 decoder (see the module docstring): of the rounded encoding and its neighbours
    (+-1 on each stored component) that are, the one whose decoding (after the decoder's own
    rounding to shorts) is closest to ``q``; near the identity, where the rebuilt component hardly moves with a step of the
    others, the closest of further moves along one axis (up to 16 steps)."""
    q = np.asarray(q, dtype=np.float64)
    N = q.shape[0]
    bits = np.broadcast_to(np.asarray(bits, dtype=np.int64), (N,))
    rows = np.arange(N)
    qc = np.argmax(np.abs(q), axis=1)
    sign = np.where(q[rows, qc] < 0, -1.0, 1.0)
    one = quat_one(bits)
    comps = np.stack([q[rows, (qc + k) & 3] for k in (1, 2, 3)], axis=1) * sign[:, None]
    scaled = comps * np.sqrt(2.0) * one[:, None]
    base = np.clip(np.rint(scaled), -one[:, None], one[:, None]).astype(np.int64)
    tag = (one & ~3) | qc
    enc = np.concatenate([base, tag[:, None]], axis=1)
    robust = np.zeros(N, dtype=bool)
    for moves in (_AROUND, _FURTHER):
        bad = np.nonzero(~robust)[0]
        if bad.size == 0:
            break
        pick, found = _nearest_robust(q[bad], base[bad], tag[bad], one[bad], moves)
        enc[bad[found], :3] = pick[found]
        robust[bad[found]] = True
    return enc.astype(np.int16), robust


def _nearest_robust(q, base, tag, one, moves):
    """Of ``base + moves`` (clipped to the K-bit range), per element the robust encoding whose
    decoding is closest to ``q``, and whether there was one."""
    n = base.shape[0]
    cand = base[:, None, :] + moves[None]
    lim = one[:, None, None]
    ok = (np.abs(cand) <= lim).all(axis=2)
    cand = np.clip(cand, -lim, lim)
    flat = np.concatenate([cand.reshape(-1, 3), np.repeat(tag, len(moves))[:, None]], axis=1)
    raw, ww = _quat_raw(flat)
    good = _robust(raw, ww).reshape(n, -1) & ok
    # closeness to q: |cos| of the angle between q and the decoded shorts (as the engine reads them)
    dec = quat_decode(flat.astype(np.int16)).astype(np.float64).reshape(n, -1, 4)
    dot = np.abs(np.einsum("nck,nk->nc", dec, q)) / np.linalg.norm(dec, axis=2)
    dot = np.where(good, dot, -1.0)
    best = np.argmax(dot, axis=1)
    return cand[np.arange(n), best], dot[np.arange(n), best] >= 0


def exp_fits(values: np.ndarray, exponent) -> np.ndarray:
    """Whether values (per component, ``exponent`` broadcast) have mantissas within 24 bits."""
    m = np.rint(np.asarray(values, dtype=np.float64) * np.exp2(-np.asarray(exponent, dtype=np.float64)))
    return np.abs(m) <= (1 << 23) - 1


def exp_encode(values: np.ndarray, exponent) -> np.ndarray:
    """Filter input (uint32, the shape of ``values``): each value rounded to a multiple of
    ``2**exponent`` (broadcast over the last axis), as mantissa and exponent. The mantissas
    must fit 24 bits (see `exp_fits`)."""
    e = np.broadcast_to(np.asarray(exponent, dtype=np.int64), np.shape(values))
    m = np.rint(np.asarray(values, dtype=np.float64) * np.exp2(-e.astype(np.float64))).astype(np.int64)
    if (np.abs(m) > (1 << 23) - 1).any() or (np.abs(e) > 100).any():
        raise ValueError("value out of the exponential filter's range for its exponent")
    return (((e & 0xFF) << 24) | (m & 0xFFFFFF)).astype(np.uint32)


def exp_decode(enc: np.ndarray) -> np.ndarray:
    """The float32 values a decoder gives for filter input ``enc`` (uint32): ``m * 2**e``."""
    v = np.asarray(enc, dtype=np.uint32).astype(np.int64)
    m = ((v & 0xFFFFFF) ^ 0x800000) - 0x800000
    e = ((v >> 24) ^ 0x80) - 0x80
    return (m.astype(np.float64) * np.exp2(e.astype(np.float64))).astype(np.float32)


def attribute_size(rows: np.ndarray) -> int:
    """Bytes meshoptimizer's attribute codec (version 0) writes for ``rows`` (N elements, any
    dtype; each element's bytes, a multiple of 4 and at most 256): a header byte, per block of
    elements per byte position a 2-bit header per group of 16 and the group's deltas (0, 2, 4
    or 8 bits each, with escaped bytes), and a tail holding the first element."""
    a = np.ascontiguousarray(rows)
    N = a.shape[0]
    b = a.view(np.uint8).reshape(N, -1)
    stride = b.shape[1]
    if N == 0:
        return 1 + max(stride, 32)
    prev = np.vstack([b[:1], b[:-1]])
    d = (b.astype(np.int16) - prev.astype(np.int16)).astype(np.int8)
    zz = ((d.astype(np.int16) << 1) ^ (d.astype(np.int16) >> 7)).astype(np.uint8)
    pad = (-N) % 16
    if pad:
        zz = np.vstack([zz, np.zeros((pad, stride), dtype=np.uint8)])
    g = zz.reshape(-1, 16, stride)
    zero = ~g.any(axis=1)
    two = 4 + (g >= 3).sum(axis=1)
    four = 8 + (g >= 15).sum(axis=1)
    cost = np.minimum(np.minimum(two, four), 16)
    cost[zero] = 0
    block = min((8192 // stride) & ~15, 256)
    groups_per_block = block // 16
    n_groups = g.shape[0]
    full, rest = divmod(n_groups, groups_per_block)
    headers = full * ((groups_per_block + 3) // 4) + ((rest + 3) // 4 if rest else 0)
    return int(1 + cost.sum() + headers * stride + max(stride, 32))
