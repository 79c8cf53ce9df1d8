"""Bolder lattices: a larger step on every joint, and the few bone-frames it puts over the bound
brought back under it by moving single integers to a neighbouring lattice point.

The worst error of a lattice (`metrics.JointPoints`) is a maximum over every joint and frame,
set by the rare frames where several joints' rounding errors line up. At 1.3 times the largest
global step that holds the bound, about one bone-frame in 200 is over it, while every value's
integers shrink by a factor of 1.3. For each such bone-frame the encoder tries the 26 lattice
neighbours of the joint's own rotation integers and of its two nearest coded ancestors, and
keeps, of the moves whose estimated errors over the moved joint's subtree mend it, the one that
changes fewest integer steps (at one frame, moves in subtrees apart from each other). Those
frames are then quantized again, closed loop, with the moved integers fixed (`lattice.quantize`'s
``force``), and checked exactly; later rounds fix what the estimate missed, searching wider. The
caller keeps the lattice only if nothing is left over the bound.

The estimate: moving joint ``a``'s rotation by ``Δ`` in the world turns its points (shell, end
sites), and shifts each child subtree rigidly by ``Δ v - v`` (``v`` the child's offset from
``a``, decoded), since closed-loop quantization puts the children's rotations back on the
original (and re-quantizes a child's coded translation to its original place).
"""

from __future__ import annotations

from itertools import product

import numpy as np

from . import quat
from .lattice import Quantized, chunk_of_frames
from .metrics import JointPoints, point_errors, points_worst

__all__ = ["exact_errors", "repair"]

# Repair gives up when more than one bone-frame in CAP_SHARE is over the bound (at least 50). At
# 1.3 times the scale that holds the bound one in 200 is, on average, but a slow chunk whose
# rounding happens to sit badly puts a few hundred more over at once; a cut near the average
# made whether a clip was mended, and its size, flip with any change of the rounding (CMU
# scaled_131_03 turned by 270 degrees: 622 over, 2.9 % larger at the less bold step).
CAP_SHARE = 40
_MOVES = np.array([d for d in product((-1, 0, 1), repeat=3) if any(d)], dtype=np.int64)  # (26, 3)
# After the first round, the few bone-frames left over (up to WIDE_UP_TO) get a wider search:
# moves of up to two steps, the five nearest coded joints of the chain, none it moved before
# (a move above re-rounds the joints below, which the estimate cannot foresee, and the next
# round would only move it back), and an estimate up to WIDE_TARGET of the bound (the exact
# check follows). Without it one clip in 40 turned by a small angle was left unmended.
WIDE_UP_TO = 20
WIDE_TARGET = 0.99
_WIDE_MOVES = np.array([d for d in product((-2, -1, 0, 1, 2), repeat=3) if any(d)], dtype=np.int64)  # (124, 3)
# Of the moves whose estimate is within this share of the target, the one that changes fewest
# integer steps is taken (each step costs stream bytes: 0.8 % of the file on the dev clips).
FEW_STEPS_WITHIN = 0.9


def exact_errors(world, lat: Quantized, points: JointPoints, bound: float, rows=None) -> np.ndarray:
    """Errors ``(T, J)`` of every joint's points (`metrics.JointPoints`), or of frames ``rows``
    (``world`` as `repair` takes it): exact wherever above ``bound`` (and at the maximum), an
    upper bound below it elsewhere (`metrics.points_worst`)."""
    W, P, W_jm, P_jm = world
    wr, wp = lat.jm_world_rotations, lat.jm_world_positions
    if rows is not None:
        W, P, W_jm, P_jm, wr, wp = W[rows], P[rows], W_jm[:, rows], P_jm[:, rows], wr[:, rows], wp[:, rows]
    err = points_worst(W_jm, P_jm, wr, wp, points, np.arange(W_jm.shape[0])[:, None]).T
    over = np.nonzero(err > bound)
    if over[0].size:
        err[over] = point_errors(W[over], P[over], wr[over[1], over[0]], wp[over[1], over[0]], points, over[1])
    return err


def _preorder(skeleton):
    """``(order, pos, size)``: the joints in depth-first preorder, each joint's place in it and
    its subtree's size, so that the joints below ``a`` are ``order[pos[a] + 1 : pos[a] + size[a]]``."""
    parents, J = skeleton.parents, skeleton.joint_count
    size = np.ones(J, dtype=np.int64)
    for level in reversed(skeleton.levels[1:]):
        np.add.at(size, parents[level], size[level])
    pos = np.empty(J, dtype=np.int64)
    roots = np.nonzero(parents < 0)[0]
    pos[roots] = np.concatenate([[0], np.cumsum(size[roots])[:-1]])
    for level in skeleton.levels[1:]:  # a child follows its parent and its elder siblings' subtrees
        par = parents[level]
        order = np.lexsort((level, par))  # siblings in index order
        lv, pv = level[order], par[order]
        first = np.ones(lv.size, dtype=bool)
        first[1:] = pv[1:] != pv[:-1]
        before = np.cumsum(size[lv]) - size[lv]  # sizes of the level's earlier joints...
        group = np.maximum.accumulate(np.where(first, np.arange(lv.size), 0))
        pos[lv] = pos[pv] + 1 + before - before[group]  # ...of the same parent
    order = np.empty(J, dtype=np.int64)
    order[pos] = np.arange(J)
    return order, pos, size


def _coded_chain(parents, coded, length: int) -> np.ndarray:
    """``(J, length)``: each joint's nearest coded joints up its chain, itself first, -1 past
    the root."""
    J = parents.size
    out = np.full((J, length), -1, dtype=np.int64)
    count = np.zeros(J, dtype=np.int64)
    cur = np.arange(J)
    while True:
        live = np.nonzero(cur >= 0)[0]
        if live.size == 0:
            return out
        c = cur[live]
        take = live[coded[c] & (count[live] < length)]
        out[take, count[take]] = cur[take]
        count[take] += 1
        cur[live] = parents[c]


def repair(skeleton, world, lat: Quantized, requantize, bound: float, points: JointPoints, chunk_starts: np.ndarray,
           rounds: int = 4, target: float = 0.97):
    """``(lattice, moved integers, errors (T, J))`` with every bone-frame within ``bound``, or None.

    ``world``: the original's world rotations and positions, time-major, then the same
    joint-major (contiguous copies, for the exact check); ``requantize(force)``
    quantizes the same clip with the same steps and ``force`` (`lattice.quantize`), returning
    the lattice and the frames that may have changed; ``points`` the points each joint carries
    in the check.
    """
    W, P = world[:2]
    frames, J = W.shape[:2]
    parents = skeleton.parents
    order, pos, size = _preorder(skeleton)
    rot_pos = np.full(J, -1)
    rot_pos[lat.rot_joints] = np.arange(lat.rot_joints.size)
    tr_coded = np.zeros(J, dtype=bool)
    tr_coded[lat.tr_joints] = True
    chain_of = _coded_chain(parents, rot_pos >= 0, 5)
    chunk = chunk_of_frames(chunk_starts, frames)
    cap = max(50, frames * J // CAP_SHARE)  # more than this and the step is too bold to mend
    forced: dict = {}
    tried: set = set()  # frame * J + joint, moved in an earlier round
    err = exact_errors(world, lat, points, bound)
    for done in range(rounds + 1):
        is_over = err > bound
        over = np.nonzero(is_over)
        if over[0].size == 0:  # mended; after moves the maximum is made exact, as the plan reports it
            return lat, len(forced), (err if not forced else exact_errors(world, lat, points, bound))
        if done == rounds or over[0].size > cap:
            return None
        wr, wp = lat.jm_world_rotations, lat.jm_world_positions  # joint-major: [joint, frame]
        # every bone-frame over the bound, worst first within its frame, and the coded joints
        # that can move it: itself and its two nearest coded ancestors (wider later: WIDE_UP_TO)
        by = np.lexsort((-err[over], over[0]))
        ts, js = over[0][by], over[1][by]
        wide = done > 0 and over[0].size <= WIDE_UP_TO
        moves, chain, aim = (_WIDE_MOVES, 5, WIDE_TARGET) if wide else (_MOVES, 3, target)
        cand_a = chain_of[js, :chain].ravel()
        cand_v = np.repeat(np.arange(ts.size), chain)
        keep = cand_a >= 0
        if wide and tried:  # a move that did not mend, not again
            keep &= ~np.isin(ts[cand_v] * J + cand_a, np.fromiter(tried, dtype=np.int64))
        cand_a, cand_v = cand_a[keep], cand_v[keep]
        cand_t, cand_j = ts[cand_v], js[cand_v]
        # every candidate's every move at once: the moved joint's own points...
        col = rot_pos[cand_a]
        step = lat.rot_steps[col]
        B = lat.rot_bases[col]
        ref = quat.from_mrp(np.einsum("nij,nj->ni", B, lat.jm_rot_ref[col, chunk[cand_t]] * step[:, None]))
        n0 = lat.jm_rot_ints[col, cand_t]  # (n, 3)
        local = quat.mul(ref[:, None], quat.from_mrp(np.einsum("nij,nmj->nmi", B, (n0[:, None] + moves) * step[:, None, None])))
        Ra = local  # (n, moves, 4) world rotation of the moved joint
        up = np.nonzero(parents[cand_a] >= 0)[0]
        Ra[up] = quat.mul(wr[parents[cand_a[up]], cand_t[up]][:, None], local[up])
        score = point_errors(W[cand_t, cand_a][:, None], P[cand_t, cand_a][:, None], Ra, wp[cand_a, cand_t][:, None], points,
                             cand_a[:, None])
        score[is_over[cand_t, cand_a] & (cand_j != cand_a)] = 0.0  # another bone-frame's own move mends it
        # ...and the joints below it, each subtree of a child shifted rigidly by turn v - v
        below = size[cand_a] - 1
        if below.sum():
            pair = np.repeat(np.arange(cand_a.size), below)
            first = np.cumsum(below) - below
            d = order[pos[cand_a][pair] + 1 + np.arange(pair.size) - first[pair]]
            via = d.copy()  # the child of the moved joint on the way down to d
            a_of = cand_a[pair]
            climb = np.nonzero(parents[via] != a_of)[0]
            while climb.size:
                via[climb] = parents[via[climb]]
                climb = climb[parents[via[climb]] != a_of[climb]]
            t = cand_t[pair]
            v = wp[via, t] - wp[a_of, t]  # (pairs, 3)
            turn = quat.mul(Ra[pair], quat.conj(wr[a_of, t])[:, None])  # (pairs, moves, 4)
            shift = quat.rotate(turn, v[:, None]) - v[:, None]
            shift[tr_coded[via]] = 0.0  # a coded translation puts the child back in its place
            e = point_errors(W[t, d][:, None], P[t, d][:, None], wr[d, t][:, None], wp[d, t][:, None] + shift, points, d[:, None])
            e[is_over[t, d] & (d != cand_j[pair])] = 0.0  # left to their own moves
            groups = np.nonzero(below)[0]
            score[groups] = np.maximum(score[groups], np.maximum.reduceat(e, first[groups], axis=0))
        # among the moves that surely mend, the fewest integer steps, then the lowest estimate;
        # else the lowest estimate
        rank = np.where(score <= FEW_STEPS_WITHIN * aim * bound, np.abs(moves).sum(axis=1) + 0.5 * score / (aim * bound),
                        1e3 + score / bound)
        k = np.argmin(rank, axis=1)
        rows = np.arange(cand_a.size)
        best_score, best_rank, best_ints = score[rows, k], rank[rows, k], n0 + moves[k]
        # per bone-frame, the best move of its chain that mends it, if its subtree is apart from
        # the moves taken at the same frame (moves in disjoint subtrees do not interact)
        moved, taken = False, {}
        bounds_v = np.searchsorted(cand_v, np.arange(ts.size + 1))
        lo_, hi_ = pos, pos + size
        for v in range(ts.size):
            t, j = int(ts[v]), int(js[v])
            here = taken.setdefault(t, [])
            if any(lo_[m] <= pos[j] < hi_[m] for m in here):
                continue  # a move above it changes it: measured again next round
            rs = [r for r in range(bounds_v[v], bounds_v[v + 1])
                  if not any(lo_[m] <= pos[cand_a[r]] < hi_[m] or lo_[cand_a[r]] <= pos[m] < hi_[cand_a[r]] for m in here)]
            if not rs:
                continue
            r = rs[int(np.argmin(best_rank[rs]))]
            if best_score[r] <= aim * bound:
                a = int(cand_a[r])
                forced[(t, int(rot_pos[a]))] = best_ints[r]
                tried.add(t * J + a)
                here.append(a)
                moved = True
        if not moved:
            return None
        keys = list(forced)
        force = (np.array([k[0] for k in keys]), np.array([k[1] for k in keys]), np.array([forced[k] for k in keys]))
        lat, rows = requantize(force)
        err = err.copy()
        err[rows] = exact_errors(world, lat, points, bound, rows)  # the other frames did not change
