"""The `mocodec` command.

Every subcommand prints a table for people and takes ``--json`` for scripts. Errors are one line
on stderr naming the file and what to do, and the exit status is 1 (2 for a bad command line);
set MOCODEC_DEBUG=1 to see a traceback as well. Warnings (an option that does not apply to a
file) are one line each on stderr. Options may come before, between or after the paths.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import traceback
import warnings
from pathlib import Path

from ..codec.errors import MocodecError
from ..codec.layout import FORMAT_VERSION
from ..codec.markers import Markers
from ..formats.atomic import release_outputs
from ..formats.load import load_clip, load_with_source
from . import codec_cmd, export_cmd, keyframes_cmd, lossless_cmd, report, serve, view_cmd
from .info import clip_info, format_clip_info, format_markers_info, markers_info
from .inputs import add_input_options

__all__ = ["main", "build_parser"]


def cmd_info(args) -> int:
    """Text, or with --json always a JSON list with one object per file (in the order given)."""
    infos, texts = [], []
    for path in args.files:
        if codec_cmd.is_container(path):
            info = codec_cmd.container_info(path)
            texts.append(codec_cmd.format_container_info(info))
        else:
            motion, source = load_with_source(path, asf=args.asf, fps=args.fps, units=args.units)
            if isinstance(motion, Markers):
                info = markers_info(motion, path=str(path))
                texts.append(format_markers_info(info))
            else:
                info = clip_info(motion, path=str(path), source=source)
                texts.append(format_clip_info(info))
        infos.append(info)
    if args.json:
        print(json.dumps(infos, indent=2, default=float))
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

    say = (lambda *a, **k: None) if args.json else print
    path = example_path()
    say(f"example clip: {path.name} (CMU mocap database, subject 09 trial 06; bundled with mocodec)")
    clip = load_clip(path)
    info = clip_info(clip, path=path.name)
    say(format_clip_info(info))
    out_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="mocodec-demo-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    # the main job: encode at the default bound, decode, write both
    mch5, bvh = out_dir / "09_06-run.mch5", out_dir / "09_06-run.decoded.bvh"
    write_archive(mch5, [encode(clip)])
    with Archive(mch5) as arc:
        write_bvh(arc.decode(arc.names[0]), bvh)
    say(f"\nwrote {mch5} ({mch5.stat().st_size:,} bytes) and {bvh}")
    # and what it costs: one report row at the default bound, the curve over four bounds
    bounds = [0.01, 0.1, 1.0, 10.0]
    grid = report.settings_grid(bounds, [None], [report.DEFAULT_METHOD])
    rows = report.measure_clip((path, {}, grid, report.acl_table(report.find_anchors())))["rows"]
    say("\n" + report.format_rows([r for r in rows if r["max_error_mm"] == 0.1]))
    plot = out_dir / "rate_distortion.png"
    try:
        report.plot_report(rows, plot)
        say(f"\nrate-distortion curve over bounds {', '.join(f'{b:g}' for b in bounds)} mm: {plot}")
    except MocodecError as e:  # matplotlib missing: say how to get the picture
        say(f"\n(no plot: {e})")
        plot = None
    if args.json:
        print(json.dumps({"clip": info, "archive": str(mch5), "archive_bytes": mch5.stat().st_size, "decoded": str(bvh),
                          "rows": rows, "plot": None if plot is None else str(plot)}, indent=2, default=float))
    return 0


class _Parser(argparse.ArgumentParser):
    """A subcommand's parser: options and positionals in any order (``encode walk.bvh --units
    inch out.mch5``), and an unknown option shows this subcommand's usage."""

    _inside = False

    def parse_known_args(self, args=None, namespace=None):
        if self._inside:  # parse_known_intermixed_args calls back in
            return super().parse_known_args(args, namespace)
        self._inside = True
        try:
            ns, extras = super().parse_known_intermixed_args(args, namespace)
        finally:
            self._inside = False
        if extras:
            self.error("unrecognized arguments: " + " ".join(extras))
        return ns, extras


# a frame range from the end (``--frames -10:``) is a value, not an option
_RANGE = re.compile(r"-\d*:-?\d*")


def _join_ranges(argv: list[str]) -> list[str]:
    out, i = [], 0
    while i < len(argv):
        if argv[i] == "--frames" and i + 1 < len(argv) and _RANGE.fullmatch(argv[i + 1]):
            out.append(f"--frames={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def version() -> str:
    from importlib.metadata import PackageNotFoundError, version as installed

    try:
        v = installed("mocodec")
    except PackageNotFoundError:
        v = "unknown"
    return f"mocodec {v} (file format version {FORMAT_VERSION})"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mocodec",
        description="Motion-capture compression: LRI keyframes plus spline residuals in an HDF5/zstd container.",
    )
    parser.add_argument("--version", action="version", version=version(), help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    p = sub.add_parser("info", help="describe mocap files: skeleton, frames, rate, units, tracks",
                       description="Describe mocap files (BVH, ASF/AMC, C3D): skeleton or markers, frames, rate, duration, units, tracks; "
                                   "or .mch5 files: clips, sizes, ratios, settings.")
    p.add_argument("files", nargs="+", metavar="FILE", help="BVH, AMC, C3D or .mch5 files, collection folders, or the URL of a .mch5 file or "
                        "collection (https://, s3://, any fsspec URL; reads only its catalog and metadata)")
    add_input_options(p)
    p.add_argument("--json", action="store_true",
                   help="print JSON instead of text: always a list, one object per file, in the order given")
    p.set_defaults(run=cmd_info)
    keyframes_cmd.add_parsers(sub)
    codec_cmd.add_parsers(sub)
    lossless_cmd.add_parsers(sub)
    report.add_parser(sub)
    export_cmd.add_parser(sub)
    view_cmd.add_parser(sub)
    serve.add_parser(sub)
    p = sub.add_parser("demo", help="run the main job on the bundled CMU example clip",
                       description="Run the main job on the example clip bundled with mocodec (CMU 09_06, a run).")
    p.add_argument("--out", metavar="DIR", default=None, help="where to write the results (default: a new temporary folder)")
    p.add_argument("--json", action="store_true", help="print JSON: the clip, the files written and the report rows")
    p.set_defaults(run=cmd_demo)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_ranges(list(sys.argv[1:] if argv is None else argv)))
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
    except BrokenPipeError:  # `mocodec info --json x | head`: the reader left, nothing to say
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except MemoryError:
        print(f"mocodec {args.command}: error: out of memory (the input is larger than this machine can hold)",
              file=sys.stderr)
        return 1
    except OSError as e:
        print(f"mocodec {args.command}: error: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a bug: say so in one line, keep the traceback for MOCODEC_DEBUG
        if os.environ.get("MOCODEC_DEBUG"):
            traceback.print_exc()
        print(f"mocodec {args.command}: internal error: {type(e).__name__}: {str(e)[:300]} "
              "(please report it; set MOCODEC_DEBUG=1 for a traceback)", file=sys.stderr)
        return 70
    finally:
        release_outputs()  # outputs this command claimed and did not write
        with contextlib.suppress(BrokenPipeError):
            sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
