"""The JS stream client (tools/web/mocodec-stream.js) in headless Chromium against `mocodec serve`:
its poses are the Python client's (the same keys, three.js's arithmetic) and hold each tier's
bound at every source frame. Needs node, tests/web's npm packages and chromium (as the glTF
browser tests); skips without them, fails under CI=true."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("websockets")

from conftest import DATA  # noqa: E402
from mocodec.codec.engine import engine_error  # noqa: E402
from mocodec.codec.tiers import encode_tiers  # noqa: E402
from mocodec.formats.container import write_archive  # noqa: E402
from mocodec.formats.load import load_clip  # noqa: E402
from mocodec.tools.serve import Server  # noqa: E402
from mocodec.tools.stream import Client  # noqa: E402
from serving import running  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent / "web"))
import threejs  # noqa: E402

BANDAI = DATA / "bandai_namco" / "dataset-1_walk_normal_001.bvh"
MODULE = Path(__file__).resolve().parents[1] / "tools" / "web" / "mocodec-stream.js"


def test_the_js_client_plays_each_tier_within_its_bound(tmp_path):
    reason = threejs.missing()
    if reason:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"browser tests cannot run in CI: {reason}")
        pytest.skip(reason)
    if not BANDAI.exists():
        pytest.skip(f"no dev clips at {DATA}")
    clip = load_clip(BANDAI).frames(0, 90)
    path = tmp_path / "walk.mch5"
    write_archive(path, [encode_tiers(clip, (10.0, 1.0))], names=["walk"])
    with running(Server([path])) as url:
        results = threejs.play_streams(MODULE, [{"url": url, "clip": "walk", "tier": t} for t in (0, 1)], timeout_s=60)
        with Client(url) as c:
            python = [c.open("walk", tier=t).wait() for t in (0, 1)]
    for t, (r, s, bound) in enumerate(zip(results, python, (10.0, 1.0))):
        assert r["ok"], r.get("error")
        assert r["tier"] == t and r["frames"] == 90 and r["clips"] == ["walk"] and not r["console_errors"]
        rot, tr = s.poses(np.arange(90) / clip.fps)
        np.testing.assert_allclose(r["rotations"], rot, atol=1e-12)
        np.testing.assert_allclose(r["translations"], tr, atol=1e-12)
        assert engine_error(clip, r["rotations"], r["translations"]).max() <= bound
        assert r["bytes"] == s.bytes
