"""Keyframe selection: the paper's LRI method, its Cartesian baseline, and references.

One entry point, `select_keyframes(clip, count, method)`. Every method returns ``count`` sorted,
distinct frame indices that include the first and the last frame (the spline needs its ends).

Methods:

``lri``         Mutlu & Çelikcan 2022 as ALGORITHM.md fixes it: LRI features, PCA keeping >= 95 %
                of the variance, K-means (fixed seed, 10 initialisations), one frame per cluster
                by the cosine-similarity rule. The paper picks one frame per cluster and does not
                force the ends; here K-means makes ``count - 2`` clusters and the first and last
                frames are added. Where a cluster's pick is an end frame, the cluster's next-best
                member by the same rule is taken.
``cartesian``   The paper's baseline: the same on raw world joint positions ``(T, 3 J)``.
``uniform``     Evenly spaced frames.
``greedy``      From the two end frames, repeatedly insert the frame whose reconstruction error
                (worst world joint position, mm) is largest.
``optimal``     Minimum over keyframe sets of the maximum segment error, in the spirit of Salient
                Poses: a bisection on the error bound, each step covering the clip with the fewest
                segments by farthest reach. See `_optimal` for the segment model and complexity.
``lri-greedy``  Ours: error-driven insertion in LRI/PCA space. The error of a frame is the
                distance between its reduced LRI vector and the spline through the keys' vectors,
                so the choice stays rotation invariant and asks no forward kinematics.
"""

from __future__ import annotations

import warnings

import numpy as np

from . import quat
from .errors import InvalidParameterError
from .kinematics import world_positions
from .lri import lri_features
from .metrics import world_points
from .spline import hermite, interpolate_keys

__all__ = ["select_keyframes", "insertion_order", "METHODS", "GREEDY_METHODS", "pca_reduce", "paper_pick"]

METHODS = ("lri", "cartesian", "uniform", "greedy", "optimal", "lri-greedy")
GREEDY_METHODS = ("greedy", "lri-greedy")
PCA_VARIANCE = 0.95
SEED = 0


def check_count(clip, count) -> int:
    frames = clip.frame_count
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
        raise InvalidParameterError(f"keyframe count must be a whole number, got {count!r}")
    count = int(count)
    if frames < 2:
        raise InvalidParameterError(f"clip {clip.name!r} has {frames} frame; keyframe selection needs at least 2")
    if count < 2:
        raise InvalidParameterError(f"keyframe count must be at least 2 (the first and last frame), got {count}")
    if count > frames:
        raise InvalidParameterError(f"keyframe count {count} exceeds the clip's {frames} frames")
    return count


def select_keyframes(clip, count: int, method: str = "greedy", *, details: dict | None = None) -> np.ndarray:
    """``count`` sorted frame indices of ``clip``, first and last included, chosen by ``method``.

    Args:
        clip: a `Clip` of at least 2 frames.
        count: keyframes wanted, 2 <= count <= frames.
        method: one of `METHODS`.
        details: if given, filled with what the method reports (``pca_dims`` for the PCA-based
            ones; ``bound_mm`` for ``optimal``).
    """
    count = check_count(clip, count)
    if method not in METHODS:
        raise InvalidParameterError(f"unknown keyframe method {method!r}; choose one of {', '.join(METHODS)}")
    details = {} if details is None else details
    frames = clip.frame_count
    if count == frames:
        return np.arange(frames)
    if method == "uniform":
        return uniform(frames, count)
    if method in GREEDY_METHODS:
        return np.sort(insertion_order(clip, count, method, details))
    if method == "optimal":
        return _optimal(clip, count, details)
    if method == "cartesian":
        data = world_positions(clip).reshape(frames, -1)
    else:
        data = lri_features(world_positions(clip, end_sites=True), clip.skeleton)
    reduced = pca_reduce(data, details)
    if reduced is None:  # every frame identical: no feature separates them
        details["note"] = "all frames identical; evenly spaced frames returned"
        return uniform(frames, count)
    return paper_pick(reduced, count)


def insertion_order(clip, count: int, method: str = "lri-greedy", details: dict | None = None) -> np.ndarray:
    """The first ``count`` keyframes of a greedy method in the order it inserts them (the two
    ends first). Greedy insertion never revisits a choice, so the keys for any smaller count are
    the first ones of this order: one run serves a search over counts."""
    count = check_count(clip, count)
    details = {} if details is None else details
    frames = clip.frame_count
    if method == "greedy":
        error = _pose_error_fn(clip)
    elif method == "lri-greedy":
        reduced = pca_reduce(lri_features(world_positions(clip, end_sites=True), clip.skeleton), details)
        if reduced is None:  # every frame identical: no feature separates them
            details["note"] = "all frames identical; evenly spaced frames returned (widest gap split first)"
            error = None
        else:
            error = _feature_error(reduced)
    else:
        raise InvalidParameterError(f"insertion order needs a greedy method ({', '.join(GREEDY_METHODS)}), got {method!r}")
    order = [0, frames - 1]
    if error is None:
        _fill_gaps(np.array(order), count, order)
    else:
        _greedy_insert(frames, count, error, order=order)
    return np.array(order[:count], dtype=np.int64)


def uniform(frames: int, count: int) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, frames - 1, count)).astype(np.int64))


def pca_reduce(data: np.ndarray, details: dict | None = None) -> np.ndarray | None:
    """Centre ``data (T, D)`` and keep the fewest principal components explaining >= 95 % of its
    variance; None when the data has no variance at all.

    PCA through the eigenvectors of the D x D covariance (D = 9 J is small), which is exact and
    several times faster than an SVD of the T x D matrix.
    """
    centred = data - data.mean(axis=0)
    cov = centred.T @ centred
    values, vectors = np.linalg.eigh(cov)
    values, vectors = values[::-1].clip(min=0.0), vectors[:, ::-1]
    total = float(values.sum())
    if total <= 1e-24 * max(1.0, float((data**2).sum())):
        if details is not None:
            details["pca_dims"] = 0
        return None
    dims = int(np.searchsorted(np.cumsum(values) / total, PCA_VARIANCE - 1e-12) + 1)
    dims = min(dims, values.size)
    if details is not None:
        details["pca_dims"] = dims
    return centred @ vectors[:, :dims]


def _cosine_ranking(members: np.ndarray, vectors: np.ndarray, centroid: np.ndarray) -> list[int]:
    """Members of one cluster, best first, by the paper's rule (eqs. 1-3; ALGORITHM.md step 5)."""
    n = members.size
    if n <= 2:
        d = np.linalg.norm(vectors - centroid, axis=1)
        return [int(members[i]) for i in np.argsort(d, kind="stable")]
    v1 = vectors[1:-1] - vectors[:-2]
    v2 = vectors[2:] - vectors[1:-1]
    n1 = np.linalg.norm(v1, axis=1)
    n2 = np.linalg.norm(v2, axis=1)
    zero = (n1 == 0) | (n2 == 0)
    s = np.where(zero, 1.0, np.einsum("ij,ij->i", v1, v2) / np.where(zero, 1.0, n1 * n2))
    # smallest S first; on ties the later member (eq. 3 updates on <=)
    order = np.lexsort((-np.arange(s.size), s))
    ranked = [int(members[1 + i]) for i in order]
    return ranked + [int(members[0]), int(members[-1])]


def paper_pick(reduced: np.ndarray, count: int, seed: int = SEED) -> np.ndarray:
    """K-means with ``count - 2`` clusters, one frame each by cosine similarity, plus both ends."""
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning

    frames = reduced.shape[0]
    ends = {0, frames - 1}
    clusters = count - 2
    chosen: set[int] = set(ends)
    if clusters > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # duplicate frames: fewer distinct clusters
            km = KMeans(n_clusters=clusters, n_init=10, random_state=seed).fit(reduced)
        for c in range(clusters):
            members = np.nonzero(km.labels_ == c)[0]
            if members.size == 0:
                continue
            for f in _cosine_ranking(members, reduced[members], km.cluster_centers_[c]):
                if f not in chosen:
                    chosen.add(f)
                    break
    keys = np.array(sorted(chosen), dtype=np.int64)
    if keys.size < count:  # a cluster held only end frames: split the widest gaps
        keys = _fill_gaps(keys, count)
    return keys


def _fill_gaps(keys: np.ndarray, count: int, order: list | None = None) -> np.ndarray:
    """Split the widest gap until ``count`` keys (appending each new key to ``order``)."""
    keys = list(keys)
    while len(keys) < count:
        gaps = np.diff(keys)
        g = int(np.argmax(gaps))
        keys.insert(g + 1, keys[g] + gaps[g] // 2)
        if order is not None:
            order.append(keys[g + 1])
    return np.array(keys, dtype=np.int64)


def _greedy_insert(frames: int, count: int, error, keys=None, order: list | None = None) -> np.ndarray:
    """Insert, until ``count`` keys, the frame of largest ``error(keys, query) -> (N,)``.

    Starts from ``keys`` (default: the first and last frame); each inserted frame is appended
    to ``order`` when given.
    """
    keys = [0, frames - 1] if keys is None else [int(k) for k in keys]
    err = np.zeros(frames)
    inner = np.setdiff1d(np.arange(frames), keys)
    if inner.size:
        err[inner] = error(np.array(keys), inner)
    while len(keys) < count:
        f = int(np.argmax(err))
        if err[f] <= 0.0:  # exact already: fill evenly, deterministic
            return _fill_gaps(np.array(keys), count, order)
        pos = int(np.searchsorted(keys, f))
        keys.insert(pos, f)
        if order is not None:
            order.append(f)
        err[f] = 0.0
        # a key changes the tangents of its neighbours: segments from key pos-2 to pos+2 move
        lo = keys[max(pos - 2, 0)]
        hi = keys[min(pos + 2, len(keys) - 1)]
        query = np.arange(lo + 1, hi)
        query = query[~np.isin(query, keys)]
        if query.size:
            err[query] = error(np.array(keys), query)
    return np.array(keys, dtype=np.int64)


def _feature_error(reduced: np.ndarray):
    def error(keys, query):
        rec = interpolate_keys(keys, reduced[keys], query)
        return np.linalg.norm(rec - reduced[query], axis=1)

    return error


def _pose_error_fn(clip):
    """Per-frame worst world position error (mm) of the spline through ``keys``, at ``query``."""
    sk = clip.skeleton
    truth = world_points(sk, clip.rotations, clip.translations)
    mm = clip.unit.mm

    def error(keys, query):
        rot = quat.normalize(interpolate_keys(keys, clip.rotations[keys], query))
        tr = interpolate_keys(keys, clip.translations[keys], query)
        pts = world_points(sk, rot, tr)
        return np.linalg.norm(pts - truth[query], axis=-1).max(axis=1) * mm

    return error



def _optimal(clip, count: int, details: dict) -> np.ndarray:
    """Minimax keyframes: the smallest bound e such that segments of error <= e cover the clip
    with at most ``count`` keys.

    Segment model: a segment [i, j] of length h is rebuilt by the cubic Hermite whose tangents are
    the ones the spline has between keys spaced h apart: central differences of the clip's own
    frames i - h, j and i, j + h (clamped at the clip's ends). That makes a segment's
    error a function of (i, j) only, the property dynamic programming needs (Salient Poses uses
    straight lines in pose space for the same reason); the returned keys are then measured with
    the real spline, whose tangents come from neighbouring keys.

    For a bound e, the fewest keys come from farthest reach: from each key, the farthest j whose
    segment error is <= e, found by doubling then bisection. That is the exact minimum when a
    segment's error never falls as it grows, which holds for the motion we measured except in
    rare ties; either way every segment meets e. Bisection on e (``STEPS`` rounds) gives the
    smallest bound reachable with ``count`` keys.

    Cost: O(STEPS · K · log L · L · J), K keys, L the longest segment, J joints, against
    O(T² · L · J) for the full table of segment errors; a 3,000-frame clip takes seconds.
    """
    sk = clip.skeleton
    frames = clip.frame_count
    truth = world_points(sk, clip.rotations, clip.translations)
    mm = clip.unit.mm
    cache: dict[tuple[int, int], float] = {}

    def cost(i: int, j: int) -> float:
        if j - i < 2:
            return 0.0
        hit = cache.get((i, j))
        if hit is not None:
            return hit
        s = ((np.arange(i + 1, j) - i) / (j - i))[:, None, None]
        h = j - i
        # tangents as the spline would have them between keys spaced h apart: Catmull-Rom on
        # the clip's own frames i - h, i + h (= j) and j - h (= i), j + h, clamped at the ends
        a, b = max(i - h, 0), min(j + h, frames - 1)
        rot = quat.normalize(hermite(clip.rotations[i], (clip.rotations[j] - clip.rotations[a]) / (j - a), clip.rotations[j],
                                     (clip.rotations[b] - clip.rotations[i]) / (b - i), float(h), s))
        tr = hermite(clip.translations[i], (clip.translations[j] - clip.translations[a]) / (j - a), clip.translations[j],
                     (clip.translations[b] - clip.translations[i]) / (b - i), float(h), s)
        pts = world_points(sk, rot, tr)
        value = float(np.linalg.norm(pts - truth[i + 1 : j], axis=-1).max()) * mm
        cache[(i, j)] = value
        return value

    def cover(bound: float) -> list[int] | None:
        keys = [0]
        i = 0
        while i < frames - 1:
            step = 1
            good = i + 1
            while good < frames - 1:
                j = min(i + 2 * step, frames - 1)
                if cost(i, j) > bound:
                    break
                good = j
                step *= 2
            # bisection between good (fits) and the first failure
            bad = min(i + 2 * step, frames - 1) if good < frames - 1 else good
            while bad - good > 1:
                mid = (good + bad) // 2
                if cost(i, mid) <= bound:
                    good = mid
                else:
                    bad = mid
            keys.append(good)
            i = good
            if len(keys) > count:
                return None
        return keys

    lo, hi = 0.0, cost(0, frames - 1)
    best = cover(hi) or [0, frames - 1]
    for _ in range(STEPS):
        if hi - lo <= 1e-4 * max(hi, 1e-9):
            break
        mid = 0.5 * (lo + hi)
        keys = cover(mid)
        if keys is None:
            lo = mid
        else:
            hi, best = mid, keys
    details["bound_mm"] = hi
    keys = np.array(best, dtype=np.int64)
    if keys.size < count:  # spare keys: spend them where the real spline errs most
        keys = _greedy_insert(frames, count, _pose_error_fn(clip), keys)
    return keys


STEPS = 40
