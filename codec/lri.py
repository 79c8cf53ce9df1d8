"""Linear Rotation Invariant (LRI) features of a skeleton's poses (Lipman et al. 2005), as
Mutlu & Çelikcan 2022 use them for keyframe extraction; every open point is fixed as in
ALGORITHM.md.

For each vertex i of the skeleton graph (joints, and end sites as extra vertices) and frame:

- ring: neighbours, parent first, then children in index order; edges ``e_k = p(n_k) - p(i)``;
- normal ``N = normalize(sum_k e_k x e_{k+1})``, closing the fan with ``e_d x e_1`` when d >= 3;
- a degenerate ring (fewer than two edges, or ``|N| < eps |e_1| |e_2|``: a straight limb) is
  extended to the 2-ring; if that is degenerate too, the normal of the first ring neighbour's
  frame is used (repeatedly, outward from the frames that are defined). No world axis is ever
  used, so the features are exactly invariant under rigid motions;
- ``b1 = normalize(e_1 - (e_1 . N) N)``, ``b2 = N x b1``, ``F = [b1 | b2 | N]``.

The nine coefficients of joint i are ``C_i = F_i^T F_j - I`` with j the first ring neighbour
(the discrete frame equations, paper eqs. 11-13); a pose's feature vector concatenates them over
the joints: ``(T, 9 J)``.
"""

from __future__ import annotations

import numpy as np

from .skeleton import Skeleton

__all__ = ["lri_features", "skeleton_graph", "local_frames"]

EPS = 1e-3  # |N| below EPS |e1||e2| (edges within ~0.06 deg of a line) counts as degenerate


def skeleton_graph(skeleton: Skeleton) -> tuple[list[list[int]], int]:
    """Rings of every vertex (joints first, then end sites) and the vertex count."""
    count = skeleton.joint_count
    verts = count + skeleton.end_site_parents.size
    parent = list(skeleton.parents) + list(skeleton.end_site_parents)
    kids: list[list[int]] = [[] for _ in range(verts)]
    for v in range(verts):
        if parent[v] >= 0:
            kids[parent[v]].append(v)
    rings = [([int(parent[v])] if parent[v] >= 0 else []) + sorted(kids[v]) for v in range(verts)]
    return rings, verts


def _two_rings(rings: list[list[int]]) -> list[list[int]]:
    out = []
    for v, ring in enumerate(rings):
        ext = list(ring)
        for n in ring:
            ext += [m for m in rings[n] if m != v and m not in ext]
        out.append(ext)
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _fan_normal(pos: np.ndarray, rings: list[list[int]], verts: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised fan normals ``(T, n, 3)`` of ``verts`` and which are well defined ``(T, n)``."""
    # one row per consecutive edge pair (k, k+1), plus the closing pair (d, 1) when d >= 3
    owner, a, b = [], [], []
    for row, v in enumerate(verts):
        ring = rings[v]
        d = len(ring)
        pairs = [(ring[k], ring[k + 1]) for k in range(d - 1)] + ([(ring[-1], ring[0])] if d >= 3 else [])
        for x, y in pairs:
            owner.append(row)
            a.append(x)
            b.append(y)
    frames = pos.shape[0]
    normal = np.zeros((frames, len(verts), 3))
    centre = np.array(verts)
    first = np.array([rings[v][0] if rings[v] else v for v in verts])
    second = np.array([rings[v][1] if len(rings[v]) > 1 else v for v in verts])
    if owner:
        own = np.array(owner)
        ea = pos[:, a] - pos[:, centre[own]]
        eb = pos[:, b] - pos[:, centre[own]]
        cr = _cross(ea, eb)  # (T, P, 3)
        # sum the pair crosses of each vertex: pairs are grouped by owner, so reduceat works
        starts = np.searchsorted(own, np.arange(len(verts)))
        has = np.bincount(own, minlength=len(verts)) > 0
        sums = np.add.reduceat(cr, np.minimum(starts, own.size - 1), axis=1)
        normal[:, has] = sums[:, has]
    e1 = np.linalg.norm(pos[:, first] - pos[:, centre], axis=-1)
    e2 = np.linalg.norm(pos[:, second] - pos[:, centre], axis=-1)
    deg = np.array([len(rings[v]) for v in verts])
    ok = (deg >= 2)[None, :] & (e1 * e2 > 0) & (np.linalg.norm(normal, axis=-1) >= EPS * e1 * e2)
    return normal, ok


def local_frames(positions: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """LRI frames ``(T, V, 3, 3)`` (columns b1, b2, N) of every vertex in world positions ``(T, V, 3)``."""
    rings, verts = skeleton_graph(skeleton)
    pos = np.asarray(positions, dtype=np.float64)
    everyone = list(range(verts))
    normal, ok = _fan_normal(pos, rings, everyone)
    # the 2-ring only where the 1-ring fails on some frame
    retry = [v for v in everyone if not ok[:, v].all()]
    if retry:
        n2, ok2 = _fan_normal(pos, _two_rings(rings), retry)
        use = ~ok[:, retry] & ok2
        normal[:, retry] = np.where(use[..., None], n2, normal[:, retry])
        ok[:, retry] |= ok2
    normal = normal / np.where(ok, np.linalg.norm(normal, axis=-1), 1.0)[..., None]
    first = np.array([r[0] if r else v for v, r in enumerate(rings)])
    # borrow the first neighbour's normal where still undefined, outward from defined frames
    for _ in range(verts):
        todo = ~ok & ok[:, first]
        if not todo.any():
            break
        normal = np.where(todo[..., None], normal[:, first], normal)
        ok = ok | todo
    # b1: the first ring edge not parallel to N, projected on the tangent plane
    b1 = np.zeros_like(normal)
    found = np.zeros(normal.shape[:2], dtype=bool)
    width = max(len(r) for r in rings)
    for k in range(width):
        has = np.array([len(r) > k for r in rings])
        nb = np.array([r[k] if len(r) > k else v for v, r in enumerate(rings)])
        e = pos[:, nb] - pos[:, :verts]
        proj = e - np.einsum("tvk,tvk->tv", e, normal)[..., None] * normal
        length = np.linalg.norm(proj, axis=-1)
        take = ~found & has[None, :] & (length > EPS * np.linalg.norm(e, axis=-1)) & (length > 0)
        b1 = np.where(take[..., None], proj / np.where(length > 0, length, 1.0)[..., None], b1)
        found |= take
        if found.all():
            break
    # still none (every edge along N): the first neighbour's b1, projected
    for _ in range(verts):
        todo = ~found & found[:, first]
        if not todo.any():
            break
        nb = b1[:, first]
        proj = nb - np.einsum("tvk,tvk->tv", nb, normal)[..., None] * normal
        length = np.linalg.norm(proj, axis=-1)
        todo &= length > EPS
        b1 = np.where(todo[..., None], proj / np.where(length > 0, length, 1.0)[..., None], b1)
        found |= todo
    b2 = _cross(normal, b1)
    return np.stack([b1, b2, normal], axis=-1)


def lri_features(positions: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """LRI coefficients ``(T, 9 J)`` of world positions ``(T, J + E, 3)`` (end sites included).

    Invariant under any rigid motion of the whole pose; a frame whose ring is wholly degenerate
    (every joint on one line, which no real pose is) gets zero coefficients for that joint.
    """
    frames = local_frames(positions, skeleton)
    rings, _ = skeleton_graph(skeleton)
    count = skeleton.joint_count
    first = np.array([rings[v][0] if rings[v] else v for v in range(count)])
    fi = frames[:, :count]
    fj = frames[:, first]
    coeff = np.matmul(np.swapaxes(fi, -1, -2), fj) - np.eye(3)
    return coeff.reshape(frames.shape[0], 9 * count)
