"""Crafted mocap files, made from a short recipe: hostile shapes too big to commit as files.

Used by tests/test_hostile_readers.py and benchmarks/bench_readers.py. Every function returns
the file's bytes.
"""

from __future__ import annotations

import re

# A small valid BVH: two joints, an end site, two frames (the base of the malformed-file tests)
GOOD_BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 10 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: .0333333
0 90 0 0 0 0 10 20 30
1 90 0 5 0 0 11 21 31
"""


def bvh_wide(joints: int) -> bytes:
    """A root with ``joints - 1`` children, each a leaf with an End Site; one frame of zeros."""
    out = ["HIERARCHY", "ROOT root", "{", "  OFFSET 0 0 0", "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for j in range(1, joints):
        out += [f"  JOINT j{j}", "  {", "    OFFSET 0 1 0", "    CHANNELS 3 Zrotation Xrotation Yrotation",
                "    End Site", "    {", "      OFFSET 0 1 0", "    }", "  }"]
    out += ["}", "MOTION", "Frames: 1", "Frame Time: 0.0333333", " ".join(["0"] * (6 + 3 * (joints - 1)))]
    return ("\n".join(out) + "\n").encode()


def bvh_deep(depth: int) -> bytes:
    """A chain of ``depth`` joints, each the child of the one before; one frame of zeros."""
    out = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for j in range(1, depth):
        out += [f"JOINT j{j}", "{", "OFFSET 0 0.01 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    out += ["End Site", "{", "OFFSET 0 0.01 0", "}"] + ["}"] * depth
    out += ["MOTION", "Frames: 1", "Frame Time: 0.0333333", " ".join(["0"] * (6 + 3 * (depth - 1)))]
    return ("\n".join(out) + "\n").encode()


def bvh_tiled(source: bytes, size: int) -> bytes:
    """``source`` (a BVH) with its frames repeated until the file holds at least ``size`` bytes."""
    head, sep, rest = source.partition(b"Frame Time:")
    time_line, nl, data = rest.partition(b"\n")
    frames = [line for line in data.splitlines(keepends=True) if line.strip()]
    body = b"".join(frames)
    reps = max(1, -(-(size - len(head)) // len(body)))
    head = re.sub(rb"Frames:\s*\d+", b"Frames: %d" % (len(frames) * reps), head)
    return head + sep + time_line + nl + body * reps


def amc_tiled(source: bytes, size: int) -> bytes:
    """``source`` (an AMC) with its frames repeated, renumbered, until it holds ``size`` bytes."""
    lines = source.splitlines(keepends=True)
    first = next(i for i, l in enumerate(lines) if l.strip().isdigit())
    header, frames, current = lines[:first], [], []
    for line in lines[first:]:
        if line.strip().isdigit():
            if current:
                frames.append(b"".join(current))
            current = []
        else:
            current.append(line)
    frames.append(b"".join(current))
    per = sum(len(f) for f in frames)
    reps = max(1, -(-size // per))
    out = header
    n = 0
    for _ in range(reps):
        for f in frames:
            n += 1
            out.append(b"%d\n" % n)
            out.append(f)
    return b"".join(out)


def amc_frame_numbers_only(size: int) -> bytes:
    """An AMC of frame-number lines and nothing else: ``size`` bytes that claim ``size / 2`` frames."""
    return b":FULLY-SPECIFIED\n:DEGREES\n" + b"1\n" * (size // 2)


def asf_star(bones: int) -> bytes:
    """An ASF whose root has ``bones`` child bones, each with three rotational dofs."""
    out = [":version 1.10", ":name star", ":units", "  mass 1.0", "  length 0.45", "  angle deg", ":root",
           "   order TX TY TZ RX RY RZ", "   axis XYZ", "   position 0 0 0", "   orientation 0 0 0", ":bonedata"]
    for b in range(bones):
        out += ["  begin", f"     id {b + 1}", f"     name b{b}", "     direction 0 1 0", "     length 1",
                "     axis 0 0 0 XYZ", "    dof rx ry rz", "  end"]
    out += [":hierarchy", "  begin", "    root " + " ".join(f"b{b}" for b in range(bones)), "  end"]
    return ("\n".join(out) + "\n").encode()


def c3d_parameter_loop(offset: int = -8) -> bytes:
    """A 1.5 KB C3D whose one parameter group record's "next record" offset points back at itself."""
    import struct

    header = bytearray(512)
    header[0], header[1] = 2, 0x50
    struct.pack_into("<hhHHh", header, 2, 1, 0, 1, 1, 0)
    struct.pack_into("<f", header, 12, -1.0)
    struct.pack_into("<H", header, 16, 3)
    struct.pack_into("<f", header, 20, 100.0)
    par = bytearray(512)
    par[2], par[3] = 1, 84
    rec = struct.pack("bb", 5, -1) + b"POINT" + struct.pack("<h", offset)
    par[4: 4 + len(rec)] = rec
    return bytes(header) + bytes(par) + bytes(512)


def c3d_tiny(frames: int = 3, points: int = 2, scale: float = 0.5, truncate: bool = False) -> bytes:
    """A minimal Intel C3D with int16 data: header, one parameter block (POINT:LABELS, UNITS), data."""
    import struct

    header = bytearray(512)
    header[0], header[1] = 2, 0x50
    struct.pack_into("<hhHHh", header, 2, points, 0, 1, frames, 0)
    struct.pack_into("<f", header, 12, scale)
    struct.pack_into("<H", header, 16, 3)
    struct.pack_into("<f", header, 20, 50.0)
    par = bytearray(512)
    par[2], par[3] = 1, 84
    rec = bytearray()
    rec += struct.pack("bb", 5, -1) + b"POINT" + struct.pack("<h", 3) + b"\x00"
    labels = b"".join(chr(65 + p).encode() + b"   " for p in range(points))
    body = struct.pack("bbBB", -1, 2, 4, points) + labels + b"\x00"
    rec += struct.pack("bb", 6, 1) + b"LABELS" + struct.pack("<h", 2 + len(body)) + body
    units = struct.pack("bbB", -1, 1, 2) + b"mm" + b"\x00"
    rec += struct.pack("bb", 5, 1) + b"UNITS" + struct.pack("<h", 0) + units
    par[4: 4 + len(rec)] = rec
    data = bytearray()
    for f in range(frames):
        for p in range(points):
            resid = -1 if (f, p) == (1, 1) else 0
            data += struct.pack("<4h", 10 * f + p, 2 * p, -4, resid)
    blob = bytes(header) + bytes(par) + bytes(data)
    return blob[:-8] if truncate else blob


def c3d_cut(source: bytes, frames: int) -> bytes:
    """A real C3D (Intel, header-given data start) cut to its first ``frames`` frames."""
    import struct

    points, analog, first, _ = struct.unpack_from("<hhHH", source, 2)
    scale = struct.unpack_from("<f", source, 12)[0]
    data_block = struct.unpack_from("<H", source, 16)[0]
    frame_bytes = (4 * points + analog) * (4 if scale < 0 else 2)
    out = bytearray(source[: (data_block - 1) * 512 + frames * frame_bytes])
    struct.pack_into("<H", out, 8, first + frames - 1)
    return bytes(out)
