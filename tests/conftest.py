"""Shared fixtures: the real clips in ../shared/data (see its README for their quirks)."""

from __future__ import annotations

import csv
import os
import signal
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("MOCODEC_DATA", REPO.parent / "shared" / "data"))


def data_clips(formats=("BVH", "AMC")) -> list[dict]:
    """Rows of clips.csv (path made absolute) for the given formats; empty without the data."""
    index = DATA / "clips.csv"
    if not index.exists():
        return []
    with open(index, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["format"] in formats]
    for r in rows:
        r["file"] = DATA / r["path"]
    return rows


def clip_params(formats=("BVH", "AMC")):
    rows = data_clips(formats)
    if not rows:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no dev clips at {DATA}"))]
    return [pytest.param(r, id=r["path"]) for r in rows]


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not (DATA / "clips.csv").exists():
        pytest.skip(f"no dev clips at {DATA}")
    return DATA


def default_sigint():
    """``preexec_fn`` for a child that a test stops with SIGINT as Ctrl-C would: a shell running
    the tests in the background ignores SIGINT, its children inherit that, and Python then never
    raises KeyboardInterrupt; the child gets the default back."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
