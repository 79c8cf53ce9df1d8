"""Run per-clip work in parallel with a progress bar; Ctrl-C keeps what has finished."""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys

__all__ = ["run_tasks", "iter_tasks", "default_jobs", "ProgressBar"]


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class ProgressBar:
    """tqdm when installed and stderr is a terminal; else, when ``lines``, one plain line per
    finished task on stderr (a log); else silent. `write` prints a line above the bar."""

    def __init__(self, total: int, desc: str, enabled: bool, lines: bool | None = None):
        self.bar = None
        self.total, self.done, self.desc = total, 0, desc
        self.lines = enabled if lines is None else lines
        if enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=desc, unit="clip", file=sys.stderr, leave=False, dynamic_ncols=True)
            except ImportError:
                pass

    def update(self, label: str = "", n: int = 1) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.lines:
            print(f"{self.desc}: {self.done}/{self.total} {label}".rstrip(), file=sys.stderr, flush=True)

    def write(self, line: str, file=None) -> None:
        """Print ``line`` (to stdout by default) without breaking the bar."""
        file = sys.stdout if file is None else file
        if self.bar is not None:
            self.bar.write(line, file=file)
        else:
            print(line, file=file, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent stops workers with SIGTERM (Pool.terminate)


def _indexed(job):
    fn, i, task = job
    return i, fn(task)


def iter_tasks(fn, tasks: list, jobs: int | None = None):
    """Yield ``(i, fn(tasks[i]))`` as each finishes, in ``jobs`` processes (default: all cores;
    1, or a single task, runs in this process). Workers ignore Ctrl-C: the parent gets it, stops
    them and raises KeyboardInterrupt; an exception in ``fn`` stops them too and is raised."""
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    if jobs == 1 or len(tasks) <= 1:
        for i, t in enumerate(tasks):
            yield i, fn(t)
        return
    pool = multiprocessing.get_context().Pool(min(jobs, len(tasks)), initializer=_ignore_sigint)
    try:
        yield from pool.imap_unordered(_indexed, [(fn, i, t) for i, t in enumerate(tasks)])
        pool.close()
    finally:
        pool.terminate()  # at once when stopped early; a no-op after close, once every task is done
        pool.join()


def run_tasks(fn, tasks: list, jobs: int | None = None, desc: str = "", progress: bool | None = None):
    """``fn(task)`` for every task; returns ``(results in task order with None for unfinished,
    interrupted)``. ``jobs`` processes (default: all cores; 1 runs in this process)."""
    if progress is None:
        progress = sys.stderr.isatty()
    bar = ProgressBar(len(tasks), desc, progress)
    results: list = [None] * len(tasks)
    interrupted = False
    try:
        for i, res in iter_tasks(fn, tasks, jobs):
            results[i] = res
            bar.update()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    return results, interrupted
