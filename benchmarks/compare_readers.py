"""Do two versions of the readers read every real file to the same arrays?

    # with the reference checkout's python (its mocodec installed), dump what it reads:
    /work/venv/bin/python benchmarks/compare_readers.py dump /tmp/ref
    # with this checkout's python, compare:
    python benchmarks/compare_readers.py compare /tmp/ref

Reads every BVH, AMC (with its ASF), ASF and C3D under ../shared/data, tests/vectors/valid and
tools/examples, and stores each result (arrays, names, rates, units, or the error message) in
one .npz per file. ``compare`` reads the same files with the installed mocodec and prints, per
file, whether every array and field is bit-identical; it exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np

from _common import DATA

REPO = Path(__file__).resolve().parents[1]


def sources() -> list[Path]:
    roots = [DATA, REPO / "tests" / "vectors" / "valid", REPO / "tools" / "examples"]
    out = []
    for root in roots:
        if root.exists():
            out += sorted(p for p in root.rglob("*") if p.suffix.lower() in (".bvh", ".amc", ".asf", ".c3d"))
    return out


def _skeleton(sk, prefix="") -> dict:
    return {
        prefix + "names": np.array(sk.names),
        prefix + "parents": sk.parents,
        prefix + "offsets": sk.offsets,
        prefix + "es_parents": sk.end_site_parents,
        prefix + "es_offsets": sk.end_site_offsets,
        prefix + "channels": np.array(["|".join(c) for c in sk.channels]),
    }


def read(path: Path) -> dict:
    """Everything the readers give for ``path``, as named arrays."""
    from mocodec.codec.errors import MocodecError
    from mocodec.formats.acclaim import read_asf
    from mocodec.formats.load import load_motion

    try:
        if path.suffix.lower() == ".asf":
            a = read_asf(path)
            out = _skeleton(a.skeleton)
            out.update(unit=np.array([a.unit.name, repr(a.unit.metres)]), degrees=np.array(a.degrees),
                       dofs=np.array(["|".join(d) for d in a.dofs]), axes=a.axes)
            return out
        m = load_motion(path)
    except MocodecError as e:
        # the message without the path (the two checkouts may sit in different folders)
        return {"error": np.array(type(e).__name__ + ": " + str(e).replace(str(path), "<file>"))}
    if hasattr(m, "skeleton"):
        out = _skeleton(m.skeleton)
        out.update(rotations=m.rotations, translations=m.translations, frame_time=np.array(m.frame_time),
                   unit=np.array([m.unit.name, repr(m.unit.metres)]), unit_guessed=np.array(m.unit_guessed),
                   name=np.array(m.name))
        if m.euler_hint is not None:
            out["euler_hint"] = m.euler_hint
        return out
    return {"positions": m.positions, "labels": np.array(m.labels), "frame_time": np.array(m.frame_time),
            "unit": np.array([m.unit.name, repr(m.unit.metres)]), "name": np.array(m.name)}


def key(path: Path) -> str:
    return hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:16] + "_" + path.name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=["dump", "compare"])
    ap.add_argument("folder", type=Path, help="where the reference dump is written / read")
    args = ap.parse_args(argv)
    files = sources()
    if args.mode == "dump":
        args.folder.mkdir(parents=True, exist_ok=True)
        for p in files:
            np.savez(args.folder / (key(p) + ".npz"), **read(p))
        print(f"dumped {len(files)} files to {args.folder}")
        return 0
    same = differ = 0
    for p in files:
        ref_path = args.folder / (key(p) + ".npz")
        if not ref_path.exists():
            print(f"NO REFERENCE  {p}")
            differ += 1
            continue
        ref = dict(np.load(ref_path))
        new = read(p)
        diffs = [k for k in sorted(set(ref) | set(new))
                 if k not in ref or k not in new or ref[k].shape != np.asarray(new[k]).shape
                 or not np.array_equal(ref[k], np.asarray(new[k]), equal_nan=ref[k].dtype.kind == "f")]
        if diffs:
            differ += 1
            print(f"DIFFERS in {', '.join(diffs)}: {p}")
            for k in diffs:
                if "error" in (k,):
                    print(f"    was: {ref.get(k)}\n    now: {new.get(k)}")
        else:
            same += 1
    print(f"{same} of {len(files)} files read identically, {differ} differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
