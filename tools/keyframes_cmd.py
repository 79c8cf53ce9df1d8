"""`mocodec keyframes` and `mocodec keyframes-eval`: choose keyframes, measure what they cost."""

from __future__ import annotations

import csv
import io
import json
import time

import numpy as np

from ..codec.errors import InvalidParameterError, MocodecError
from ..codec.keyframes import METHODS, select_keyframes
from ..codec.metrics import pose_error, world_points
from ..codec.spline import reconstruct
from ..formats.atomic import atomic_writer
from ..formats.load import find_mocap_files, load_clip
from .inputs import add_input_options, read_input
from .parallel import run_tasks

__all__ = ["keyframe_count", "evaluate", "cmd_keyframes", "cmd_keyframes_eval", "EVAL_COUNTS"]

# what keyframes-eval measures: a fixed 5 keys, then 2 %, 5 % and 10 % of the frames
EVAL_COUNTS = ("5", "2%", "5%", "10%")


def keyframe_count(frames: int, count: int | None = None, ratio: float | None = None) -> int:
    """Keys for a clip of ``frames``: ``count``, or ``ratio`` of the frames (at least 2)."""
    if count is not None:
        return int(count)
    if ratio is None:
        raise InvalidParameterError("give a keyframe count or a ratio")
    if not (0 < ratio <= 1):
        raise InvalidParameterError(f"keyframe ratio must be in (0, 1], got {ratio!r}")
    return max(2, int(round(ratio * frames)))


def _spec_count(frames: int, spec: str) -> int:
    if spec.endswith("%"):
        return min(frames, keyframe_count(frames, ratio=float(spec[:-1]) / 100.0))
    return min(frames, int(spec))


def evaluate(clip, count: int, method: str) -> dict:
    """Select, rebuild from keys alone, measure: a JSON-ready row and the `PoseError`."""
    details: dict = {}
    t = time.perf_counter()
    keys = select_keyframes(clip, count, method, details=details)
    seconds = time.perf_counter() - t
    rot, tr = reconstruct(clip.rotations, clip.translations, keys)
    err = pose_error(clip, rot, tr)
    row = {
        "clip": clip.name,
        "frames": clip.frame_count,
        "method": method,
        "count": int(keys.size),
        "keyframes": keys.tolist(),
        "seconds": seconds,
        **err.to_dict(),
        **{k: v for k, v in details.items() if k != "note"},
    }
    return row, err


def cmd_keyframes(args) -> int:
    clip = read_input(args, args.file)
    count = keyframe_count(clip.frame_count, args.count, args.ratio)
    row, err = evaluate(clip, count, args.method)
    if args.png:
        from .plots import keyframe_figure, save_figure

        points = world_points(clip.skeleton, clip.rotations, clip.translations)
        title = f"{clip.name}: {row['count']} keyframes ({args.method}), joint+end-site max {err.max_mm:.1f} mm"
        save_figure(keyframe_figure(clip, points, np.array(row["keyframes"]), err.per_frame_mm, title), args.png)
    if args.json:
        print(json.dumps(row, indent=2))
        return 0
    print(f"{clip.name}: {row['count']} of {clip.frame_count} frames by {args.method} in {row['seconds']:.3f} s"
          + (f" (PCA kept {row['pca_dims']} dimensions)" if "pca_dims" in row else ""))
    print("keyframes: " + " ".join(map(str, row["keyframes"])))
    print(f"rebuilt from keyframes alone: joint+end-site position max {err.max_mm:.3f} mm ({err.worst_joint}, frame "
          f"{err.worst_frame}), mean {err.mean_mm:.3f} mm; local rotation max {err.max_rotation_deg:.3f} deg")
    if args.png:
        print(f"wrote {args.png}")
    return 0


def _eval_clip(task):
    path, opts, methods, specs = task
    try:
        clip = load_clip(path, **opts)
    except MocodecError as e:
        return {"path": str(path), "error": str(e)}
    rows = []
    for spec in specs:
        count = _spec_count(clip.frame_count, spec)
        if count < 2:
            continue
        for m in methods:
            row, _ = evaluate(clip, count, m)
            row["spec"] = spec
            row["path"] = str(path)
            del row["keyframes"]
            rows.append(row)
    return {"path": str(path), "rows": rows}


COLUMNS = ["clip", "frames", "spec", "count", "method", "max_mm", "mean_mm", "max_rotation_deg", "seconds", "pca_dims"]


def summarize(rows: list[dict], methods, specs) -> list[dict]:
    """Per count and method: mean over clips of max and mean error, total time, and wins."""
    out = []
    for spec in specs:
        sub = [r for r in rows if r["spec"] == spec]
        clips = sorted({r["clip"] for r in sub})
        best = {c: min(r["max_mm"] for r in sub if r["clip"] == c) for c in clips}
        for m in methods:
            mine = [r for r in sub if r["method"] == m]
            if not mine:
                continue
            out.append({
                "spec": spec,
                "method": m,
                "clips": len(mine),
                "mean_of_max_mm": float(np.mean([r["max_mm"] for r in mine])),
                "median_of_max_mm": float(np.median([r["max_mm"] for r in mine])),
                "mean_of_mean_mm": float(np.mean([r["mean_mm"] for r in mine])),
                "seconds": float(sum(r["seconds"] for r in mine)),
                "wins": int(sum(1 for r in mine if r["max_mm"] <= best[r["clip"]] * (1 + 1e-9))),
            })
    return out


SUMMARY_CAPTION = ("errors: world position of every joint and end site, mm (per clip its max, then the mean and median "
                   "over clips; 'mean mm': over frames and points)")


def format_summary(summary: list[dict]) -> str:
    lines = [SUMMARY_CAPTION,f"{'count':>6} {'method':>11} {'clips':>5} {'mean max mm':>12} {'median max':>11} {'mean mm':>9} {'time s':>8} {'wins':>5}"]
    for s in summary:
        lines.append(f"{s['spec']:>6} {s['method']:>11} {s['clips']:>5} {s['mean_of_max_mm']:>12.2f} {s['median_of_max_mm']:>11.2f} "
                     f"{s['mean_of_mean_mm']:>9.3f} {s['seconds']:>8.2f} {s['wins']:>5}")
    return "\n".join(lines)


def cmd_keyframes_eval(args) -> int:
    files = find_mocap_files(args.paths)
    if not files:
        raise InvalidParameterError("no BVH or AMC files found in " + ", ".join(map(str, args.paths)))
    methods = args.method or list(METHODS)
    opts = {"asf": args.asf, "fps": args.fps, "units": args.units}
    tasks = [(f, opts, methods, EVAL_COUNTS) for f in files]
    results, interrupted = run_tasks(_eval_clip, tasks, jobs=args.jobs, desc="keyframes-eval")
    rows, skipped = [], []
    for res in results:
        if res is None:
            continue
        if "error" in res:
            skipped.append(res)
        else:
            rows.extend(res["rows"])
    summary = summarize(rows, methods, EVAL_COUNTS)
    if args.csv:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS + ["path"], extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        with atomic_writer(args.csv) as f:
            f.write(buf.getvalue())
    if args.plot:
        _eval_plot(summary, methods, args.plot)
    if args.json:
        print(json.dumps({"rows": rows, "summary": summary, "skipped": skipped, "interrupted": interrupted}, indent=2))
    else:
        print(format_summary(summary))
        for s in skipped:
            print(f"skipped {s['path']}: {s['error']}")
        done = len({r['path'] for r in rows})
        print(f"{done} clips measured, {len(skipped)} skipped" + (" (interrupted: partial results)" if interrupted else ""))
    return 130 if interrupted else 0


def _eval_plot(summary, methods, path) -> None:
    from .plots import require_matplotlib, save_figure

    plt = require_matplotlib()
    fig, ax = plt.subplots(figsize=(7, 4))
    specs = list(EVAL_COUNTS)
    x = np.arange(len(specs))
    width = 0.8 / max(1, len(methods))
    for n, m in enumerate(methods):
        vals = [next((s["mean_of_max_mm"] for s in summary if s["spec"] == sp and s["method"] == m), np.nan) for sp in specs]
        ax.bar(x + n * width, vals, width, label=m)
    ax.set_xticks(x + width * (len(methods) - 1) / 2, [f"{s} keys" for s in specs])
    ax.set_yscale("log")
    ax.set_ylabel("max joint+end-site position error, mean over clips (mm)")
    ax.legend(fontsize=8)
    ax.set_title("Keyframes alone: reconstruction error by method")
    save_figure(fig, path)


def add_parsers(sub) -> None:
    p = sub.add_parser("keyframes", help="choose keyframes and measure the motion rebuilt from them alone",
                       description="Choose keyframes of a clip, rebuild the motion from them alone with mocodec's "
                                   "spline, and print the frames and the error.")
    p.add_argument("file", metavar="FILE", help="BVH or AMC file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--count", type=int, metavar="N", help="number of keyframes, first and last frame included (>= 2)")
    g.add_argument("--ratio", type=float, metavar="R", help="keyframes as a fraction of the frames, e.g. 0.05 (at least 2)")
    p.add_argument("--method", choices=METHODS, default="greedy",
                   help="selection method (default: greedy); lri is the paper's, cartesian its baseline")
    p.add_argument("--png", metavar="OUT", help="draw the keyframe poses as stick figures over a plot of error over time (.png or .svg)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_input_options(p)
    p.set_defaults(run=cmd_keyframes)

    p = sub.add_parser("keyframes-eval", help="compare keyframe methods over folders of clips",
                       description="For 5 keys and 2 %%, 5 %% and 10 %% of the frames, and every method: error of the "
                                   "motion rebuilt from keyframes alone (mean and max, mm) and time, per clip and in total.")
    p.add_argument("paths", nargs="+", metavar="PATH", help="BVH/AMC files or folders (searched recursively)")
    p.add_argument("--method", action="append", choices=METHODS, help="only this method (repeatable; default: all)")
    p.add_argument("--csv", metavar="OUT.csv", help="write one row per clip, count and method")
    p.add_argument("--plot", metavar="OUT.png", help="bar chart of the mean of max error per method and count")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_input_options(p)
    p.set_defaults(run=cmd_keyframes_eval)
