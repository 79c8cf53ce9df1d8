"""Keyframes and spline residuals on the integer lattice, lossless and vectorized.

A chunk's integer track ``n (L, C)`` (L frames, C columns) with sorted key positions ``k``
(chunk-relative, first and last frame of the chunk included) becomes two streams:

- **keys**: second differences of the key values in key order, ``d_0 = v_0``,
  ``d_1 = v_1 - v_0``, ``d_i = v_i - 2 v_{i-1} + v_{i-2}``: keys predicted from earlier keys;
- **residuals**, for every other frame in time order: ``r(t) = n(t) - floor(S(t) + 1/2)`` where
  ``S`` is mocodec's spline (`spline.interpolate_keys`: cubic Hermite, Bessel tangents) through
  ``(k_i, v_i)`` evaluated in IEEE binary64 exactly as written there.

Decoding is two cumulative sums and one spline evaluation. Both streams are exact integers, so
the error of the decoded motion is the lattice's alone.
"""

from __future__ import annotations

import numpy as np

from .spline import interpolate_keys

__all__ = ["split", "join", "spline_prediction"]


def spline_prediction(keys: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """``floor(S(t) + 1/2)`` as int64 at ``query`` for the spline through integer key values."""
    return np.floor(interpolate_keys(keys.astype(np.float64), values.astype(np.float64), query.astype(np.float64)) + 0.5).astype(np.int64)


def split(ints: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key stream ``(K, C)`` and residual stream ``(L - K, C)`` of one chunk's ``ints (L, C)``."""
    v = ints[keys]
    d = v.copy()
    if keys.size > 1:
        d[1:] = np.diff(v, axis=0)
    if keys.size > 2:
        d[2:] = np.diff(v, n=2, axis=0)
    others = np.setdiff1d(np.arange(ints.shape[0]), keys)
    resid = ints[others] - spline_prediction(keys, v, others) if others.size else ints[:0]
    return d, resid


def join(key_stream: np.ndarray, resid: np.ndarray, keys: np.ndarray, length: int) -> np.ndarray:
    """Inverse of `split`: the chunk's ``(L, C)`` integers."""
    v = key_stream.astype(np.int64)  # a copy, and wide enough for the integrated values
    if keys.size > 1:
        steps = np.cumsum(key_stream[1:], axis=0)  # v_i - v_{i-1}
        v[1:] = key_stream[0] + np.cumsum(steps, axis=0)
    if keys.size == length:  # every frame a key: nothing to predict
        return v
    out = np.empty((length,) + key_stream.shape[1:], dtype=np.int64)
    out[keys] = v
    others = np.setdiff1d(np.arange(length), keys)
    if others.size:
        out[others] = resid + spline_prediction(keys, v, others)
    return out
