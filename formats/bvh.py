"""BVH (Biovision hierarchy) reading and writing.

Conventions (the common reading of the format, as Blender and MotionBuilder use it):

- ``CHANNELS`` rotations compose in file order as intrinsic rotations: ``Zrotation Xrotation
  Yrotation`` means ``R = Rz · Rx · Ry`` acting on column vectors of the child frame. Angles are
  in degrees.
- Position channels give the joint's translation in its parent's frame and replace the OFFSET on
  the axes they name; the other axes keep the OFFSET value.
- ``End Site`` blocks become end sites of their joint.
- BVH carries no length unit: the caller names it, or it is guessed from the skeleton's height.
"""

from __future__ import annotations

import re
from array import array
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..codec.channels import bvh_motion as _channels_to_motion
from ..codec.channels import channel_layout as _layout
from ..codec.clip import Clip
from ..codec.errors import InvalidClipError, ParseError
from ..codec.kinematics import skeleton_height
from ..codec.skeleton import POSITION_CHANNELS, ROTATION_CHANNELS, Skeleton
from ..codec.units import Unit, guess_unit, parse_unit
from ._text import (MAX_ABS, Chunk, check_frame_time, chunks, decode, first_bad_number, floats, iter_lines,
                    line_count, parse_number, read_bytes)
from .atomic import atomic_writer

__all__ = ["read_bvh", "read_bvh_bytes", "channels_to_motion", "write_bvh"]

_KNOWN_CHANNELS = set(ROTATION_CHANNELS + POSITION_CHANNELS)
# the first line whose first token is MOTION (any case): where the hierarchy ends (a pattern
# that starts with a line break lets the regex engine skip ahead fast)
_MOTION = re.compile(rb"[\r\n][ \t\x0b\x0c]*MOTION(?![^ \t\r\n\x0b\x0c])", re.IGNORECASE)
_BLANKS = re.compile(rb"[ \t\r\n\x0b\x0c]*")
_LINE_END = re.compile(rb"\r\n|\r|\n|\Z")
_INT = re.compile(r"[0-9]+")
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")  # in a name that reaches a terminal
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _offset(tokens: list[str], path: str, line: int) -> tuple[float, float, float]:
    if len(tokens) != 3:
        raise ParseError(f"OFFSET needs 3 numbers, found {len(tokens)}", path, line)
    if all(map(_NUMBER.fullmatch, tokens)):
        x, y, z = map(float, tokens)
        if -MAX_ABS <= x <= MAX_ABS and -MAX_ABS <= y <= MAX_ABS and -MAX_ABS <= z <= MAX_ABS:
            return x, y, z
    return tuple(parse_number(t, "OFFSET", path, line) for t in tokens)  # says which is wrong


def _parse_hierarchy(header: str, path: str):
    """Joints, end sites and channels from the HIERARCHY section (``header``: the text before
    the MOTION line). One pass, constant work per line: linear in the hierarchy's size."""
    names: list[str] = []
    index: dict[str, int] = {}
    parents = array("q")
    offsets: list = []
    channels: list = []
    es_parents = array("q")
    es_offsets: list = []
    known: dict[tuple[str, ...], tuple[str, ...]] = {}  # one tuple per distinct channel layout
    # stack entries: joint index, or -2 for an End Site block; None before its "{"
    stack: list[int] = []
    pending: int | None = None  # a ROOT/JOINT/End Site waiting for its "{"
    lines = iter_lines(header)
    for lineno, line in lines:
        tokens = line.split()
        if tokens:
            break
    else:
        lineno, tokens = 1, []
    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise ParseError("expected the keyword HIERARCHY at the start of a BVH file", path, lineno)
    last = lineno
    for lineno, line in lines:
        last = lineno
        tokens = line.split()
        if not tokens:
            continue
        key = tokens[0]
        upper = key.upper()
        if key == "{":
            if pending is None:
                raise ParseError("'{' without a ROOT, JOINT or End Site before it", path, lineno)
            stack.append(pending)
            pending = None
            continue
        if pending is not None:
            raise ParseError(f"expected '{{' after the joint declaration, found {key!r}", path, lineno)
        if key == "}":
            if not stack:
                raise ParseError("'}' closes nothing", path, lineno)
            top = stack.pop()
            if top >= 0 and channels[top] is None:
                raise ParseError(f"joint {names[top]!r} has no CHANNELS line", path, lineno)
            continue
        if upper in ("ROOT", "JOINT"):
            if upper == "JOINT" and (not stack or stack[-1] < 0):
                raise ParseError("JOINT outside a joint block", path, lineno)
            if upper == "ROOT" and stack:
                raise ParseError("ROOT inside another joint's block", path, lineno)
            rest = tokens[1:]
            opens = bool(rest) and rest[-1] == "{"
            if opens:
                rest = rest[:-1]
            name = " ".join(rest)
            if not name:
                raise ParseError(f"{key} without a name", path, lineno)
            if name in index:
                raise ParseError(f"joint name {name!r} is used twice", path, lineno)
            if _CONTROL.search(name):
                raise ParseError(f"joint name {name!r} holds a control character", path, lineno)
            index[name] = len(names)
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append(None)
            pending = len(names) - 1
            if opens:
                stack.append(pending)
                pending = None
            continue
        if upper == "END":
            if len(tokens) < 2 or tokens[1].upper() != "SITE":
                raise ParseError(f"unknown keyword {' '.join(tokens[:2])!r}", path, lineno)
            if not stack or stack[-1] < 0:
                raise ParseError("End Site outside a joint block", path, lineno)
            es_parents.append(stack[-1])
            es_offsets.append(None)
            pending = -2
            if tokens[-1] == "{":
                stack.append(pending)
                pending = None
            continue
        if upper == "OFFSET":
            if not stack:
                raise ParseError("OFFSET outside a joint block", path, lineno)
            values = _offset(tokens[1:], path, lineno)
            if stack[-1] == -2:
                es_offsets[-1] = values
            else:
                offsets[stack[-1]] = values
            continue
        if upper == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise ParseError("CHANNELS outside a joint block", path, lineno)
            if len(tokens) < 2 or not _INT.fullmatch(tokens[1]):
                raise ParseError("CHANNELS needs a count, then that many channel names", path, lineno)
            names_given = tokens[2:]
            if len(tokens[1]) > 6 or int(tokens[1]) != len(names_given):
                raise ParseError(f"CHANNELS says {tokens[1][:8]} channels but names {len(names_given)}", path, lineno)
            fixed = []
            for c in names_given:
                canon = c[0].upper() + c[1:].lower()
                if canon not in _KNOWN_CHANNELS:
                    raise ParseError(f"unknown channel {c!r} (expected X/Y/Z position or rotation)", path, lineno)
                fixed.append(canon)
            if len(set(fixed)) != len(fixed):
                raise ParseError("a channel is named twice", path, lineno)
            fixed = tuple(fixed)
            channels[stack[-1]] = known.setdefault(fixed, fixed)
            continue
        raise ParseError(f"unknown keyword {key!r} in the hierarchy", path, lineno)
    return names, parents, offsets, channels, es_parents, es_offsets, stack, pending, last


def _header_value(data: bytes, pos: int, line: int, key: str, path: str) -> tuple[str, int, int]:
    """The value after ``key`` on the next non-blank line at or after ``pos``; returns it, the
    line number it is on and the offset just past that line."""
    skip = _BLANKS.match(data, pos).end()
    if skip == len(data):
        last = line + line_count(data, pos, skip) - (1 if data.endswith((b"\n", b"\r")) else 0)
        raise ParseError("MOTION needs 'Frames:' and 'Frame Time:' lines", path, last)
    # the blank run ends on the line that holds the next token
    line += line_count(data, pos, skip)
    end = _LINE_END.search(data, skip)
    text = decode(data[skip: end.start()]).strip()
    if not text.lower().startswith(key.lower()):
        raise ParseError(f"expected '{key}' here", path, line)
    value = text[len(key):].strip()
    if not value:
        raise ParseError(f"'{key}' has no value", path, line)
    return value, line, end.end()


def _numbers_of(ch: Chunk, f0: int, path: str) -> np.ndarray:
    """The values of a chunk numpy's fast parser refused: the first token that is not a number
    is an error naming its frame and line (or, should numpy have refused valid text, the
    values parsed one by one)."""
    tokens = [ch.token(i) for i in range(ch.starts.size)]
    i = first_bad_number(tokens)
    if i is None:
        return np.array([float(t) for t in tokens])
    row = int(np.searchsorted(ch.line_first, i, side="right")) - 1
    raise ParseError(f"frame {f0 + row}: {decode(tokens[i])!r} is not a number", path, int(ch.line_number[row]))


def read_bvh(path, units: str | Unit | None = None) -> Clip:
    """Read a BVH file into a `Clip`.

    Args:
        path: the file.
        units: the length unit of the file's numbers (``"cm"``, ``"m"``, ``"mm"``, ``"inch"``,
            ``"acclaim"``), or None to guess it from the skeleton's height (``clip.unit_guessed``).

    Raises:
        InputNotFoundError: the file is missing or a folder.
        ParseError: anything malformed, with the line it is on: also a frame time outside
            1e-5..60 s, and an offset or channel value that is not finite or beyond ±1e9
            (see `formats._text`).

    Time and memory are linear in the file's size (about four times its size at the peak, for
    the arrays of a `Clip`); a count the header claims is checked against the bytes present
    before anything is allocated for it.
    """
    p, data = read_bytes(path)
    return read_bvh_bytes(data, str(p), units, p.stem)


def read_bvh_bytes(data: bytes, path: str = "<bytes>", units: str | Unit | None = None, name: str = "") -> Clip:
    """`read_bvh` of a file's bytes (``path`` names it in error messages, ``name`` the clip):
    a live source's hierarchy and first frame (`formats.live`)."""
    spath = path
    m = _MOTION.search(data)  # (MOTION on the first line is "expected HIERARCHY" either way)
    header_end, motion_end = (m.start() + 1, m.end()) if m else (len(data), None)
    del m  # a match holds the file's bytes
    header = decode(data[:header_end])
    names, parents, offsets, channels, es_parents, es_offsets, stack, pending, last = _parse_hierarchy(header, spath)
    if motion_end is None:
        if not names:
            raise ParseError("the hierarchy holds no joint", spath, None)
        raise ParseError("the file ends before the MOTION section (truncated?)", spath, last)
    motion_line = header.count("\n") + header.count("\r") - header.count("\r\n") + 1
    del header
    if stack or pending is not None:
        raise ParseError("MOTION starts before every '{' of the hierarchy is closed", spath, motion_line)
    if not names:
        raise ParseError("the hierarchy holds no joint", spath, motion_line)
    for j, off in enumerate(offsets):
        if off is None:
            raise ParseError(f"joint {names[j]!r} has no OFFSET", spath, None)
    if any(o is None for o in es_offsets):
        raise ParseError("an End Site has no OFFSET", spath, None)
    # MOTION header: Frames, Frame Time (blank lines allowed between)
    after = _LINE_END.search(data, motion_end)
    pos, line = after.end(), motion_line + (1 if after.end() > after.start() else 0)
    del after
    frames_text, frames_line, pos = _header_value(data, pos, line, "Frames:", spath)
    time_text, time_line, pos = _header_value(data, pos, frames_line + 1, "Frame Time:", spath)
    if not _INT.fullmatch(frames_text):
        raise ParseError(f"'Frames:' must be a whole number written in digits 0-9, got {frames_text[:40]!r}", spath, frames_line)
    if len(frames_text) > 15:
        raise ParseError(f"'Frames:' {frames_text[:20]}... is more frames than any file holds", spath, frames_line)
    claimed = int(frames_text)
    frame_time = parse_number(time_text, "'Frame Time:'", spath, time_line, limit=float("inf"))
    check_frame_time(frame_time, "'Frame Time:'", spath, time_line)
    if claimed == 0:
        raise ParseError("'Frames:' is 0: the clip holds no motion", spath, frames_line)
    nchan = sum(len(c) for c in channels)
    values = _frame_values(data, pos, time_line + 1, claimed, nchan, frames_line, spath)
    del data
    try:
        skeleton = Skeleton(
            names=tuple(names),
            parents=np.frombuffer(parents, dtype=np.int64),
            offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
            end_site_parents=np.frombuffer(es_parents, dtype=np.int64),
            end_site_offsets=np.array(es_offsets, dtype=np.float64).reshape(-1, 3),
            channels=tuple(channels),
        )
    except InvalidClipError as e:
        raise ParseError(str(e), spath, None) from None
    del names, offsets, channels
    rotations, translations, hint = _channels_to_motion(skeleton, values)
    del values
    if units is None:
        unit, guessed = guess_unit(skeleton_height(skeleton)), True
    else:
        unit, guessed = (units if isinstance(units, Unit) else parse_unit(units)), False
    try:
        return Clip(
            skeleton=skeleton,
            rotations=rotations,
            translations=translations,
            frame_time=frame_time,
            unit=unit,
            name=name,
            euler_hint=hint,
            unit_guessed=guessed,
        )
    except InvalidClipError as e:
        raise ParseError(str(e), spath, None) from None


def _frame_values(data: bytes, start: int, first_line: int, claimed: int, nchan: int, frames_line: int, path: str):
    """The ``(claimed, nchan)`` channel values of the data lines from byte ``start``.

    Two passes over chunks of whole lines: the first counts the lines and their values (and
    stops at the first line that is wrong), the second allocates exactly what is there and
    parses the numbers. Errors come in the order of the old line-by-line reader: frame count,
    values per line, then the first token that is not a number, then NaN or out-of-range values.
    """
    frames = 0
    wrong = None  # (frame, line, count) of the first line without nchan values
    beyond = None  # line of the first frame past the claimed count
    spans = []  # per chunk: start, stop, first line, frames before it, values in it
    for ch in chunks(data, start, first_line):
        n = ch.line_tokens.size
        if wrong is None:
            bad = np.flatnonzero(ch.line_tokens != nchan)
            if bad.size:
                k = int(bad[0])
                wrong = (frames + k, int(ch.line_number[k]), int(ch.line_tokens[k]))
        if beyond is None and frames + n > claimed:
            beyond = int(ch.line_number[claimed - frames])
        if n:
            spans.append((ch.start, ch.stop, ch.first_line, frames, int(ch.starts.size)))
        frames += n
    if frames < claimed:
        raise ParseError(f"the header claims {claimed} frames but the file holds {frames} (truncated?)", path, frames_line)
    if frames > claimed:
        raise ParseError(
            f"the header claims {claimed} frames but data goes on past them (line {beyond}); fix 'Frames:'", path, frames_line)
    if wrong is not None:
        k, line, count = wrong
        word = "few" if count < nchan else "many"
        raise ParseError(f"frame {k} has {count} values, too {word} for the {nchan} channels of the hierarchy", path, line)
    values = np.empty((claimed, nchan))
    flat = values.reshape(-1)
    odd = None  # (frame, line, value) of the first value that is not finite or out of range
    for a, b, line, f0, count in spans:
        got = floats(data, a, b, count)
        if got is None:
            got = _numbers_of(Chunk(data, a, b, line), f0, path)
        r0 = f0 * nchan
        flat[r0: r0 + count] = got
        if odd is None:
            out = ~(np.abs(got) <= MAX_ABS)
            if out.any():
                i = int(np.argmax(out))
                row = i // nchan
                ch = Chunk(data, a, b, line)
                odd = (f0 + row, int(ch.line_number[row]), float(got[i]))
    if odd is not None:
        k, line, v = odd
        if not np.isfinite(v):
            raise ParseError(f"frame {k} holds NaN or infinity", path, line)
        raise ParseError(f"frame {k}: {v:.6g} is beyond ±{MAX_ABS:g}, more than any capture holds", path, line)
    return values


def _tait_bryan(axes: str) -> bool:
    return len(axes) == 3 and len(set(axes)) == 3


def _euler_angles(q: np.ndarray, axes: str, hint: np.ndarray | None) -> np.ndarray:
    """Angles ``(T, n, len(axes))`` in degrees for quaternions ``(T, n, 4)``.

    Of the equivalent triples, the one nearest ``hint`` (the source's own angles) when given;
    otherwise scipy's principal one, unwrapped over time so that curves do not jump by 360.
    """
    shape = q.shape[:-1]
    full = axes
    if len(axes) < 3:  # pad to a 3-axis sequence; the padded angles are ~0 for such joints
        full = axes + "".join(a for a in "XYZ" if a not in axes)[: 3 - len(axes)]
    ang = Rotation.from_quat(q.reshape(-1, 4)).as_euler(full, degrees=True).reshape(shape + (3,))
    k = len(axes)
    if hint is None:
        return np.unwrap(ang[..., :k], period=360.0, axis=0)
    ref = hint[..., :k]
    cands = [ang]
    if len(axes) == 3:
        alt = ang.copy()
        alt[..., 0] += 180.0
        alt[..., 1] = (180.0 - ang[..., 1]) if _tait_bryan(axes) else -ang[..., 1]
        alt[..., 2] += 180.0
        cands.append(alt)
    best = None
    best_err = None
    for c in cands:
        c = c[..., :k]
        c = c + 360.0 * np.round((ref - c) / 360.0)
        err = np.abs(c - ref).max(axis=-1)
        if best is None:
            best, best_err = c, err
        else:
            take = err < best_err
            best = np.where(take[..., None], c, best)
            best_err = np.minimum(err, best_err)
    return best


def motion_to_channels(clip: Clip) -> np.ndarray:
    """The ``(T, C)`` channel values a BVH file of this clip holds, in skeleton channel order."""
    sk = clip.skeleton
    values = np.zeros((clip.frame_count, sk.channel_count))
    rot_groups, pos_groups = _layout(sk)
    for axis, (joints, cols) in pos_groups.items():
        values[:, cols] = clip.translations[:, joints, axis]
    for axes, (joints, cols) in rot_groups.items():
        hint = None if clip.euler_hint is None else clip.euler_hint[:, joints]
        values[:, cols] = _euler_angles(clip.rotations[:, joints], axes, hint)
    return values


def _fmt(x: float) -> str:
    s = format(x, ".9g")
    return "0" if s in ("-0", "0") else s


def _hierarchy_text(sk: Skeleton) -> tuple[list[str], list[int]]:
    """Header lines and the joint order they declare (depth first from each root)."""
    out = ["HIERARCHY"]
    order: list[int] = []
    sites: dict[int, list[int]] = {}
    for e, j in enumerate(sk.end_site_parents):
        sites.setdefault(int(j), []).append(e)
    # iterative depth-first walk: ("open", j, depth) then ("close", j, depth)
    todo = [("open", r, 0) for r in reversed(np.nonzero(sk.parents < 0)[0].tolist())]
    while todo:
        what, j, d = todo.pop()
        pad = "\t" * d
        if what == "close":
            for e in sites.get(j, []):
                out += [f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET " + " ".join(_fmt(v) for v in sk.end_site_offsets[e]), f"{pad}\t}}"]
            out.append(f"{pad}}}")
            continue
        order.append(j)
        out.append(f"{pad}{'ROOT' if sk.parents[j] < 0 else 'JOINT'} {sk.names[j]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET " + " ".join(_fmt(v) for v in sk.offsets[j]))
        ch = sk.channels[j]
        out.append(f"{pad}\tCHANNELS {len(ch)}" + "".join(" " + c for c in ch))
        todo.append(("close", j, d))
        for c in reversed(sk.children[j]):
            todo.append(("open", c, d + 1))
    return out, order


def write_bvh(clip: Clip, path, frame_time: str | None = None) -> Path:
    """Write ``clip`` as BVH to ``path`` atomically (a temporary file, then a rename).

    The hierarchy, channel layout and rotation orders are the skeleton's; values are printed with
    9 significant digits. ``frame_time`` overrides the printed Frame Time string.
    """
    sk = clip.skeleton
    header, order = _hierarchy_text(sk)
    values = motion_to_channels(clip)
    # reorder columns to the written joint order
    starts = np.cumsum([0] + [len(c) for c in sk.channels])
    cols = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in order]) if order else np.zeros(0, int)
    values = values[:, cols]
    values[np.abs(values) < 1e-9] = 0.0
    ft = frame_time if frame_time is not None else format(clip.frame_time, ".10g")
    header += ["MOTION", f"Frames: {clip.frame_count}", f"Frame Time: {ft}"]
    row = " ".join(["%.9g"] * values.shape[1])
    with atomic_writer(path, "w") as f:
        f.write("\n".join(header) + "\n")
        f.write("\n".join(row % tuple(r) for r in values.tolist()))
        f.write("\n")
    return Path(path)


def channels_to_motion(skeleton: Skeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations ``(T, J, 4)`` and translations ``(T, J, 3)`` of BVH channel values
    ``(T, C)`` (one row per frame, the skeleton's channel order), as `read_bvh` reads them."""
    rotations, translations, _ = _channels_to_motion(skeleton, values)
    return rotations, translations
