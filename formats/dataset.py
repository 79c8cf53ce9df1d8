"""Windows of frames from an archive or a collection, for training: a map-style dataset in the
shape `torch.utils.data` expects (``__len__``, ``__getitem__``), without depending on torch.

    from mocodec.formats.dataset import Windows

    ds = Windows("hdm05.mch5", length=64)                # every 64-frame window, stride 64
    ds = Windows("s3://bucket/amass/", length=120, count=100_000, seed=0)   # random windows
    item = ds[0]        # {"rotations": (64, J, 4), "translations": (64, J, 3), "clip": i, "start": f}

    loader = torch.utils.data.DataLoader(ds, batch_size=32, shuffle=True, num_workers=4)

Each item is decoded on the fly from the chunks that hold it; decoded chunks are kept (the
archive's chunk cache), so windows that share chunks decode them once. The file (or collection)
is opened in each process on its first item and never shared across a fork, so DataLoader
workers are safe; the dataset pickles without its open file. Clips shorter than ``length``
give no window. Rotations are local unit quaternions (x, y, z, w), sign-continuous along the
window; translations are in the clip's units.
"""

from __future__ import annotations

import os

import numpy as np

from ..codec.errors import InvalidParameterError

__all__ = ["Windows"]


class Windows:
    """Windows of ``length`` frames of the clips of ``source`` (a path, URL or collection, as
    `container.Archive` takes; ``storage_options`` go to fsspec for a URL).

    ``stride`` (default ``length``): every window starting at a multiple of it in each clip, in
    stored order (shuffle with the DataLoader's sampler). ``count``: instead, that many windows
    at random (clip chosen in proportion to its windows, start uniform), fixed by ``seed``.
    ``clips``: the clip names to take (default: every clip). ``dtype``: of the arrays returned
    (default float32; float64 is what the decoder computes).
    """

    def __init__(self, source, length: int, stride: int | None = None, count: int | None = None, seed: int = 0,
                 clips: list[str] | None = None, dtype=np.float32, storage_options: dict | None = None):
        from .container import Archive

        if not isinstance(length, (int, np.integer)) or length < 1:
            raise InvalidParameterError(f"Windows: length must be a positive number of frames, got {length!r}")
        stride = length if stride is None else stride
        if not isinstance(stride, (int, np.integer)) or stride < 1:
            raise InvalidParameterError(f"Windows: stride must be a positive number of frames, got {stride!r}")
        if count is not None and (not isinstance(count, (int, np.integer)) or count < 1):
            raise InvalidParameterError(f"Windows: count must be a positive number of windows, got {count!r}")
        self.source, self.length, self.dtype = source, int(length), np.dtype(dtype)
        self.storage_options = storage_options
        a = Archive(source, storage_options=storage_options)  # kept for this process's windows
        try:
            self.names = list(a.names) if clips is None else list(clips)
            missing = [n for n in self.names if n not in set(a.names)]
            if missing:
                raise InvalidParameterError(f"{a.path}: no clip named {missing[0]!r}; it holds {', '.join(a.names[:10])}")
            frames = np.array([a.frames_of(n) for n in self.names], dtype=np.int64)
        except BaseException:
            a.close()
            raise
        # windows per clip, and where each clip's windows start in the flat numbering
        per = np.maximum(0, (frames - self.length) // stride + 1)
        if per.sum() == 0:
            a.close()
            raise InvalidParameterError(f"{source}: no clip has {self.length} frames (the longest has "
                                        f"{int(frames.max()) if frames.size else 0})")
        self.frames = frames
        if count is None:
            first = np.concatenate([[0], np.cumsum(per)])
            total = int(first[-1])
            clip = np.repeat(np.arange(len(self.names)), per)
            start = (np.arange(total) - first[clip]) * stride
        else:
            rng = np.random.default_rng(seed)
            clip = rng.choice(len(self.names), size=int(count), p=per / per.sum())
            start = rng.integers(0, frames[clip] - self.length + 1)
        self.clip, self.start = clip.astype(np.int64), start.astype(np.int64)
        self._archive, self._pid = a, os.getpid()

    def __len__(self) -> int:
        return int(self.clip.size)

    def window(self, i: int) -> tuple[int, int]:
        """``(clip index, first frame)`` of window ``i``."""
        return int(self.clip[i]), int(self.start[i])

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"window {i} of {len(self)}")
        c, a = self.window(i)
        r, t = self._open().window(self.names[c], a, a + self.length)
        return {"rotations": r.astype(self.dtype, copy=False), "translations": t.astype(self.dtype, copy=False),
                "clip": c, "start": a}

    def _open(self):
        """The archive, opened in this process (a fork's child reopens it)."""
        if self._archive is None or self._pid != os.getpid():
            from .container import Archive

            self._archive = Archive(self.source, storage_options=self.storage_options)
            self._pid = os.getpid()
        return self._archive

    def close(self) -> None:
        if self._archive is not None and self._pid == os.getpid():
            self._archive.close()
        self._archive = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_archive"], state["_pid"] = None, None
        return state
