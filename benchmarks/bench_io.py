"""Speed of forward kinematics and of the BVH reader (issue 2's figures; docs/io.md).

    python benchmarks/bench_io.py

Prints the measured figures; nothing is asserted.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from _common import DATA, best_time
from mocodec.codec.kinematics import forward_kinematics
from mocodec.formats.acclaim import read_amc
from mocodec.formats.bvh import read_bvh, write_bvh


def tiled(clip, frames):
    reps = -(-frames // clip.frame_count)
    rot = np.tile(clip.rotations, (reps, 1, 1))[:frames]
    tr = np.tile(clip.translations, (reps, 1, 1))[:frames]
    return clip.with_motion(rot, tr)


def main():
    src = read_amc(DATA / "cmu_asfamc/usc_csci520_starter/135_06-martialArts.amc")
    clip = tiled(src, 10_000)
    t = best_time(lambda: forward_kinematics(clip.skeleton, clip.rotations, clip.translations), 7)
    print(f"forward kinematics, {clip.frame_count} frames x {clip.joint_count} joints: {t * 1000:.1f} ms "
          f"({clip.frame_count / t:,.0f} frames/s)")
    bvh = read_bvh(DATA / "cmu_bvh/131_02.bvh")
    big = tiled(bvh, 7000)
    with tempfile.TemporaryDirectory() as d:
        path = write_bvh(big, Path(d) / "big.bvh")
        size = path.stat().st_size
        t = best_time(lambda: read_bvh(path), 3)
        print(f"read BVH, {big.frame_count} frames x {big.skeleton.channel_count} channels ({size / 1e6:.1f} MB): {t:.3f} s")
        t = best_time(lambda: write_bvh(big, Path(d) / "out.bvh"), 3)
        print(f"write BVH, same clip: {t:.3f} s")
    amc = DATA / "cmu_asfamc/usc_csci520_starter/135_06-martialArts.amc"
    t = best_time(lambda: read_amc(amc), 3)
    print(f"read AMC, {src.frame_count} frames x {src.joint_count} bones: {t:.3f} s")


if __name__ == "__main__":
    main()
