"""Speed of keyframe selection (issue 3's figures; docs/keyframes.md).

    python benchmarks/bench_keyframes.py
"""

from __future__ import annotations

import numpy as np

from _common import DATA, best_time
from mocodec.codec.keyframes import paper_pick, pca_reduce, select_keyframes
from mocodec.codec.kinematics import world_positions
from mocodec.codec.lri import lri_features
from mocodec.formats.acclaim import read_amc


def main():
    src = read_amc(DATA / "cmu_asfamc/usc_csci520_starter/135_06-martialArts.amc")
    reps = -(-10_000 // src.frame_count)
    clip = src.with_motion(np.tile(src.rotations, (reps, 1, 1))[:10_000], np.tile(src.translations, (reps, 1, 1))[:10_000])
    paper_pick(np.random.default_rng(0).normal(size=(100, 3)), 5)  # load scikit-learn first

    def paper():
        feats = lri_features(world_positions(clip, end_sites=True), clip.skeleton)
        paper_pick(pca_reduce(feats), 7)

    t = best_time(paper, 3)
    print(f"LRI features + PCA + K-means (7 keys), {clip.frame_count} frames x {clip.joint_count} joints: {t:.3f} s")
    for method in ("lri-greedy", "greedy", "uniform"):
        for frac in (0.02, 0.1):
            n = int(frac * clip.frame_count)
            t = best_time(lambda: select_keyframes(clip, n, method), 1)
            print(f"{method} for {n} keys of {clip.frame_count} frames: {t:.3f} s")


if __name__ == "__main__":
    main()
