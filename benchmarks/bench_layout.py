"""Which integer layout compresses best under zstd (issue 4's measurement; docs/performance.md).

    python benchmarks/bench_layout.py

On every third HDM05 and Bandai dev clip at the default bound, every frame a key: the chunks'
key streams laid out several ways, each compressed with zstd level 9; also zstd levels.
"""

from __future__ import annotations

import time

import numpy as np
import zstandard

from _common import DATA
from mocodec.codec.encoder import EncoderSettings, chunk_streams, plan_encoding
from mocodec.formats.load import load_clip
from mocodec.codec.layout import planes, zigzag


def layouts(ints_d2, ints_raw):
    u = zigzag(ints_d2)
    col = np.ascontiguousarray(u.T)
    small = col < 255
    return {
        "byte planes, column order, 2nd differences (mocodec)": planes(ints_d2),
        "byte planes, frame order": b"".join(((np.ascontiguousarray(u).astype("<u4") >> (8 * i)) & 0xFF).astype(np.uint8).tobytes() for i in range(2)),
        "u8 with 255-escapes to u32, column order": np.where(small, col, 255).astype(np.uint8).tobytes() + col[~small].astype("<u4").tobytes(),
        "u16 little-endian, column order": col.astype("<u2").tobytes(),
        "u16 little-endian, frame order": np.ascontiguousarray(u).astype("<u2").tobytes(),
        "byte planes, column order, 1st differences": planes(np.diff(ints_raw, axis=0, prepend=0)),
        "byte planes, column order, no differences": planes(ints_raw),
    }


def main():
    files = sorted((DATA / "hdm05/amc").glob("*.amc"))[::3] + sorted((DATA / "bandai_namco").glob("*.bvh"))[::3]
    totals: dict = {}
    levels = {lvl: [0, 0.0] for lvl in (3, 9, 15, 19, 22)}
    for f in files:
        clip = load_clip(f)
        group = "hdm05" if "hdm05" in str(f) else "bandai"
        plan = plan_encoding(clip, EncoderSettings(keyframes=clip.frame_count))
        lat = plan.lattice
        frames = clip.frame_count
        ints = np.concatenate([lat.rot_ints.reshape(frames, -1), lat.tr_ints.reshape(frames, -1)], axis=1)
        for start, length, keys, ref, ks, rs in chunk_streams(plan, frames):
            for name, data in layouts(ks, ints[start : start + length]).items():
                t = totals.setdefault(name, {"hdm05": 0, "bandai": 0})
                t[group] += len(zstandard.ZstdCompressor(level=9).compress(data))
            data = planes(ks)
            for lvl, acc in levels.items():
                t0 = time.perf_counter()
                acc[0] += len(zstandard.ZstdCompressor(level=lvl).compress(data))
                acc[1] += time.perf_counter() - t0
    base = totals["byte planes, column order, 2nd differences (mocodec)"]
    print(f"{len(files)} clips; bytes after zstd -9 (relative to mocodec's layout)")
    for name, t in totals.items():
        print(f"  {name:55} HDM05 {t['hdm05']:>8,} ({t['hdm05'] / base['hdm05']:.3f})  Bandai {t['bandai']:>8,} ({t['bandai'] / base['bandai']:.3f})")
    print("zstd level: bytes of mocodec's layout, compression time")
    for lvl, (b, s) in levels.items():
        print(f"  level {lvl:>2}: {b:>9,} bytes, {s * 1000:7.1f} ms")


if __name__ == "__main__":
    main()
