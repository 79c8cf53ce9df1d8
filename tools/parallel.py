"""Run per-clip work in parallel with a progress bar; Ctrl-C keeps what has finished."""

from __future__ import annotations

import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

__all__ = ["run_tasks", "default_jobs"]


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class _Bar:
    """tqdm when installed and stderr is a terminal; else one line per finished task when asked."""

    def __init__(self, total: int, desc: str, enabled: bool):
        self.bar = None
        self.total, self.done, self.desc, self.enabled = total, 0, desc, enabled
        if enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=desc, unit="clip", file=sys.stderr, leave=False)
            except ImportError:
                pass

    def update(self, label: str = "") -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        elif self.enabled:
            print(f"{self.desc}: {self.done}/{self.total} {label}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_tasks(fn, tasks: list, jobs: int | None = None, desc: str = "", progress: bool | None = None):
    """``fn(task)`` for every task; returns ``(results in task order with None for unfinished,
    interrupted)``. ``jobs`` processes (default: all cores; 1 runs in this process)."""
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    if progress is None:
        progress = sys.stderr.isatty()
    bar = _Bar(len(tasks), desc, progress)
    results: list = [None] * len(tasks)
    interrupted = False
    try:
        if jobs == 1 or len(tasks) <= 1:
            for i, t in enumerate(tasks):
                results[i] = fn(t)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
                pending = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
                try:
                    while pending:
                        done, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in done:
                            i = pending.pop(fut)
                            results[i] = fut.result()
                            bar.update()
                except KeyboardInterrupt:
                    for fut in pending:
                        fut.cancel()
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    return results, interrupted
