"""Run per-clip work in parallel with a progress bar; Ctrl-C keeps what has finished."""

from __future__ import annotations

import os
import sys
import multiprocessing
import signal

__all__ = ["run_tasks", "default_jobs", "ProgressBar"]


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class ProgressBar:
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


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _indexed(job):
    fn, i, task = job
    return i, fn(task)


def run_tasks(fn, tasks: list, jobs: int | None = None, desc: str = "", progress: bool | None = None):
    """``fn(task)`` for every task; returns ``(results in task order with None for unfinished,
    interrupted)``. ``jobs`` processes (default: all cores; 1 runs in this process)."""
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    if progress is None:
        progress = sys.stderr.isatty()
    bar = ProgressBar(len(tasks), desc, progress)
    results: list = [None] * len(tasks)
    interrupted = False
    try:
        if jobs == 1 or len(tasks) <= 1:
            for i, t in enumerate(tasks):
                results[i] = fn(t)
                bar.update()
        else:
            # workers ignore Ctrl-C; the parent stops them (terminate) and keeps what finished
            with multiprocessing.get_context().Pool(min(jobs, len(tasks)), initializer=_ignore_sigint) as pool:
                try:
                    for i, res in pool.imap_unordered(_indexed, [(fn, i, t) for i, t in enumerate(tasks)]):
                        results[i] = res
                        bar.update()
                except BaseException:
                    pool.terminate()
                    raise
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    return results, interrupted
