"""The `mocodec` command.

Every subcommand prints a table for people and takes ``--json`` for scripts. Errors are one line
on stderr naming the file and what to do, and the exit status is 1 (2 for a bad command line);
set MOCODEC_DEBUG=1 to see a traceback as well.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
import warnings
from pathlib import Path

from ..codec.errors import MocodecError
from ..codec.markers import Markers
from ..formats.load import load_clip, load_motion
from . import codec_cmd, export_cmd, keyframes_cmd, lossless_cmd, report
from .info import clip_info, format_clip_info, format_markers_info, markers_info
from .inputs import add_input_options

__all__ = ["main", "build_parser"]


def cmd_info(args) -> int:
    infos, texts = [], []
    for path in args.files:
        if codec_cmd.is_container(path):
            info = codec_cmd.container_info(path)
            texts.append(codec_cmd.format_container_info(info))
        else:
            motion = load_motion(path, asf=args.asf, fps=args.fps, units=args.units)
            if isinstance(motion, Markers):
                info = markers_info(motion, path=str(path))
                texts.append(format_markers_info(info))
            else:
                info = clip_info(motion, path=str(path))
                texts.append(format_clip_info(info))
        infos.append(info)
    if args.json:
        print(json.dumps(infos[0] if len(infos) == 1 else infos, indent=2, default=float))
    else:
        print("\n\n".join(texts))
    return 0


def example_path() -> Path:
    """The bundled CMU example clip (09_06 run, see tools/examples/README.md)."""
    return Path(__file__).resolve().parent / "examples" / "09_06-run.amc"


def cmd_demo(args) -> int:
    import tempfile

    from ..formats.bvh import write_bvh
    from ..codec.encoder import encode
    from ..formats.container import Archive, write_archive

    path = example_path()
    print(f"example clip: {path.name} (CMU mocap database, subject 09 trial 06; bundled with mocodec)")
    clip = load_clip(path)
    print(format_clip_info(clip_info(clip, path=path.name)))
    out_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="mocodec-demo-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    # the main job: encode at the default bound, decode, write both
    mch5 = out_dir / "09_06-run.mch5"
    write_archive(mch5, [encode(clip)])
    with Archive(mch5) as arc:
        write_bvh(arc.decode(arc.names[0]), out_dir / "09_06-run.decoded.bvh")
    print(f"\nwrote {mch5} ({mch5.stat().st_size:,} bytes) and {out_dir / '09_06-run.decoded.bvh'}")
    # and what it costs: one report row at the default bound, the curve over four bounds
    bounds = [0.01, 0.1, 1.0, 10.0]
    grid = report.settings_grid(bounds, [None], [report.DEFAULT_METHOD])
    rows = report.measure_clip((path, {}, grid, report.acl_table(report.find_anchors())))["rows"]
    print("\n" + report.format_rows([r for r in rows if r["max_error_mm"] == 0.1]))
    try:
        plot = out_dir / "rate_distortion.png"
        report.plot_report(rows, plot)
        print(f"\nrate-distortion curve over bounds {', '.join(f'{b:g}' for b in bounds)} mm: {plot}")
    except MocodecError as e:  # matplotlib missing: say how to get the picture
        print(f"\n(no plot: {e})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mocodec",
        description="Motion-capture compression: LRI keyframes plus spline residuals in an HDF5/zstd container.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    p = sub.add_parser("info", help="describe mocap files: skeleton, frames, rate, units, tracks",
                       description="Describe mocap files (BVH, ASF/AMC, C3D): skeleton or markers, frames, rate, duration, units, tracks; "
                                   "or .mch5 files: clips, sizes, ratios, settings.")
    p.add_argument("files", nargs="+", metavar="FILE", help="BVH, AMC, C3D or .mch5 files")
    add_input_options(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text (one object per file)")
    p.set_defaults(run=cmd_info)
    keyframes_cmd.add_parsers(sub)
    codec_cmd.add_parsers(sub)
    lossless_cmd.add_parsers(sub)
    report.add_parser(sub)
    export_cmd.add_parser(sub)
    p = sub.add_parser("demo", help="run the main job on the bundled CMU example clip",
                       description="Run the main job on the example clip bundled with mocodec (CMU 09_06, a run).")
    p.add_argument("--out", metavar="DIR", default=None, help="where to write the results (default: a new temporary folder)")
    p.set_defaults(run=cmd_demo)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():  # a warning (an option that does not apply) is one line too
            warnings.showwarning = lambda message, *_: print(f"mocodec {args.command}: warning: {message}", file=sys.stderr)
            return args.run(args)
    except MocodecError as e:
        print(f"mocodec {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"mocodec {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        print(f"mocodec {args.command}: error: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a bug: say so in one line, keep the traceback for MOCODEC_DEBUG
        if os.environ.get("MOCODEC_DEBUG"):
            traceback.print_exc()
        print(f"mocodec {args.command}: internal error: {type(e).__name__}: {e} "
              "(please report it; set MOCODEC_DEBUG=1 for a traceback)", file=sys.stderr)
        return 70
    finally:
        sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
