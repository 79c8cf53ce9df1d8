"""The options every command that reads mocap files takes, and reading a file with them."""

from __future__ import annotations

import argparse

from ..formats.load import load_clip

__all__ = ["add_input_options", "read_input"]


def add_input_options(p: argparse.ArgumentParser) -> None:
    """Options every command that reads mocap files takes."""
    p.add_argument("--asf", metavar="SKELETON.asf", default=None,
                   help="AMC input: the ASF skeleton file (default: the one .asf beside the AMC, or the best-named one nearby)")
    p.add_argument("--fps", type=float, default=None, metavar="HZ",
                   help="AMC input: frames per second, which AMC files do not store (default: 120, as CMU and HDM05)")
    p.add_argument("--units", choices=["m", "cm", "mm", "inch", "acclaim"], default=None,
                   help="BVH input: length unit of the file's numbers (default: guessed from the skeleton's height, "
                        "which is 1.2-2.2 m for a person; 'acclaim' is inch/0.45 = 0.0564 m, as CMU files use)")


def read_input(args, path):
    """The clip in ``path``, read with the input options of ``args``."""
    return load_clip(path, asf=args.asf, fps=args.fps, units=args.units)
