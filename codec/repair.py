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
    parents, kids = skeleton.parents, skeleton.children
    subtree: list[list[int]] = [[] for _ in range(J)]
    for j in range(J - 1, -1, -1):  # parents come before their children
        subtree[j] = [j] + [d for c in kids[j] for d in subtree[c]]
    in_subtree = np.zeros((J, J), dtype=bool)  # [a, d]: d is a or below it
    for j in range(J):
        in_subtree[j, subtree[j]] = True
    rot_pos = np.full(J, -1)
    rot_pos[lat.rot_joints] = np.arange(lat.rot_joints.size)
    tr_coded = np.zeros(J, dtype=bool)
    tr_coded[lat.tr_joints] = True
    chunk = chunk_of_frames(chunk_starts, frames)
    cap = max(50, frames * J // CAP_SHARE)  # more than this and the step is too bold to mend
    forced: dict = {}
    tried: set = set()  # (frame, joint) moved in an earlier round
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
        order = np.lexsort((-err[over], over[0]))
        ts, js = over[0][order], over[1][order]
        wide = done > 0 and over[0].size <= WIDE_UP_TO
        moves, chain, aim = (_WIDE_MOVES, 5, WIDE_TARGET) if wide else (_MOVES, 3, target)
        cands = []  # (frame, joint to move, which bone-frame over)
        for v, (t, j) in enumerate(zip(ts, js)):
            a, n = int(j), 0
            while a >= 0 and n < chain:
                if rot_pos[a] >= 0:
                    if not (wide and (int(t), a) in tried):  # a move that did not mend, not again
                        cands.append((t, a, v))
                    n += 1
                a = parents[a]
        cand_t, cand_a, cand_v = (np.array(x, dtype=np.int64) for x in zip(*cands)) if cands else (np.zeros(0, np.int64),) * 3
        cand_j = js[cand_v]
        best_score = np.full(cand_t.size, np.inf)
        best_rank = np.full(cand_t.size, np.inf)
        best_ints = np.zeros((cand_t.size, 3), dtype=np.int64)
        for a in np.unique(cand_a):  # every candidate move of joint a, all its frames at once
            rows = np.nonzero(cand_a == a)[0]
            t = cand_t[rows]
            col = rot_pos[a]
            n0 = lat.jm_rot_ints[col, t]  # (n, 3)
            basis_t = lat.rot_bases[col].T
            ref = quat.from_mrp((lat.jm_rot_ref[col, chunk[t]] * lat.rot_steps[col]) @ basis_t)
            local = quat.mul(ref[:, None], quat.from_mrp(((n0[:, None] + moves) * lat.rot_steps[col]) @ basis_t))
            Ra = quat.mul(wr[parents[a], t][:, None], local) if parents[a] >= 0 else local  # (n, moves, 4)
            score = point_errors(W[t, a][:, None], P[t, a][:, None], Ra, wp[a, t][:, None], points, a)
            score[is_over[t, a] & (cand_j[rows] != a)] = 0.0  # another bone-frame's own move mends it
            turn = quat.mul(Ra, quat.conj(wr[a, t])[:, None])
            for c in kids[a]:
                sub = subtree[c]
                if tr_coded[c]:
                    shift = np.zeros((1, 1, 1, 3))
                else:
                    v = wp[c, t] - wp[a, t]  # (n, 3)
                    shift = (quat.rotate(turn, v[:, None]) - v[:, None])[:, :, None]  # (n, moves, 1, 3)
                e = point_errors(W[t][:, sub][:, None], P[t][:, sub][:, None], np.swapaxes(wr[sub][:, t], 0, 1)[:, None],
                                 np.swapaxes(wp[sub][:, t], 0, 1)[:, None] + shift, points, np.asarray(sub))  # (n, moves, |sub|)
                others = is_over[t][:, sub] & (np.asarray(sub)[None] != cand_j[rows][:, None])  # left to their own moves
                score = np.maximum(score, np.where(others[:, None], 0.0, e).max(axis=2))
            # among the moves that surely mend, the fewest integer steps, then the lowest estimate;
            # else the lowest estimate
            rank = np.where(score <= FEW_STEPS_WITHIN * aim * bound, np.abs(moves).sum(axis=1) + 0.5 * score / (aim * bound),
                            1e3 + score / bound)
            k = np.argmin(rank, axis=1)
            best_score[rows] = score[np.arange(rows.size), k]
            best_rank[rows] = rank[np.arange(rows.size), k]
            best_ints[rows] = n0 + moves[k]
        # per bone-frame, the best move of its chain that mends it, if its subtree is apart from
        # the moves taken at the same frame (moves in disjoint subtrees do not interact)
        moved, taken = False, {}
        for v in range(ts.size):
            t, j = int(ts[v]), int(js[v])
            here = taken.setdefault(t, [])
            if any(in_subtree[m, j] for m in here):
                continue  # a move above it changes it: measured again next round
            rows = [r for r in np.nonzero(cand_v == v)[0]
                    if not any(in_subtree[m, cand_a[r]] or in_subtree[cand_a[r], m] for m in here)]
            if not rows:
                continue
            r = rows[int(np.argmin(best_rank[rows]))]
            if best_score[r] <= aim * bound:
                a = int(cand_a[r])
                forced[(t, int(rot_pos[a]))] = best_ints[r]
                tried.add((t, a))
                here.append(a)
                moved = True
        if not moved:
            return None
        keys = list(forced)
        force = (np.array([k[0] for k in keys]), np.array([k[1] for k in keys]), np.array([forced[k] for k in keys]))
        lat, rows = requantize(force)
        err = err.copy()
        err[rows] = exact_errors(world, lat, points, bound, rows)  # the other frames did not change
