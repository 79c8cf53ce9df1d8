"""glTF export: bytes per clip at 0.1, 1 and 10 mm, LINEAR / CUBICSPLINE / auto, plain and
meshopt-compressed, beside the plain per-frame float32 export of the same clips; every file played
in three.js (headless Chromium) for the error the engine reaches, and read by the Khronos
glTF-Validator (docs/engines.md).

    python benchmarks/bench_gltf.py                 # a sample of the dev clips
    python benchmarks/bench_gltf.py --all           # every BVH and AMC dev clip
    python benchmarks/bench_gltf.py --csv out.csv   # one row per file as well

Needs the browser harness (tests/web: `npm ci` there, and chromium) for the three.js and
validator columns; without it, prints the exporter's own (emulated) errors and says so.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from _common import DATA

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "web"))
import threejs  # noqa: E402

from mocodec.codec.engine import engine_error, raw_keys  # noqa: E402
from mocodec.formats.gltf import export_clip, write_gltf  # noqa: E402
from mocodec.formats.load import find_mocap_files, load_clip  # noqa: E402

SETS = {"bandai": "bandai_namco", "hdm05": "hdm05", "cmu": "cmu_bvh"}


def dev_clips(every: int) -> list[tuple[str, Path]]:
    out = []
    for name, folder in SETS.items():
        files = [f for f in find_mocap_files([DATA / folder]) if f.suffix.lower() != ".c3d"]
        out += [(name, f) for f in files[::every]]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help="every dev clip (default: every 4th of each set)")
    ap.add_argument("--bounds", default="0.1,1,10", help="bounds in mm (default: 0.1,1,10)")
    ap.add_argument("--csv", metavar="OUT.csv", help="write one row per file")
    ap.add_argument("--no-meshopt", action="store_true", help="skip the EXT_meshopt_compression variant")
    args = ap.parse_args(argv)
    bounds = [float(b) for b in args.bounds.split(",")]
    clips = dev_clips(1 if args.all else 4)
    compressions = [False] if args.no_meshopt else [False, True]
    if True in compressions:
        try:
            import meshopt  # noqa: F401
        except ImportError:
            print("(meshopt not installed: pip install 'mocodec[meshopt]'; plain files only)")
            compressions = [False]
    reason = threejs.missing()
    if reason:
        print(f"(no browser: {reason}; the errors below are the exporter's emulation of three.js)")
    rows = []
    with tempfile.TemporaryDirectory(prefix="mocodec-bench-gltf-") as d:
        folder = Path(d)
        export_s = 0.0
        for n, (set_name, path) in enumerate(clips):
            t0 = time.perf_counter()
            clip = load_clip(path)
            print(f"[{n + 1}/{len(clips)}] {path.name}: {clip.frame_count} frames", file=sys.stderr)
            raw = raw_keys(clip)
            offsets = clip.skeleton.offsets * clip.unit.metres
            for mo in compressions:
                out = folder / f"{n}-raw-{int(mo)}.glb"
                size, anim = write_gltf(out, raw, clip.name, offsets, meshopt=mo)
                rows.append(dict(set=set_name, clip=clip.name, frames=clip.frame_count, bound="raw",
                                 interpolation="LINEAR", meshopt=mo, file=out, glb_bytes=size, anim_bytes=anim,
                                 emulated_mm=raw.reached_mm, keys=raw.key_count, clip_obj=clip, keys_obj=raw))
            for bound in bounds:
                for interp in ("linear", "cubicspline"):
                    for mo in compressions:
                        out = folder / f"{n}-{bound:g}-{interp}-{int(mo)}.glb"
                        e = export_clip(clip, out, bound, interp, meshopt=mo)
                        rows.append(dict(set=set_name, clip=clip.name, frames=clip.frame_count, bound=bound,
                                         interpolation=e.keys.interpolation, meshopt=mo, file=out,
                                         glb_bytes=e.file_bytes, anim_bytes=e.animation_bytes,
                                         emulated_mm=e.keys.reached_mm, keys=e.keys.key_count, clip_obj=clip,
                                         keys_obj=e.keys))
            export_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        if not reason:
            measure(rows)
        for r in rows:
            r.pop("clip_obj", None), r.pop("keys_obj", None)
        browser_s = time.perf_counter() - t0
    print(f"{len(clips)} clips ({', '.join(f'{k} {sum(1 for s, _ in clips if s == k)}' for k in SETS)}), "
          f"export {export_s:.0f} s" + ("" if reason else f", three.js and validator {browser_s:.0f} s"))
    summarize(rows, bounds, compressions, measured=not reason)
    if args.csv:
        keys = ["set", "clip", "frames", "bound", "interpolation", "meshopt", "glb_bytes", "anim_bytes", "keys",
                "emulated_mm", "threejs_mm", "validator_errors", "validator_warnings"]
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    return 0


def measure(rows) -> None:
    """Play every file in three.js (one browser) and validate it: fills threejs_mm and the counts."""
    for r, s in zip(rows, threejs.sample_iter([r["file"] for r in rows])):
        k = r["keys_obj"]
        J = len(k.names)
        m, p = s.of(range(J + len(k.end_site_parents)))
        r["threejs_mm"] = float(engine_error(r["clip_obj"], None, None, world=(m[:, :J], p)).max())
        if s.console_errors:
            r["validator_warnings"] = r.get("validator_warnings", 0) + len(s.console_errors)
    for r, v in zip(rows, threejs.validate([r["file"] for r in rows])):
        r["validator_errors"] = v["errors"]
        r["validator_warnings"] = r.get("validator_warnings", 0) + v["warnings"]


def summarize(rows, bounds, compressions, measured: bool) -> None:
    err_key = "threejs_mm" if measured else "emulated_mm"
    # auto: per clip, bound and compression, the smaller of linear and cubic
    groups = defaultdict(list)
    for r in rows:
        groups[(r["set"], r["clip"], r["bound"], r["meshopt"])].append(r)
    table = []
    for (set_name, clip, bound, mo), rs in groups.items():
        for r in rs:
            table.append((set_name, bound, mo, r["interpolation"] if bound != "raw" else "raw", r))
        if bound != "raw":
            table.append((set_name, bound, mo, "auto", min(rs, key=lambda r: r["glb_bytes"])))
    print(f"\n{'set':7} {'bound':>6} {'meshopt':>7} {'interp':>11} {'clips':>5} {'.glb bytes':>11} {'anim bytes':>11} "
          f"{'anim/raw':>8} {'worst mm':>9} {'val e+w':>7}")
    for set_name in SETS:
        raw_anim = {mo: sum(r["anim_bytes"] for s, b, m, i, r in table if s == set_name and b == "raw" and m == mo)
                    for mo in compressions}
        for bound in ["raw"] + bounds:
            for mo in compressions:
                for interp in (["raw"] if bound == "raw" else ["LINEAR", "CUBICSPLINE", "auto"]):
                    sel = [r for s, b, m, i, r in table if s == set_name and b == bound and m == mo and i == interp]
                    if not sel:
                        continue
                    glb = sum(r["glb_bytes"] for r in sel)
                    anim = sum(r["anim_bytes"] for r in sel)
                    worst = max(r.get(err_key, float("nan")) for r in sel)
                    val = sum(r.get("validator_errors", 0) + r.get("validator_warnings", 0) for r in sel) if measured else "-"
                    print(f"{set_name:7} {bound!s:>6} {('yes' if mo else 'no'):>7} {interp:>11} {len(sel):>5} {glb:>11,} "
                          f"{anim:>11,} {anim / raw_anim[mo]:>8.3f} {worst:>9.4f} {val!s:>7}")
    print(f"\n(worst mm: the largest error over every joint, end site and frame, {'measured in three.js' if measured else 'emulated'}; "
          "anim/raw: animation bytes against the plain per-frame float32 export of the same clips, same compression; "
          "val e+w: validator errors plus warnings over the files)")


if __name__ == "__main__":
    sys.exit(main())
