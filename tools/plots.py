"""Pictures. matplotlib is an optional extra: ``pip install 'mocodec[plot]'``."""

from __future__ import annotations

import numpy as np

from ..codec.errors import MocodecError
from ..formats.atomic import atomic_path

__all__ = ["require_matplotlib", "save_figure", "keyframe_figure"]


def require_matplotlib():
    """pyplot with a file-only backend, or a clear error saying how to install it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise MocodecError("plots need matplotlib: pip install 'mocodec[plot]'") from None
    return plt


def save_figure(fig, path) -> None:
    """Save atomically; the format follows the suffix (.png, .svg, .pdf)."""
    from pathlib import Path

    suffix = Path(path).suffix.lower().lstrip(".") or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=suffix, dpi=120, bbox_inches="tight")


def _bones(skeleton):
    par = list(skeleton.parents) + list(skeleton.end_site_parents)
    return [(v, p) for v, p in enumerate(par) if p >= 0]


def keyframe_figure(clip, points: np.ndarray, keys: np.ndarray, per_frame_mm: np.ndarray, title: str, up: int = 1):
    """Keyframe poses as stick figures side by side (like the paper's Figure 5), error below.

    ``points (T, V, 3)`` world positions with end sites; ``up`` the vertical axis (BVH: Y).
    """
    plt = require_matplotlib()
    side = 0 if up != 0 else 2
    shown = keys if keys.size <= 12 else keys[np.round(np.linspace(0, keys.size - 1, 12)).astype(int)]
    fig = plt.figure(figsize=(max(8, 1.3 * shown.size), 6))
    grid = fig.add_gridspec(2, shown.size, height_ratios=[3, 1])
    bones = _bones(clip.skeleton)
    lo = points[..., up].min()
    hi = points[..., up].max()
    for n, f in enumerate(shown):
        ax = fig.add_subplot(grid[0, n])
        p = points[f]
        x = p[:, side] - p[0, side]
        for v, par in bones:
            ax.plot([x[v], x[par]], [p[v, up], p[par, up]], color="tab:blue", lw=1.5)
        ax.set_xlim(-(hi - lo) / 2, (hi - lo) / 2)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title(f"frame {f}", fontsize=8)
    ax = fig.add_subplot(grid[1, :])
    t = np.arange(per_frame_mm.size) / clip.fps
    ax.plot(t, per_frame_mm, color="tab:red", lw=1)
    for f in keys:
        ax.axvline(f / clip.fps, color="0.7", lw=0.5, zorder=0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("worst joint error (mm)")
    ax.set_xlim(0, t[-1] if t.size > 1 else 1)
    fig.suptitle(title, fontsize=10)
    return fig
