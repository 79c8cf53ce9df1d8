"""Forward kinematics for every frame at once.

One vectorized step per depth level of the hierarchy (about ten for a human skeleton), each over
all frames and all joints of that level, so the Python work does not grow with frames or joints.
"""

from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import Skeleton

__all__ = ["forward_kinematics", "world_positions", "bone_lengths", "skeleton_height"]


def forward_kinematics(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World (object-space) rotations ``(T, J, 4)`` and positions ``(T, J, 3)`` of every joint.

    ``rotations (T, J, 4)`` are local unit quaternions, ``translations (T, J, 3)`` local
    translations in the parent's frame. A root's world transform is its local one.
    """
    # Joint-major copies: gathering parents along the first axis moves contiguous blocks, which
    # is several times faster than fancy indexing on axis 1 of (T, J, ...) arrays.
    rot = np.ascontiguousarray(np.swapaxes(rotations, 0, 1))
    tr = np.ascontiguousarray(np.swapaxes(translations, 0, 1))
    world_rot = np.empty_like(rot)
    world_pos = np.empty_like(tr)
    parents = skeleton.parents
    for level in skeleton.levels:
        par = parents[level]
        if par[0] < 0:  # depth 0 holds roots only
            world_rot[level] = rot[level]
            world_pos[level] = tr[level]
            continue
        prot = world_rot[par]
        world_pos[level] = world_pos[par] + quat.rotate(prot, tr[level])
        world_rot[level] = quat.mul(prot, rot[level])
    return np.swapaxes(world_rot, 0, 1), np.swapaxes(world_pos, 0, 1)


def world_positions(clip, end_sites: bool = False) -> np.ndarray:
    """World joint positions ``(T, J, 3)`` of a clip; with ``end_sites`` ``(T, J + E, 3)``."""
    sk = clip.skeleton
    world_rot, world_pos = forward_kinematics(sk, clip.rotations, clip.translations)
    if not end_sites or sk.end_site_parents.size == 0:
        return world_pos
    par = sk.end_site_parents
    tips = world_pos[:, par] + quat.rotate(world_rot[:, par], np.broadcast_to(sk.end_site_offsets, (clip.frame_count,) + sk.end_site_offsets.shape))
    return np.concatenate([world_pos, tips], axis=1)


def bone_lengths(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Distances ``(T, J)`` from every joint to its parent (0 for roots) in world positions ``(T, J, 3)``."""
    par = np.where(skeleton.parents < 0, np.arange(skeleton.joint_count), skeleton.parents)
    return np.linalg.norm(positions[:, : skeleton.joint_count] - positions[:, par], axis=-1)


def skeleton_height(skeleton: Skeleton) -> float:
    """Largest extent of the rest pose (end sites included), in the skeleton's units.

    For a standing or T-posed person this is the body height (or the arm span, which is about
    the same); it is what unit guessing and relative tolerances use.
    """
    pos = skeleton.rest_positions(end_sites=True)
    return float((pos.max(axis=0) - pos.min(axis=0)).max())
