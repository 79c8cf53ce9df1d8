"""Helpers for benchmark scripts: one core, best-of timing, the dev clips."""

from __future__ import annotations

import os

# one core: set before numpy loads its BLAS
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import time
from pathlib import Path

DATA = Path(os.environ.get("MOCODEC_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def best_time(fn, repeat: int = 5) -> float:
    """Best wall time of ``repeat`` calls, in seconds."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best
