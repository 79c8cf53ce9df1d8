"""What progressive tiers cost in a file (issue 12; docs/streaming.md): per clip, the bytes of a
tiered clip (10, 1 and 0.1 mm by default) against single-bound files of the same clip: engine
keys at the finest bound alone, and at each tier's bound alone (what a client that wants only
that tier would need), beside mocodec's lattice encoding at the finest bound; and what reading a
coarse tier saves (bytes read, decode time).

    python benchmarks/bench_tiers.py                       # Bandai folder (short clips) + CMU 131_01 (long)
    python benchmarks/bench_tiers.py --tiers 10,1,0.1 --clips 5

Prints measured figures; nothing is asserted. Times are CPU seconds of this process (best of 3).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from _common import DATA
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.tiers import encode_tiers
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip
from mocodec.tools.batch import find_inputs


def clip_bytes(path: Path, name: str) -> int:
    with Archive(path) as a:
        return a.info(name)["bytes"]


def cpu(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def measure(clip, bounds, folder: Path) -> dict:
    tiered = folder / "tiered.mch5"
    write_archive(tiered, [encode_tiers(clip, bounds)], names=["c"], dictionary=False)
    row = {"clip": clip.name, "frames": clip.frame_count, "joints": clip.joint_count, "tiered": clip_bytes(tiered, "c")}
    with Archive(tiered) as a:
        tiers = a.decoder("c").tiers
        _, index, _ = a._dataset("c")
        row["meta_bytes"] = int(index[0, 1])
        row["tier_bytes"] = [int(x) for x in index[1:, 1]]  # each tier's frame, as stored
        row["decode_s"] = [cpu(lambda k=k: Archive(tiered).decode("c", tier=k)) for k in range(len(bounds))]
    row["keys"] = [t["keys"] for t in tiers]
    row["single"] = []
    for b in bounds:  # one tier at that bound: what a file holding only it costs
        one = folder / f"single-{b:g}.mch5"
        write_archive(one, [encode_tiers(clip, (b,))], names=["c"], dictionary=False)
        row["single"].append(clip_bytes(one, "c"))
    lattice = folder / "lattice.mch5"
    write_archive(lattice, [encode(clip, EncoderSettings(max_error_mm=min(bounds)))], names=["c"], dictionary=False)
    row["lattice"] = clip_bytes(lattice, "c")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tiers", default="10,1,0.1", help="tier bounds in mm, coarse first (default: 10,1,0.1)")
    ap.add_argument("--clips", type=int, default=8, help="short clips from the Bandai folder (default: 8)")
    args = ap.parse_args(argv)
    bounds = tuple(float(x) for x in args.tiers.split(","))
    short = find_inputs([DATA / "bandai_namco"])[: args.clips]
    long = [DATA / "cmu_bvh" / "131_01.bvh"]
    print(f"tiers {', '.join(f'{b:g}' for b in bounds)} mm; bytes are the clip's frames in the file (no dictionary)")
    head = (f"{'clip':34} {'frames':>6} {'tiered':>8} {'single ' + format(bounds[-1], 'g'):>10} {'cost':>6}  "
            + " ".join(f"{'tier ' + str(k):>8}" for k in range(len(bounds)))
            + "  " + " ".join(f"{'alone ' + format(b, 'g'):>9}" for b in bounds) + f" {'lattice':>8}  decode tier 0 / finest")
    for label, files in (("short clips (Bandai, 30 Hz)", short), ("one long clip (CMU 131_01, 120 Hz)", long)):
        print(f"\n{label}\n{head}")
        total = {"tiered": 0, "finest": 0, "lattice": 0}
        with tempfile.TemporaryDirectory() as tmp:
            for path in files:
                row = measure(load_clip(path), bounds, Path(tmp))
                cum = [row["meta_bytes"] + sum(row["tier_bytes"][: k + 1]) for k in range(len(bounds))]
                total["tiered"] += row["tiered"]
                total["finest"] += row["single"][-1]
                total["lattice"] += row["lattice"]
                print(f"{row['clip'][:34]:34} {row['frames']:>6} {row['tiered']:>8,} {row['single'][-1]:>10,} "
                      f"{row['tiered'] / row['single'][-1]:>5.2f}x  " + " ".join(f"{c:>8,}" for c in cum) + "  "
                      + " ".join(f"{s:>9,}" for s in row["single"]) + f" {row['lattice']:>8,}  "
                      f"{row['decode_s'][0] * 1000:.1f} / {row['decode_s'][-1] * 1000:.1f} ms")
                sys.stdout.flush()
        print(f"{'total':34} {'':>6} {total['tiered']:>8,} {total['finest']:>10,} {total['tiered'] / total['finest']:>5.2f}x"
              f"  (lattice at {bounds[-1]:g} mm: {total['lattice']:,})")
    print("\ntier k: bytes a reader of tier k reads (the metadata and tiers 0..k); alone b: a file holding only a tier at b;"
          "\ncost: the tiered clip against the single-bound file at its finest bound")
    return 0


if __name__ == "__main__":
    sys.exit(main())
