"""Encode speed on folders of short clips (issue 13): ACL 2.1's own compressor beside mocodec's
encoder, on the same clips, in the same run, one core, at several bounds.

    python benchmarks/bench_encode_speed.py                       # HDM05 and Bandai, 0.01 0.1 1 10 mm
    python benchmarks/bench_encode_speed.py --bounds 0.1 --sets bandai --limit 10

Per clip, one after the other (so both see the same machine at the same moment): ACL's
compressor (`../shared/tools/acl`) on the clip converted to its raw format beforehand (its own
converters; not timed; a bound of B mm is ACL's ``error_threshold`` B / 10 cm), then `encode` on
the clip already read. Columns, in frames per second (total frames over total time):

- ``ACL``: ACL's ``compression_time`` from its stats (the compression call alone, wall time);
- ``ours``: the `encode` call alone (plan, bytes, the decode check), wall time, and ``ours CPU``
  its process CPU time (steadier than wall time on a loaded machine);
- ``ours/ACL``: ``ours`` over ``ACL``; 1 or more meets issue 13's target;
- ``command``: the whole ``mocodec encode FOLDER out.mch5 --max-error B --jobs 1`` (Python start,
  reading, encoding, writing the archive), wall time.

Sizes: ACL's ``compressed_size`` and the bytes of our clips (their zstd frames), and the command's
file. Both are held to the bound on their own metric: ACL on its shell, mocodec on ACL's shell and
every joint's and end site's world position. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import DATA  # sets one BLAS thread before numpy loads

from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.formats.load import load_clip

ACL = DATA.parent / "tools" / "acl"
SETS = {"hdm05": DATA / "hdm05" / "amc", "bandai": DATA / "bandai_namco"}


def clip_files(name: str) -> list[Path]:
    return sorted(SETS[name].glob("*.amc" if name == "hdm05" else "*.bvh"))


def convert(path: Path, out: Path) -> str:
    """ACL's raw clip for ``path`` (its own converters), as text."""
    if path.suffix.lower() == ".amc":
        actor = path.name.split("_")[1]
        cmd = [sys.executable, str(ACL / "amc_to_acl.py"), str(DATA / "hdm05" / "asf" / f"HDM_{actor}.asf"), str(path), str(out)]
    else:
        cmd = [sys.executable, str(ACL / "bvh_to_acl.py"), str(path), str(out)]
    subprocess.run(cmd, check=True, capture_output=True)
    return out.read_text()


def with_threshold(raw: str, cm: float) -> str:
    """The raw clip with a ``settings`` block (ACL's README: between ``clip`` and ``bones``)."""
    i = raw.index("\nbones =")
    return raw[:i] + f"\nsettings =\n{{\n\terror_threshold = {cm!r}\n}}\n" + raw[i:]


def run_acl(sjson: Path, stats: Path) -> tuple[float, int]:
    """ACL's ``(compression_time s, compressed_size bytes)`` for one raw clip."""
    subprocess.run([str(ACL / "acl_compressor"), f"-acl={sjson}", f"-stats={stats}"], check=True, capture_output=True)
    text = stats.read_text()
    seconds = float(re.search(r"compression_time = ([0-9.eE+-]+)", text).group(1))
    size = int(re.search(r"compressed_size = (\d+)", text).group(1))
    return seconds, size


def run_command(files: list[Path], bound: float, out: Path) -> tuple[float, int]:
    """Wall time and file size of ``mocodec encode`` on ``files``, one core."""
    cmd = [sys.executable, "-m", "mocodec.tools.cli", "encode", *map(str, files), str(out), "--max-error", f"{bound}mm",
           "--jobs", "1"]
    out.unlink(missing_ok=True)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t, out.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bounds", default="0.01,0.1,1,10", help="bounds in mm, comma-separated (default: 0.01,0.1,1,10)")
    ap.add_argument("--sets", default="hdm05,bandai", help="clip sets, comma-separated: hdm05, bandai (default: both)")
    ap.add_argument("--limit", type=int, default=None, help="only the first N clips of each set (default: all)")
    ap.add_argument("--no-command", action="store_true", help="skip timing the whole mocodec encode command (default: time it)")
    args = ap.parse_args()
    if not (ACL / "acl_compressor").exists():
        raise SystemExit(f"ACL's compressor is not at {ACL / 'acl_compressor'} (../shared/tools/acl beside the repository)")
    bounds = [float(b) for b in args.bounds.split(",")]
    print(f"{'set':7} {'bound mm':>8} {'clips':>5} {'frames':>7} | {'ACL f/s':>8} {'ours f/s':>9} {'ours CPU':>9} "
          f"{'ours/ACL':>8} | {'command f/s':>11} | {'ACL bytes':>10} {'ours bytes':>10} {'file bytes':>10}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for name in args.sets.split(","):
            files = clip_files(name)[: args.limit]
            raws = [convert(f, d / f"{f.stem}.acl.sjson") for f in files]
            clips = [load_clip(f) for f in files]
            frames = sum(c.frame_count for c in clips)
            for bound in bounds:
                acl_s = ours_s = ours_cpu = 0.0
                acl_bytes = ours_bytes = 0
                settings = EncoderSettings(max_error_mm=bound)
                for i, (raw, clip) in enumerate(zip(raws, clips)):
                    sjson = d / f"c{i}.acl.sjson"
                    sjson.write_text(with_threshold(raw, bound / 10.0))
                    s, size = run_acl(sjson, d / "stats.sjson")
                    acl_s, acl_bytes = acl_s + s, acl_bytes + size
                    t, c = time.perf_counter(), time.process_time()
                    enc = encode(clip, settings)
                    ours_s += time.perf_counter() - t
                    ours_cpu += time.process_time() - c
                    ours_bytes += enc.size
                if args.no_command:
                    command, file_bytes = f"{'-':>11}", f"{'-':>10}"
                else:
                    seconds, size = run_command(files, bound, d / "out.mch5")
                    command, file_bytes = f"{frames / seconds:>11,.0f}", f"{size:>10,}"
                print(f"{name:7} {bound:>8g} {len(clips):>5} {frames:>7,} | {frames / acl_s:>8,.0f} {frames / ours_s:>9,.0f} "
                      f"{frames / ours_cpu:>9,.0f} {acl_s / ours_s:>8.2f} | {command} | {acl_bytes:>10,} {ours_bytes:>10,} "
                      f"{file_bytes}", flush=True)
    print("f/s: frames per second, one core. ACL: its compression_time (wall); ours: the encode call (wall; CPU: its "
          "process CPU time); ours/ACL: ours over ACL (>= 1 meets the target); command: mocodec encode ... --jobs 1 (wall).")


if __name__ == "__main__":
    main()
