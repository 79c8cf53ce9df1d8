"""The interpolating spline of mocodec: piecewise cubic Hermite with Bessel tangents.

Through keys ``(t_k, p_k)``, with ``h_k = t_{k+1} - t_k`` and secants ``d_k = (p_{k+1} - p_k) / h_k``:

- interior tangent ``m_k = (h_k d_{k-1} + h_{k-1} d_k) / (h_{k-1} + h_k)``, the slope at ``t_k`` of
  the parabola through keys k-1, k, k+1 (Bessel's tangent; Catmull-Rom on uneven spacing);
- end tangents from the parabola through the first (last) three keys:
  ``m_0 = d_0 + (d_0 - d_1) h_0 / (h_0 + h_1)``, and symmetrically at the end; with two keys the
  spline is the straight line;
- on ``[t_k, t_{k+1}]`` with ``s = (t - t_k) / h_k``:
  ``p(t) = (2s^3 - 3s^2 + 1) p_k + (s^3 - 2s^2 + s) h_k m_k + (-2s^3 + 3s^2) p_{k+1} + (s^3 - s^2) h_k m_{k+1}``.

Why this spline: it is local (a segment depends on four keys at most, so any frame range
decodes from a few keys), exact on quadratics, needs no stored tangents, and is the cubic Hermite
form engines play (glTF CUBICSPLINE takes these tangents as in- and out-tangents).

Rotations are interpolated as quaternions with continuous signs, component-wise, then
normalised; translations component-wise.
"""

from __future__ import annotations

import numpy as np

from . import quat

__all__ = ["bessel_tangents", "hermite", "interpolate_keys", "reconstruct"]


def bessel_tangents(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Tangents ``(K, ...)`` (value per unit of time) of keys ``values (K, ...)`` at ``times (K,)``."""
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    count = t.shape[0]
    shape = (-1,) + (1,) * (v.ndim - 1)
    if count < 2:
        return np.zeros_like(v)
    h = np.diff(t).reshape(shape)
    d = np.diff(v, axis=0) / h
    m = np.empty_like(v)
    if count == 2:
        m[0] = m[1] = d[0]
        return m
    h0, h1 = h[:-1], h[1:]
    m[1:-1] = (h1 * d[:-1] + h0 * d[1:]) / (h0 + h1)
    m[0] = d[0] + (d[0] - d[1]) * h[0] / (h[0] + h[1])
    m[-1] = d[-1] + (d[-1] - d[-2]) * h[-1] / (h[-1] + h[-2])
    return m


def hermite(p0, m0, p1, m1, h, s):
    """Cubic Hermite at ``s`` in [0, 1] on a segment of length ``h`` (broadcasting)."""
    s2 = s * s
    s3 = s2 * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * m1


def interpolate_keys(times: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The spline through keys ``values (K, ...)`` at ``times (K,)`` evaluated at ``query (N,)``."""
    t = np.asarray(times, dtype=np.float64)
    q = np.asarray(query, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.shape[0] == 1:
        return np.broadcast_to(v[0], q.shape + v.shape[1:]).copy()
    m = bessel_tangents(t, v)
    seg = np.clip(np.searchsorted(t, q, side="right") - 1, 0, t.shape[0] - 2)
    h = t[seg + 1] - t[seg]
    s = (q - t[seg]) / h
    shape = (-1,) + (1,) * (v.ndim - 1)
    return hermite(v[seg], m[seg], v[seg + 1], m[seg + 1], h.reshape(shape), s.reshape(shape))


def reconstruct(rotations: np.ndarray, translations: np.ndarray, keys: np.ndarray, frames: int | None = None):
    """Rotations ``(T, J, 4)`` and translations ``(T, J, 3)`` rebuilt from the frames ``keys`` alone.

    ``rotations`` must have continuous signs over time (a `Clip`'s do); only the key frames of
    the inputs are read.
    """
    keys = np.asarray(keys, dtype=np.int64)
    frames = rotations.shape[0] if frames is None else frames
    query = np.arange(frames, dtype=np.float64)
    rot = quat.normalize(interpolate_keys(keys, rotations[keys], query))
    tr = interpolate_keys(keys, translations[keys], query)
    return rot, tr
