"""Write the small hostile files of issue 9 into tests/fuzz/regressions/ (and manifest.json).

    python tests/fuzz/make_regressions.py

Each file is a reproducer a reader once failed on (an internal error, a hang, a memory blow-up);
the manifest names the clean error it must now give (a fragment of the message, and the line
where there is one). tests/test_fuzz_readers.py reads every file here through the targets of
benchmarks/fuzz.py (an AMC with tools/examples/09-run.asf, an ASF with the first frames of
09_06-run.amc). Large reproducers (20,000 joints, 6 MB of frame numbers, a 2 GB binary file)
are made from a recipe in tests/test_hostile_readers.py instead of being committed.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "regressions"
sys.path.insert(0, str(HERE.parent))
import crafted  # noqa: E402

BVH = crafted.GOOD_BVH
AMC = (HERE.parents[1] / "tools" / "examples" / "09_06-run.amc").read_text(encoding="latin-1")
ASF = (HERE.parents[1] / "tools" / "examples" / "09-run.asf").read_text(encoding="latin-1")


def amc_frames(n: int) -> str:
    return AMC[: AMC.index(f"\n{n + 1}\n") + 1]


def c3d_float(value: float) -> bytes:
    """A one-point, one-frame float C3D whose X coordinate is ``value``."""
    header = bytearray(512)
    header[0], header[1] = 2, 0x50
    struct.pack_into("<hhHH", header, 2, 1, 0, 1, 1)
    struct.pack_into("<f", header, 12, -1.0)
    struct.pack_into("<H", header, 16, 3)
    struct.pack_into("<f", header, 20, 100.0)
    par = bytearray(512)
    par[2], par[3] = 1, 84
    rec = struct.pack("bb", 5, -1) + b"POINT" + struct.pack("<h", 0)
    par[4: 4 + len(rec)] = rec
    return bytes(header) + bytes(par) + struct.pack("<4f", value, 0.0, 0.0, 0.0)


def c3d_with_data_start(values: bytes, count: int) -> bytes:
    """A tiny C3D whose POINT:DATA_START parameter holds ``count`` int16 values."""
    blob = bytearray(crafted.c3d_tiny())
    body = struct.pack("bbB", 2, 1, count) + values
    rec = struct.pack("bb", 10, 1) + b"DATA_START" + struct.pack("<h", 0) + body
    # append after the UNITS record: its next offset (0, "last") now points at DATA_START
    units_at = blob.index(b"UNITS", 512)
    struct.pack_into("<h", blob, units_at + 5, 2 + 5)  # the UNITS record body is 5 bytes
    at = units_at + 5 + 2 + 5
    blob[at: at + len(rec)] = rec
    return bytes(blob)


def c3d_record_at_eof() -> bytes:
    """A C3D whose file ends right after a parameter record's name and next-record offset."""
    blob = crafted.c3d_tiny()
    at = blob.index(b"LABELS", 512) + 6 + 2  # past the name and the offset: where the type would be
    return blob[:at]


def entries():
    """(path under regressions/, bytes, message fragment, line or None)."""
    g = BVH
    yield "bvh/frame-time-1e-320.bvh", g.replace(".0333333", "1e-320"), "not a frame time a capture has", 18
    yield "bvh/frame-time-zero.bvh", g.replace(".0333333", "0"), "positive number of seconds", 18
    yield "bvh/frame-time-negative.bvh", g.replace(".0333333", "-0.033"), "not a frame time a capture has", 18
    yield "bvh/frame-time-inf.bvh", g.replace(".0333333", "inf"), "NaN or infinity", 18
    yield "bvh/frame-time-nan.bvh", g.replace(".0333333", "nan"), "NaN or infinity", 18
    yield "bvh/frame-time-huge.bvh", g.replace(".0333333", "1e300"), "not a frame time a capture has", 18
    yield "bvh/frame-time-tiny.bvh", g.replace(".0333333", "0.0000001"), "not a frame time a capture has", 18
    yield "bvh/frames-superscript.bvh", g.replace("Frames: 2", "Frames: \u00b2"), "digits 0-9", 17
    yield "bvh/frames-arabic-digit.bvh", g.replace("Frames: 2", "Frames: \u0662"), "digits 0-9", 17
    yield "bvh/frames-5000-digits.bvh", g.replace("Frames: 2", "Frames: " + "9" * 5000), "more frames than any file", 17
    yield "bvh/channels-superscript.bvh", g.replace("CHANNELS 3", "CHANNELS \u00b3"), "CHANNELS needs a count", 9
    yield "bvh/channels-5000-digits.bvh", g.replace("CHANNELS 3", "CHANNELS " + "3" * 5000), "CHANNELS says", 9
    yield "bvh/offset-1e17.bvh", g.replace("OFFSET 0 10 0\n\t\tCHANNELS", "OFFSET 0 1e17 0\n\t\tCHANNELS"), "beyond", 8
    yield "bvh/offset-overflow.bvh", g.replace("OFFSET 0 10 0\n\t\tCHANNELS", "OFFSET 0 1e999 0\n\t\tCHANNELS"), "NaN or infinity", 8
    yield "bvh/value-1e17.bvh", g.replace("1 90 0 5", "1 90 1e17 5"), "frame 1: 1e+17 is beyond", 20
    yield "bvh/value-underscore.bvh", g.replace("1 90 0 5", "1 90 1_000 5"), "'1_000' is not a number", 20
    yield "bvh/value-fullwidth-digit.bvh", g.replace("1 90 0 5", "1 90 \uff11 5"), "is not a number", 20
    yield "bvh/nul-after-4k.bvh", g.replace("MOTION", " " * 5000 + "\0\nMOTION"), "binary", None
    amc2 = amc_frames(2)
    yield "amc/value-1e17.amc", amc2.replace("root 0.0917792", "root 1e17", 1), "beyond", 5
    yield "amc/bone-not-in-asf.amc", amc2.replace("lowerback", "spine", 1), "'spine' is not in the skeleton", 6
    yield "amc/too-many-values.amc", amc2.replace("rradius 81.0784", "rradius 81.0784 3"), "too many for its 1 dofs", 14
    yield "amc/bone-twice-in-a-frame.amc", amc2.replace("rradius 81.0784\n", "rradius 81.0784\nrradius 81.0784\n", 1), \
        "has a second line in frame 0", 15
    yield "amc/frame-number-superscript.amc", amc2.replace("\n2\n", "\n\u00b2\n"), "not in the skeleton", 34
    yield "asf/length-1e17.asf", ASF.replace("length 7.54288", "length 1e17"), "beyond", 29
    yield "asf/units-length-1e-320.asf", ASF.replace("length 0.45", "length 1e-320"), "must be a positive scale", 7
    yield "asf/axis-order-bad.asf", ASF.replace("axis 0 0 20  XYZ", "axis 0 0 20  XXY", 1), "permutation of XYZ", 30
    yield "asf/root-axis-bad.asf", ASF.replace("   axis XYZ", "   axis QQQ"), "permutation of XYZ", 14
    yield "asf/dof-twice.asf", ASF.replace("dof rx ry rz", "dof rx rx rz", 1), "a dof is named twice", 31
    yield "c3d/next-offset-negative.c3d", crafted.c3d_parameter_loop(-7), "does not point forward", None
    yield "c3d/next-offset-one.c3d", crafted.c3d_parameter_loop(1), "does not point forward", None
    yield "c3d/data-start-empty.c3d", c3d_with_data_start(b"", 0), "DATA_START holds no block number", None
    yield "c3d/record-ends-at-eof.c3d", c3d_record_at_eof(), "runs past the end of the file", None
    yield "c3d/coordinate-1e17.c3d", c3d_float(1e17), "beyond", None
    yield "c3d/rate-tiny.c3d", crafted.c3d_tiny()[:20] + struct.pack("<f", 1e-30) + crafted.c3d_tiny()[24:], \
        "not a rate a capture has", None


def main() -> None:
    manifest = {}
    for rel, data, message, line in entries():
        path = OUT / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        manifest[rel] = {"error": message, "line": line}
    (OUT / "manifest.json").write_text(json.dumps(manifest, indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {len(manifest)} files to {OUT}")


if __name__ == "__main__":
    main()
