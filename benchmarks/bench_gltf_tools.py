"""mocodec's glTF export against the tools engine people use today, on the same clips, every file
scored by the same three.js harness (headless Chromium) against the source clip.

    (cd benchmarks/gltf_tools && npm ci)            # gltfpack 1.3.0, @gltf-transform/cli 4.5.1
    python benchmarks/bench_gltf_tools.py           # a sample of the dev clips
    python benchmarks/bench_gltf_tools.py --all --plot docs/figures/gltf_tools.png

The other tools get the plain per-frame float32 glTF of each clip (mocodec's `raw_keys` export:
the skeleton, the bone mesh, one LINEAR key per frame) and run as engine developers run them:
gltfpack at the source rate (``-af 0``) plain, ``-c`` and ``-cc``, and at its default 30 Hz;
glTF-Transform ``resample`` at its default tolerance and at 1e-3. Errors: ACL's shell metric and
joint and end-site positions, the worst over every frame, as three.js computes the motion.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from _common import DATA  # noqa: F401  (one core, the data folder)
from bench_gltf import SETS, dev_clips

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "web"))
import threejs  # noqa: E402

from mocodec.codec.engine import engine_error, raw_keys  # noqa: E402
from mocodec.formats.gltf import export_clip, read_gltf, write_gltf  # noqa: E402
from mocodec.formats.load import load_clip  # noqa: E402

TOOLS = Path(__file__).resolve().parent / "gltf_tools" / "node_modules" / ".bin"
OTHERS = {
    "gltfpack -af 0": ["gltfpack", "-af", "0"],
    "gltfpack -af 0 -c": ["gltfpack", "-af", "0", "-c"],
    "gltfpack -af 0 -cc": ["gltfpack", "-af", "0", "-cc"],
    "gltfpack (30 Hz) -c": ["gltfpack", "-c"],
    "gltf-transform resample": ["gltf-transform", "resample"],
    "gltf-transform resample 1e-3": ["gltf-transform", "resample", "--tolerance", "1e-3"],
}


def run_tool(argv, src: Path, out: Path) -> None:
    exe = TOOLS / argv[0]
    if argv[0] == "gltfpack":
        cmd = [str(exe), "-i", str(src), "-o", str(out), "-kn", *argv[1:]]  # -kn: keep end-site nodes
    else:
        cmd = [str(exe), argv[1], str(src), str(out), *argv[2:]]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if run.returncode != 0 or not out.exists():
        raise RuntimeError(f"{' '.join(cmd)} failed: {(run.stderr or run.stdout).strip()[-500:]}")


def animation_bytes(path: Path) -> int:
    """Bytes of the views animation samplers read, as stored (compressed ones compressed)."""
    doc, _ = read_gltf(path)
    views = set()
    for anim in doc.get("animations", []):
        for s in anim["samplers"]:
            for a in (s["input"], s["output"]):
                views.add(doc["accessors"][a]["bufferView"])
    total = 0
    for v in views:
        view = doc["bufferViews"][v]
        total += view.get("extensions", {}).get("EXT_meshopt_compression", {}).get("byteLength", view["byteLength"])
    return total


def three_js_name(name: str) -> str:
    """The node name three.js's GLTFLoader gives (PropertyBinding.sanitizeNodeName)."""
    return re.sub(r"[\[\]\.:/]", "", re.sub(r"\s", "_", name))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help="every dev clip (default: every 4th of each set)")
    ap.add_argument("--bounds", default="0.1,1,10", help="mocodec's bounds in mm (default: 0.1,1,10)")
    ap.add_argument("--plot", metavar="OUT.png", help="animation bytes against the error reached, per set")
    ap.add_argument("--limit", type=int, default=None, metavar="N", help="only the first N clips of each set")
    args = ap.parse_args(argv)
    reason = threejs.missing()
    if reason:
        print(f"needs the browser harness: {reason}")
        return 1
    if not (TOOLS / "gltfpack").exists() or not (TOOLS / "gltf-transform").exists():
        print(f"needs the tools: (cd {TOOLS.parents[1]} && npm ci)")
        return 1
    bounds = [float(b) for b in args.bounds.split(",")]
    clips = dev_clips(1 if args.all else 4)
    if args.limit:
        clips = [c for s in SETS for c in [c for c in clips if c[0] == s][: args.limit]]
    rows, t0 = [], time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mocodec-gltf-tools-") as d:
        folder = Path(d)
        jobs = []  # (row, clip)
        for n, (set_name, path) in enumerate(clips):
            clip = load_clip(path)
            print(f"[{n + 1}/{len(clips)}] {path.name}: {clip.frame_count} frames", file=sys.stderr)
            raw = folder / f"{n}-source.glb"
            write_gltf(raw, raw_keys(clip), clip.name, clip.skeleton.offsets * clip.unit.metres)
            jobs.append((dict(set=set_name, clip=clip.name, setting="source (per-frame float32)", file=raw), clip))
            for label, argv_ in OTHERS.items():
                out = folder / f"{n}-{re.sub(r'[^a-z0-9]+', '_', label)}.glb"
                run_tool(argv_, raw, out)
                jobs.append((dict(set=set_name, clip=clip.name, setting=label, file=out), clip))
            for bound in bounds:
                for mo in (False, True):
                    out = folder / f"{n}-mocodec-{bound:g}-{int(mo)}.glb"
                    export_clip(clip, out, bound, "auto", meshopt=mo)
                    jobs.append((dict(set=set_name, clip=clip.name, setting=f"mocodec {bound:g} mm" + (" --meshopt" if mo else ""),
                                      file=out), clip))
        rates = {r["file"]: (c.fps, c.frame_count) for r, c in jobs}
        for (row, clip), s in zip(jobs, threejs.sample_iter([r["file"] for r, _ in jobs], rates=rates)):
            sk = clip.skeleton
            names = list(sk.names) + [f"{sk.names[p]}_end" for p in sk.end_site_parents]
            col = {}
            for i, nm in enumerate(s.names):
                col.setdefault(nm, i)
            idx = [col[three_js_name(nm)] for nm in names]
            J = clip.joint_count
            err = engine_error(clip, None, None, world=(s.matrices[:, idx[:J]], s.positions[:, idx]))
            row.update(file_bytes=row["file"].stat().st_size, anim_bytes=animation_bytes(row["file"]),
                       max_mm=float(err.max()), console=len(s.console_errors))
            rows.append(row)
    print(f"{len(clips)} clips, {time.perf_counter() - t0:.0f} s")
    table = summarize(rows)
    if args.plot:
        plot(table, args.plot)
    return 0


def summarize(rows):
    groups = defaultdict(list)
    for r in rows:
        groups[(r["set"], r["setting"])].append(r)
    table = []
    print(f"\n{'set':7} {'setting':32} {'clips':>5} {'.glb bytes':>11} {'anim bytes':>11} {'worst mm':>9} {'median mm':>9}")
    for set_name in SETS:
        for (s, setting), rs in groups.items():
            if s != set_name:
                continue
            worst = max(r["max_mm"] for r in rs)
            med = float(np.median([r["max_mm"] for r in rs]))
            glb, anim = sum(r["file_bytes"] for r in rs), sum(r["anim_bytes"] for r in rs)
            table.append((set_name, setting, anim, worst))
            print(f"{set_name:7} {setting:32} {len(rs):>5} {glb:>11,} {anim:>11,} {worst:>9.4f} {med:>9.4f}")
    print("\n(worst/median mm: of each clip's largest error over joints, end sites and frames, measured in three.js)")
    return table


def plot(table, path) -> None:
    from mocodec.tools.plots import require_matplotlib, save_figure

    plt = require_matplotlib()
    sets = [s for s in SETS if any(t[0] == s for t in table)]
    fig, axes = plt.subplots(1, len(sets), figsize=(5 * len(sets), 4), squeeze=False)
    for ax, set_name in zip(axes[0], sets):
        for s, setting, anim, worst in table:
            if s != set_name or setting.startswith("source"):
                continue
            ours = setting.startswith("mocodec")
            ax.scatter([max(worst, 1e-4)], [anim], marker="o" if ours else "s",
                       color=("tab:blue" if "meshopt" not in setting else "tab:green") if ours else "tab:red")
            ax.annotate(setting.replace("mocodec ", ""), (max(worst, 1e-4), anim), fontsize=6,
                        xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("worst error in three.js (mm)")
        ax.set_ylabel("animation bytes")
        ax.set_title(f"{set_name}: mocodec (blue, green: --meshopt) and others (red)", fontsize=8)
    save_figure(fig, path)


if __name__ == "__main__":
    if shutil.which("node") is None:
        print("needs node")
        sys.exit(1)
    sys.exit(main())
