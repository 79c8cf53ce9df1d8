"""`mocodec report`: reconstruction error against compression ratio, with baselines, on real clips.

For every clip and every setting: encode, decode, measure. Sizes against raw float32 (7 floats
per joint per frame), ACL's 10-float basis, the source file, and the source file compressed
with gzip -9, xz -9 and zstd -19; ACL 2.1's own bytes and error where ``../shared/anchors`` has
the clip, or for any clip by running ACL's compressor (``--acl PATH``). Errors: world positions
of joints and end sites (max, RMS), ACL's shell metric (max, 99th percentile, fraction of
bone-frames over the bound), local rotations, and joint velocities.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import lzma
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zstandard

from ..codec.encoder import DEFAULT_METHOD, EncoderSettings, encode
from ..codec.errors import InvalidParameterError, MocodecError
from ..codec.keyframes import METHODS
from ..codec.metrics import bound_errors, world_points
from ..codec import quat
from ..formats.atomic import atomic_writer
from ..formats.container import Archive, write_archive
from ..formats.load import find_mocap_files, load_clip
from .inputs import add_input_options
from .parallel import run_tasks

__all__ = ["measure_clip", "report_rows", "format_rows", "plot_report", "add_parser", "find_anchors", "acl_table", "run_acl",
           "ACL_ERROR"]

SUMMARY = ["clip", "max_error_mm", "method", "keyframe_ratio", "bytes", "ratio", "ratio_vs_xz", "acl_bytes",
           "shell_max_mm", "shell_over_fraction", "max_mm", "rms_mm", "max_velocity_mm_s", "encode_s", "decode_s"]
COLUMNS = ["clip", "path", "frames", "joints", "fps", "max_error_mm", "method", "keyframe_ratio", "residuals",
           "stored_residuals", "bytes", "file_bytes", "keyframes", "raw7_bytes", "raw10_bytes", "source_bytes", "gzip_bytes", "xz_bytes",
           "zstd_bytes", "ratio", "ratio_acl_basis", "ratio_vs_source", "ratio_vs_gzip", "ratio_vs_xz", "ratio_vs_zstd",
           "acl_bytes", "acl_max_error_mm", "acl_source", "max_mm", "rms_mm", "shell_max_mm", "shell_p99_mm", "shell_over_fraction",
           "max_rotation_deg", "max_velocity_mm_s", "rms_velocity_mm_s", "encode_s", "decode_s"]


def find_anchors(start: Path | None = None) -> Path | None:
    """``shared/anchors`` beside the repository or the working folder, or $MOCODEC_ANCHORS."""
    env = os.environ.get("MOCODEC_ANCHORS")
    if env:
        return Path(env)
    for base in [Path.cwd(), *Path.cwd().parents, Path(__file__).resolve().parents[1]]:
        for cand in (base / "shared" / "anchors", base.parent / "shared" / "anchors"):
            if (cand / "acl_2.1_default.csv").exists():
                return cand
    return None


def acl_table(anchors: Path | None) -> dict:
    """ACL's rows by clip name: {name: {precision_mm: (bytes, max_error_mm)}}."""
    out: dict = {}
    if anchors is None:
        return out
    sweep = anchors / "acl_2.1_precision_sweep.csv"
    if sweep.exists():
        with open(sweep, newline="") as f:
            for r in csv.DictReader(f):
                name = r["clip"].rsplit("/", 1)[-1]
                out.setdefault(name, {})[round(float(r["precision_cm"]) * 10, 6)] = (int(r["compressed_size"]), float(r["max_error_cm"]) * 10)
    default = anchors / "acl_2.1_default.csv"
    if default.exists():
        with open(default, newline="") as f:
            for r in csv.DictReader(f):
                name = r["clip"].rsplit("/", 1)[-1]
                out.setdefault(name, {})[0.1] = (int(r["acl_compressed_bytes"]), float(r["acl_max_error_cm"]) * 10)
    return out


# What ACL's error column is: ACL's compressor reports its own error and writes no decompressed
# motion, so our metric cannot be run on ACL's output.
ACL_ERROR = ("ACL's max error is ACL's own report (its shell metric, virtual vertices 3 cm along each bone; "
             "its compressor writes no decompressed motion, so mocodec's metric cannot be run on it)")


def run_acl(compressor, path: Path, clip, bounds_mm, shell_mm: float = 30.0, asf=None) -> dict:
    """ACL's compressed bytes and its own max error at each bound: ``{bound_mm: (bytes,
    max_error_mm)}``, from ACL's command-line compressor ``compressor`` and the BVH and ASF/AMC
    converters beside it (``bvh_to_acl.py``, ``amc_to_acl.py``; see their README). The clip is
    converted once, in centimetres (ACL's unit), and compressed at every bound."""
    tool = Path(compressor)
    path = Path(path)
    amc = path.suffix.lower() == ".amc"
    converter = tool.parent / ("amc_to_acl.py" if amc else "bvh_to_acl.py")
    if not tool.is_file() or not converter.is_file():
        raise InvalidParameterError(f"--acl {tool}: needs ACL's acl_compressor with {converter.name} beside it "
                                    f"(as ../shared/tools/acl/ has them)")
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        raw = Path(d) / "clip.acl.sjson"
        scale = ["--scale", repr(clip.unit.metres * 100.0), "--vertex-distance", repr(shell_mm / 10.0)]
        if amc:
            from ..formats.acclaim import find_asf

            argv = [str(asf or find_asf(path)), str(path), str(raw), "--fps", repr(clip.fps)]
        else:
            argv = [str(path), str(raw)]
        _run([sys.executable, str(converter), *argv, *scale], f"{converter.name} on {path}")
        text = raw.read_text()
        head, bones = text.split("\nbones =", 1)
        for bound in bounds_mm:
            sjson = Path(d) / f"at_{len(out)}.acl.sjson"
            sjson.write_text(f"{head}\nsettings =\n{{\n\terror_threshold = {bound / 10.0!r}\n}}\n\nbones ={bones}")
            stats = Path(d) / "stats.sjson"
            _run([str(tool), f"-acl={sjson}", f"-stats={stats}"], f"ACL's compressor on {path}")
            found = {k: re.search(rf"\b{k} = ([0-9.eE+-]+)", stats.read_text()) for k in ("compressed_size", "max_error")}
            if not all(found.values()):
                raise InvalidParameterError(f"{tool}: its statistics for {path} hold no compressed_size and max_error")
            out[bound] = (int(found["compressed_size"].group(1)), float(found["max_error"].group(1)) * 10.0)
    return out


def _run(argv: list, what: str) -> None:
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise InvalidParameterError(f"{what}: could not run ({e})") from None
    if done.returncode:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no message"]
        raise InvalidParameterError(f"{what}: failed (exit {done.returncode}: {tail[0][:200]})")


def _source_bytes(path: Path, clip) -> bytes:
    """The bytes a user would archive for this clip: the file, plus its ASF for an AMC."""
    data = path.read_bytes()
    if path.suffix.lower() == ".amc":
        from ..formats.acclaim import find_asf

        try:
            data += find_asf(path).read_bytes()
        except MocodecError:
            pass
    return data


def _velocity_error(clip, back) -> tuple[float, float]:
    a = world_points(clip.skeleton, clip.rotations, clip.translations)
    b = world_points(back.skeleton, back.rotations, back.translations)
    if clip.frame_count < 2:
        return 0.0, 0.0
    dv = np.linalg.norm(np.diff(a - b, axis=0), axis=-1) * clip.fps * clip.unit.mm
    return float(dv.max()), float(np.sqrt((dv**2).mean()))


def measure_clip(task) -> dict:
    """Every setting for one clip (a picklable task for `run_tasks`): ``(path, reader options,
    settings, ACL's published figures by clip name[, ACL's compressor to run, or None])``."""
    path, opts, settings_list, acl, *rest = task
    compressor = rest[0] if rest else None
    path = Path(path)
    try:
        clip = load_clip(path, **opts)
        source = _source_bytes(path, clip)
    except (MocodecError, OSError) as e:
        return {"path": str(path), "error": str(e)}
    baselines = {
        "gzip_bytes": len(gzip.compress(source, compresslevel=9, mtime=0)),
        "xz_bytes": len(lzma.compress(source, preset=9)),
        "zstd_bytes": len(zstandard.ZstdCompressor(level=19).compress(source)),
    }
    raw7 = clip.frame_count * clip.joint_count * 7 * 4
    raw10 = clip.frame_count * clip.joint_count * 10 * 4
    rows, failed = [], []
    anchors, acl_source = acl.get(clip.name, {}), "anchors"
    if compressor is not None:
        try:
            anchors = run_acl(compressor, path, clip, sorted({s["max_error_mm"] for s in settings_list}),
                              settings_list[0].get("shell_mm", 30.0), opts.get("asf"))
            acl_source = "measured"
        except MocodecError as e:
            failed.append(f"ACL: {e}")
    with tempfile.TemporaryDirectory() as d:
        for s in settings_list:
            settings = EncoderSettings(**s)
            t = time.perf_counter()
            try:
                enc = encode(clip, settings)
            except MocodecError as e:  # e.g. too few keyframes for the bound without residuals
                failed.append(f"{settings.max_error_mm:g} mm, {settings.method}, keyframe ratio {settings.keyframe_ratio}: {e}")
                continue
            encode_s = time.perf_counter() - t
            out = Path(d) / "c.mch5"
            write_archive(out, [enc])
            t = time.perf_counter()
            with Archive(out) as arc:
                back = arc.decode(arc.names[0])
            decode_s = time.perf_counter() - t
            measured = bound_errors(clip, back, settings.shell_mm)  # what the bound covers
            dist, shell = measured.position_mm, measured.shell_mm
            rot = np.degrees(quat.angle(quat.mul(quat.conj(clip.rotations), back.rotations)))
            vmax, vrms = _velocity_error(clip, back)
            acl_bytes, acl_err = anchors.get(round(settings.max_error_mm, 6), (None, None))
            size = enc.size
            rows.append({
                "clip": clip.name, "path": str(path), "frames": clip.frame_count, "joints": clip.joint_count, "fps": clip.fps,
                "max_error_mm": settings.max_error_mm, "method": settings.method,
                "keyframe_ratio": settings.keyframe_ratio, "residuals": settings.residuals,
                "stored_residuals": bool(enc.meta["residuals"]),  # False where keyframes only came out smaller
                "bytes": size, "file_bytes": out.stat().st_size, "keyframes": enc.meta["keyframe_count"],
                "raw7_bytes": raw7, "raw10_bytes": raw10, "source_bytes": len(source), **baselines,
                "ratio": raw7 / size, "ratio_acl_basis": raw10 / size, "ratio_vs_source": len(source) / size,
                "ratio_vs_gzip": baselines["gzip_bytes"] / size, "ratio_vs_xz": baselines["xz_bytes"] / size,
                "ratio_vs_zstd": baselines["zstd_bytes"] / size,
                "acl_bytes": acl_bytes, "acl_max_error_mm": acl_err, "acl_source": acl_source if acl_bytes else None,
                "max_mm": float(dist.max()), "rms_mm": float(np.sqrt((dist**2).mean())),
                "shell_max_mm": float(shell.max()), "shell_p99_mm": float(np.percentile(shell, 99)),
                "shell_over_fraction": float((shell > settings.max_error_mm).mean()),
                "max_rotation_deg": float(rot.max()), "max_velocity_mm_s": vmax, "rms_velocity_mm_s": vrms,
                "encode_s": encode_s, "decode_s": decode_s,
            })
    return {"path": str(path), "rows": rows, "failed": failed}


def settings_grid(max_errors, ratios, methods, residuals=True, effort="default") -> list[dict]:
    out = []
    for e in max_errors:
        for m in methods:
            for r in ratios:
                out.append({"max_error_mm": e, "method": m, "keyframe_ratio": r, "residuals": residuals, "effort": effort})
    return out


def report_rows(paths, settings_list, opts=None, jobs=None, progress=None, anchors=None, compressor=None):
    """(rows, skipped [(path, reason)], interrupted) over every clip of ``paths``; ACL's figures
    from ``anchors`` (its published runs), or from running ``compressor`` on every clip."""
    files = find_mocap_files(paths)
    if not files:
        raise InvalidParameterError("no BVH or AMC files found in " + ", ".join(map(str, paths)))
    acl = {} if compressor is not None else acl_table(anchors if anchors is not None else find_anchors())
    tasks = [(f, opts or {}, settings_list, acl, compressor) for f in files]
    results, interrupted = run_tasks(measure_clip, tasks, jobs=jobs, desc="report", progress=progress)
    rows, skipped = [], []
    for res in results:
        if res is None:
            continue
        if "error" in res:
            skipped.append((res["path"], res["error"].splitlines()[0]))
        else:
            rows.extend(res["rows"])
            skipped.extend((res["path"], f"setting {why}") for why in res.get("failed", []))
    return rows, skipped, interrupted


def format_rows(rows) -> str:
    """The table: "shell max mm" is ACL's metric (virtual vertices 3 cm along each joint's axes),
    "shell over" the share of bone-frames above the bound by it, "joint+end max mm" and "rms" the
    world position error of every joint and end site."""
    head = (f"{'clip':28} {'bound mm':>8} {'method':>10} {'bytes':>8} {'ratio':>6} {'vs xz':>6} {'ACL bytes':>9} "
            f"{'ACL max mm':>10} {'shell max mm':>12} {'shell over':>10} {'joint+end max mm':>16} {'joint+end rms':>13} {'vel mm/s':>9} "
            f"{'enc s':>6} {'dec s':>6}")
    lines = [head]
    for r in rows:
        acl = f"{r['acl_bytes']:>9,} {r['acl_max_error_mm']:>10.4f}" if r["acl_bytes"] else f"{'-':>9} {'-':>10}"
        lines.append(
            f"{r['clip'][:28]:28} {r['max_error_mm']:>8g} {r['method'][:10]:>10} {r['bytes']:>8,} {r['ratio']:>6.1f} "
            f"{r['ratio_vs_xz']:>6.2f} {acl} {r['shell_max_mm']:>12.4f} {r['shell_over_fraction']:>10.0%} {r['max_mm']:>16.4f} "
            f"{r['rms_mm']:>13.4f} {r['max_velocity_mm_s']:>9.2f} {r['encode_s']:>6.2f} {r['decode_s']:>6.3f}")
    return "\n".join(lines)


def acl_note(rows, compressor=None, anchors_found: bool = True) -> str | None:
    """One line on ACL's column: where its figures come from, and why a clip has none."""
    clips = {r["clip"] for r in rows}
    with_acl = {r["clip"] for r in rows if r["acl_bytes"]}
    if compressor is not None:
        return f"ACL: run with {compressor} on {len(with_acl)} of {len(clips)} clips; {ACL_ERROR}"
    if len(with_acl) == len(clips):
        return f"ACL: its published runs (../shared/anchors); {ACL_ERROR}"
    where = "../shared/anchors holds ACL's runs on the dev clips only" if anchors_found else "no ../shared/anchors found"
    return (f"ACL: no figures for {len(clips) - len(with_acl)} of {len(clips)} clips ({where}); "
            f"--acl ../shared/tools/acl runs ACL on them")


def totals(rows) -> list[dict]:
    """Per setting: summed bytes (ours, raw, baselines, ACL where present) and the worst errors."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["max_error_mm"], r["method"], r["keyframe_ratio"], r["residuals"]), []).append(r)
    out = []
    for (e, m, kr, res), rs in sorted(groups.items(), key=lambda kv: (kv[0][1], str(kv[0][2]), kv[0][0])):
        with_acl = [r for r in rs if r["acl_bytes"]]
        out.append({
            "max_error_mm": e, "method": m, "keyframe_ratio": kr, "residuals": res, "clips": len(rs),
            "bytes": sum(r["bytes"] for r in rs), "raw7_bytes": sum(r["raw7_bytes"] for r in rs),
            "ratio": sum(r["raw7_bytes"] for r in rs) / sum(r["bytes"] for r in rs),
            "ratio_vs_xz": sum(r["xz_bytes"] for r in rs) / sum(r["bytes"] for r in rs),
            "gzip_ratio": sum(r["raw7_bytes"] for r in rs) / sum(r["gzip_bytes"] for r in rs),
            "xz_ratio": sum(r["raw7_bytes"] for r in rs) / sum(r["xz_bytes"] for r in rs),
            "zstd_ratio": sum(r["raw7_bytes"] for r in rs) / sum(r["zstd_bytes"] for r in rs),
            "acl_clips": len(with_acl),
            "ours_on_acl_clips": sum(r["bytes"] for r in with_acl),
            "acl_bytes": sum(r["acl_bytes"] for r in with_acl),
            "acl_max_error_mm": max((r["acl_max_error_mm"] for r in with_acl), default=None),
            "shell_max_mm": max(r["shell_max_mm"] for r in rs),
            "shell_over_bone_frames": sum(round(r["shell_over_fraction"] * r["frames"] * r["joints"]) for r in rs),
            "max_mm": max(r["max_mm"] for r in rs),
            "rms_mm": float(np.sqrt(np.mean([r["rms_mm"] ** 2 for r in rs]))),
            "encode_s": sum(r["encode_s"] for r in rs), "decode_s": sum(r["decode_s"] for r in rs),
        })
    return out


def format_totals(tot) -> str:
    lines = [f"{'bound mm':>8} {'method':>10} {'clips':>5} {'bytes':>10} {'ratio':>6} {'vs xz':>6} {'ACL/ours':>8} "
             f"{'shell max mm':>12} {'shell over':>10} {'ACL max mm':>10} {'gzip':>5} {'xz':>5} {'zstd':>5}"]
    for t in tot:
        acl = f"{t['acl_bytes'] / t['ours_on_acl_clips']:>8.2f}" if t["acl_bytes"] else f"{'-':>8}"
        aclmax = f"{t['acl_max_error_mm']:>10.3f}" if t["acl_max_error_mm"] is not None else f"{'-':>10}"
        lines.append(f"{t['max_error_mm']:>8g} {t['method'][:10]:>10} {t['clips']:>5} {t['bytes']:>10,} {t['ratio']:>6.1f} "
                     f"{t['ratio_vs_xz']:>6.2f} {acl} {t['shell_max_mm']:>12.4f} {t['shell_over_bone_frames']:>10} {aclmax} "
                     f"{t['gzip_ratio']:>5.1f} {t['xz_ratio']:>5.1f} {t['zstd_ratio']:>5.1f}")
    return "\n".join(lines)


def plot_report(rows, path, anchors=None) -> None:
    """Rate-distortion curves: worst shell error (log) against ratio vs raw float32, one curve
    per method; the lossless baselines as vertical lines; ACL's points where it has the clips."""
    from .plots import require_matplotlib, save_figure

    plt = require_matplotlib()
    tot = totals(rows)
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for (m, kr) in sorted({(t["method"], t["keyframe_ratio"]) for t in tot}, key=str):
        pts = sorted((t["ratio"], t["shell_max_mm"]) for t in tot if t["method"] == m and t["keyframe_ratio"] == kr)
        label = f"mocodec ({m}" + (f", keys {kr:g}" if kr else "") + ")"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
    # ACL: its precision sweep over the same clips, where known
    acl = acl_table(anchors if anchors is not None else find_anchors())
    names = {r["clip"]: r for r in rows}
    pts = []
    for prec in sorted({p for v in acl.values() for p in v}):
        have = [n for n in names if prec in acl.get(n, {})]
        if have and len(have) == len(names):
            b = sum(acl[n][prec][0] for n in have)
            raw = sum(names[n]["raw7_bytes"] for n in have)
            pts.append((raw / b, max(acl[n][prec][1] for n in have)))
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "s--", color="tab:red", label="ACL 2.1 (its worst error)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    low = ax.get_ylim()[0]
    t0 = tot[0]
    for name, key, style in (("gzip -9", "gzip_ratio", ":"), ("xz -9", "xz_ratio", "--"), ("zstd -19", "zstd_ratio", "-.")):
        ax.axvline(t0[key], color="0.5", ls=style, lw=1)
        ax.text(t0[key], low * 1.2, f" {name} (lossless)", rotation=90, va="bottom", fontsize=7, color="0.3")
    ax.set_xlabel("compression ratio against raw float32 (7 floats per joint per frame)")
    ax.set_ylabel("worst error, mm (ACL's 3 cm shell metric)")
    ax.set_title(f"Rate-distortion over {len(names)} clip{'s' if len(names) != 1 else ''}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise InvalidParameterError(f"{what}: expected comma-separated numbers, got {text!r}") from None


def cmd_report(args) -> int:
    from .codec_cmd import parse_length_mm

    bounds = [parse_length_mm(x) for x in str(args.max_error).split(",") if x.strip()]
    ratios = [None] if args.keyframe_ratio is None else _floats(args.keyframe_ratio, "--keyframe-ratio")
    for r in ratios:
        if r is not None and not (0 < r <= 1):
            raise InvalidParameterError(f"--keyframe-ratio values must be in (0, 1], got {r}")
    methods = [m.strip() for m in args.method.split(",")] if args.method else [DEFAULT_METHOD]
    for m in methods:
        if m not in METHODS:
            raise InvalidParameterError(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    if args.plot:
        from .plots import require_matplotlib

        require_matplotlib()  # fail before the long run, not after
    grid = settings_grid(bounds, ratios, methods, residuals=not args.no_residuals, effort=args.effort)
    opts = {"asf": args.asf, "fps": args.fps, "units": args.units}
    if args.acl is not None and Path(args.acl).is_dir():  # the folder that holds it, as ../shared/tools/acl
        args.acl = str(Path(args.acl) / "acl_compressor")
    if args.acl is not None and not Path(args.acl).is_file():
        raise InvalidParameterError(f"--acl {args.acl}: no such file (ACL's compressor: ../shared/tools/acl/acl_compressor, "
                                    "or the folder ../shared/tools/acl)")
    rows, skipped, interrupted = report_rows(args.paths, grid, opts, jobs=args.jobs, compressor=args.acl)
    if args.csv:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
        with atomic_writer(args.csv) as f:
            f.write(buf.getvalue())
    if args.plot and rows:
        plot_report(rows, args.plot)
    note = acl_note(rows, args.acl, find_anchors() is not None) if rows else None
    if args.json:
        print(json.dumps({"rows": rows, "totals": totals(rows) if rows else [], "skipped": [{"path": p, "reason": r} for p, r in skipped],
                          "acl": note, "interrupted": interrupted}, indent=2))
    else:
        if rows:
            print(format_rows(rows))
            if len({r["clip"] for r in rows}) > 1:
                print("\ntotals")
                print(format_totals(totals(rows)))
            print(note)
        for p, reason in skipped:
            print(f"skipped {p}: {reason}")
        settings_failed = sum(reason.startswith("setting ") for _, reason in skipped)
        print(f"{len({r['path'] for r in rows})} clips measured, {len(skipped) - settings_failed} skipped"
              + (f", {settings_failed} clip settings failed" if settings_failed else "")
              + (" (interrupted: the rows above are those finished)" if interrupted else "")
              + (f"; wrote {args.plot}" if args.plot and rows else "") + (f"; wrote {args.csv}" if args.csv else ""))
    if interrupted:
        return 130
    if not rows:
        print("mocodec report: error: nothing was measured (every clip or setting failed; see above)", file=sys.stderr)
        return 1
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="error against compression ratio, with baselines, for files or folders of clips",
                       description="For every clip and setting: encode, decode and measure size (against raw float32, "
                                   "ACL's basis, the source file, and the source under gzip -9, xz -9 and zstd -19), "
                                   "error and time. The bound (--max-error) holds on ACL's metric and on the world position of "
                                   "every joint and end site, every frame. Columns: 'shell max mm' is ACL's metric (virtual vertices 3 cm "
                                   "along each joint's axes, object space; JSON/CSV key shell_max_mm), 'shell over' "
                                   "the share of bone-frames over the bound by it, 'joint+end max mm' and 'rms' the "
                                   "world position error of every joint and end site (max_mm, rms_mm). ACL's figures "
                                   "come from ../shared/anchors for the clips it holds, or from --acl for any clip. "
                                   "Exits 1 when nothing could be measured.")
    p.add_argument("paths", nargs="+", metavar="PATH", help="BVH/AMC files or folders (searched recursively)")
    p.add_argument("--max-error", default="0.1mm", metavar="LIST",
                   help="comma-separated error bounds, each VALUE[mm|cm|m] (default: 0.1mm)")
    p.add_argument("--keyframe-ratio", default=None, metavar="LIST",
                   help="comma-separated keyframe ratios in (0, 1] (default: the encoder chooses)")
    p.add_argument("--method", default=None, metavar="LIST", help=f"comma-separated keyframe methods (default: {DEFAULT_METHOD}; "
                                                                  f"choices: {', '.join(METHODS)})")
    p.add_argument("--no-residuals", action="store_true", help="keyframes only (default: keyframes plus residuals)")
    p.add_argument("--effort", choices=["default", "high"], default="default",
                   help="encoder effort (default: default; 'high' is about 6 %% smaller and 20 to 35 times slower)")
    p.add_argument("--csv", metavar="OUT.csv", help="write every row (all columns) as CSV")
    p.add_argument("--plot", metavar="OUT.png|svg", help="draw the rate-distortion curves (needs matplotlib: pip install 'mocodec[plot]')")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--acl", metavar="PATH", default=None,
                   help="run ACL's compressor (../shared/tools/acl/acl_compressor, or the folder holding it, with "
                        "its bvh_to_acl.py and amc_to_acl.py beside it) on every clip at the report's bounds, instead of ACL's published "
                        "figures in ../shared/anchors (which hold only the dev clips); its error column is ACL's own "
                        "report (default: the published figures)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_input_options(p)
    p.set_defaults(run=cmd_report)
