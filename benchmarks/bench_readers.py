"""Reader time and peak memory on big and hostile inputs, beside a baseline reader (issue 9).

    python benchmarks/bench_readers.py                                  # this checkout only
    python benchmarks/bench_readers.py --baseline /work/venv/bin/python # and another install

Each case runs in a fresh child process (the given python, so ``--baseline`` measures whatever
mocodec that interpreter imports): the wall time of one read (best of ``--repeat``) and the rise
of the process's peak RSS (``VmHWM``, reset after the imports) above its RSS before the first
read, also as a multiple of the
size of the files read (the AMC and its ASF). A case that exceeds ``--timeout`` seconds, or
``--max-gb`` of address space, is reported as such. Cases:

- ``wide 20k`` / ``wide 100k``: a BVH whose root has 20,000 / 100,000 leaf joints, one frame;
- ``deep 5000``: a BVH chain 5,000 joints deep;
- ``bandai x N MB``: a real Bandai Namco clip with its frames repeated to ``--mb`` megabytes;
- ``hdm05 amc x N MB``: a real HDM05 AMC, frames repeated and renumbered, the same size;
- ``amc frame numbers``: 6 MB of AMC frame-number lines and nothing else (``--hostile``);
- ``amc 20k-bone asf``: a 49 KB AMC read with a 20,000-bone ASF (``--hostile``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import DATA

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
import crafted  # noqa: E402


def child(kind: str, path: str, asf: str | None, repeat: int) -> None:
    """Run in the child: read ``path`` and print {seconds, peak_mb, error} as JSON."""
    from mocodec.codec.errors import MocodecError
    from mocodec.formats.acclaim import read_amc
    from mocodec.formats.bvh import read_bvh

    cap = int(float(os.environ.get("BENCH_MAX_GB", "6")) * 2**30)  # a MemoryError, not the OOM killer
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    before = _reset_peak()
    best, error = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        try:
            read_bvh(path) if kind == "bvh" else read_amc(path, asf=asf)
        except MocodecError as e:
            error = f"{type(e).__name__}: {str(e).replace(path, '<file>')}"[:120]
        except MemoryError:
            error = "MemoryError"
        best = min(best, time.perf_counter() - t)
    peak = _status_kb("VmHWM")
    print(json.dumps({"seconds": best, "peak_mb": (peak - before) / 1024, "error": error}))


def _status_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def _reset_peak() -> int:
    """Reset the peak RSS (VmHWM) to the current RSS (Linux >= 4.0) and return it, in KiB: the
    imports' own peak must not hide the read's."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    return _status_kb("VmRSS")


def measure(python: str, kind: str, path: Path, asf: Path | None, repeat: int, timeout: float, max_gb: float) -> dict:
    cmd = [python, __file__, "--child", kind, str(path), str(asf or ""), str(repeat)]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", BENCH_MAX_GB=str(max_gb))
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"timeout": timeout}
    if run.returncode:
        return {"crash": run.stderr.strip().splitlines()[-1] if run.stderr.strip() else f"exit {run.returncode}"}
    return json.loads(run.stdout.strip().splitlines()[-1])


def cell(r: dict, size: int) -> str:
    if "timeout" in r:
        return f"> {r['timeout']:g} s (stopped)"
    if "crash" in r:
        return "crash: " + r["crash"][:60]
    text = f"{r['seconds']:8.2f} s {r['peak_mb']:8.0f} MB {r['peak_mb'] * 2**20 / size:6.1f}x"
    return text + (f"  ({r['error'][:70]})" if r["error"] else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", metavar="PYTHON", help="also run every case with this interpreter (its mocodec)")
    ap.add_argument("--mb", type=float, default=43.0, help="size of the tiled real clips, MB (default 43)")
    ap.add_argument("--repeat", type=int, default=3, help="reads per case, best time kept (default 3)")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per case before it is stopped (default 120)")
    ap.add_argument("--hostile", action="store_true", help="also the AMC cases that ask a baseline for gigabytes")
    ap.add_argument("--only", metavar="WORD", help="run only the cases whose name contains WORD")
    ap.add_argument("--max-gb", type=float, default=6.0,
                    help="address-space limit of each child, GB: beyond it a read is a MemoryError (default 6)")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, path, asf, repeat = args.child
        child(kind, path, asf or None, int(repeat))
        return 0
    size = int(args.mb * 1e6)
    bandai = DATA / "bandai_namco/dataset-1_walk_normal_001.bvh"
    hdm = DATA / "hdm05/amc/HDM_bk_lieDownFloor_006_120.amc"
    hdm_asf = DATA / "hdm05/asf/HDM_bk.asf"
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)

        def put(name, data):
            (d / name).write_bytes(data)
            return d / name

        cases = [
            ("wide 20k", "bvh", lambda: put("wide20k.bvh", crafted.bvh_wide(20_000)), None),
            ("wide 100k", "bvh", lambda: put("wide100k.bvh", crafted.bvh_wide(100_000)), None),
            ("deep 5000", "bvh", lambda: put("deep5000.bvh", crafted.bvh_deep(5000)), None),
            (f"bandai x {args.mb:g} MB", "bvh", lambda: put("bandai.bvh", crafted.bvh_tiled(bandai.read_bytes(), size)), None),
            (f"hdm05 amc x {args.mb:g} MB", "amc", lambda: put("hdm.amc", crafted.amc_tiled(hdm.read_bytes(), size)), lambda: hdm_asf),
        ]
        if args.hostile:
            cases += [
                ("amc frame numbers 6 MB", "amc", lambda: put("numbers.amc", crafted.amc_frame_numbers_only(6_000_000)), lambda: hdm_asf),
                ("amc 49 KB, 20k-bone asf", "amc", lambda: put("small.amc", crafted.amc_frame_numbers_only(49_000)),
                 lambda: put("star.asf", crafted.asf_star(20_000))),
            ]
        print(f"{'case':28} {'file':>9}  {'this checkout (time, peak RSS rise, x file)':46}" + ("  baseline" if args.baseline else ""))
        for name, kind, make, make_asf in cases:
            if args.only and args.only not in name:
                continue
            path = make()
            asf = make_asf() if make_asf else None
            fsize = path.stat().st_size + (asf.stat().st_size if asf else 0)  # the ASF is read too
            ours = measure(sys.executable, kind, path, asf, args.repeat, args.timeout, args.max_gb)
            line = f"{name:28} {fsize / 1e6:7.2f}MB  {cell(ours, fsize):46}"
            if args.baseline:
                base = measure(args.baseline, kind, path, asf, 1, args.timeout, args.max_gb)
                line += "  " + cell(base, fsize)
            print(line, flush=True)
            path.unlink()
    return 0


if __name__ == "__main__":
    sys.exit(main())
