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

import itertools
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..codec import quat
from ..codec.clip import Clip
from ..codec.errors import InvalidClipError, ParseError
from ..codec.kinematics import skeleton_height
from ..codec.skeleton import POSITION_CHANNELS, ROTATION_CHANNELS, Skeleton
from ..codec.units import Unit, guess_unit, parse_unit
from ._text import read_text
from .atomic import atomic_writer

__all__ = ["read_bvh", "write_bvh"]

_KNOWN_CHANNELS = set(ROTATION_CHANNELS + POSITION_CHANNELS)


def _floats(tokens: list[str], count: int, what: str, path: str, line: int) -> list[float]:
    if len(tokens) != count:
        raise ParseError(f"{what} needs {count} numbers, found {len(tokens)}", path, line)
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise ParseError(f"{what}: {bad!r} is not a number", path, line) from None
    if not all(np.isfinite(values)):
        raise ParseError(f"{what} holds NaN or infinity", path, line)
    return values


def _is_float(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _parse_hierarchy(lines: list[str], path: str):
    """Joints, end sites and channels from the HIERARCHY section; returns the MOTION line index."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    es_parents: list[int] = []
    es_offsets: list[list[float]] = []
    # stack entries: joint index, or -2 for an End Site block; None before its "{"
    stack: list[int] = []
    pending: int | None = None  # a ROOT/JOINT/End Site waiting for its "{"
    seen_hierarchy = False
    first = 0
    while first < len(lines) and not lines[first].strip():
        first += 1
    if first == len(lines) or lines[first].split()[0].upper() != "HIERARCHY":
        raise ParseError("expected the keyword HIERARCHY at the start of a BVH file", path, first + 1)
    seen_hierarchy = True
    for i in range(first + 1, len(lines)):
        tokens = lines[i].split()
        if not tokens:
            continue
        lineno = i + 1
        key = tokens[0]
        upper = key.upper()
        if upper == "MOTION":
            if stack or pending is not None:
                raise ParseError("MOTION starts before every '{' of the hierarchy is closed", path, lineno)
            if not names:
                raise ParseError("the hierarchy holds no joint", path, lineno)
            return names, parents, offsets, channels, es_parents, es_offsets, i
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
            if name in names:
                raise ParseError(f"joint name {name!r} is used twice", path, lineno)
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
            values = _floats(tokens[1:], 3, "OFFSET", path, lineno)
            if stack[-1] == -2:
                es_offsets[-1] = values
            else:
                offsets[stack[-1]] = values
            continue
        if upper == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise ParseError("CHANNELS outside a joint block", path, lineno)
            if len(tokens) < 2 or not tokens[1].isdigit():
                raise ParseError("CHANNELS needs a count, then that many channel names", path, lineno)
            n = int(tokens[1])
            names_given = tokens[2:]
            if len(names_given) != n:
                raise ParseError(f"CHANNELS says {n} channels but names {len(names_given)}", path, lineno)
            fixed = []
            for c in names_given:
                canon = c[0].upper() + c[1:].lower() if c else c
                if canon not in _KNOWN_CHANNELS:
                    raise ParseError(f"unknown channel {c!r} (expected X/Y/Z position or rotation)", path, lineno)
                fixed.append(canon)
            if len(set(fixed)) != len(fixed):
                raise ParseError("a channel is named twice", path, lineno)
            channels[stack[-1]] = tuple(fixed)
            continue
        raise ParseError(f"unknown keyword {key!r} in the hierarchy", path, lineno)
    if not seen_hierarchy or not names:
        raise ParseError("the hierarchy holds no joint", path, None)
    raise ParseError("the file ends before the MOTION section (truncated?)", path, len(lines))


def _parse_header_value(line: str, key: str, path: str, lineno: int) -> str:
    text = line.strip()
    if not text.lower().startswith(key.lower()):
        raise ParseError(f"expected '{key}' here", path, lineno)
    value = text[len(key):].strip()
    if not value:
        raise ParseError(f"'{key}' has no value", path, lineno)
    return value


def read_bvh(path, units: str | Unit | None = None) -> Clip:
    """Read a BVH file into a `Clip`.

    Args:
        path: the file.
        units: the length unit of the file's numbers (``"cm"``, ``"m"``, ``"mm"``, ``"inch"``,
            ``"acclaim"``), or None to guess it from the skeleton's height (``clip.unit_guessed``).

    Raises:
        InputNotFoundError: the file is missing or a folder.
        ParseError: anything malformed, with the line it is on.
    """
    p, text = read_text(path)
    spath = str(p)
    lines = text.splitlines()
    names, parents, offsets, channels, es_parents, es_offsets, motion = _parse_hierarchy(lines, spath)
    for j, off in enumerate(offsets):
        if off is None:
            raise ParseError(f"joint {names[j]!r} has no OFFSET", spath, None)
    if any(o is None for o in es_offsets):
        raise ParseError("an End Site has no OFFSET", spath, None)
    # MOTION header: Frames, Frame Time (blank lines allowed between)
    i = motion + 1
    header: list[tuple[str, int]] = []
    while i < len(lines) and len(header) < 2:
        if lines[i].strip():
            header.append((lines[i], i + 1))
        i += 1
    if len(header) < 2:
        raise ParseError("MOTION needs 'Frames:' and 'Frame Time:' lines", spath, len(lines))
    frames_text = _parse_header_value(header[0][0], "Frames:", spath, header[0][1])
    time_text = _parse_header_value(header[1][0], "Frame Time:", spath, header[1][1])
    if not frames_text.isdigit():
        raise ParseError(f"'Frames:' must be a whole number, got {frames_text!r}", spath, header[0][1])
    claimed = int(frames_text)
    try:
        frame_time = float(time_text)
    except ValueError:
        raise ParseError(f"'Frame Time:' must be a number of seconds, got {time_text!r}", spath, header[1][1]) from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise ParseError(f"'Frame Time:' must be positive, got {time_text!r}", spath, header[1][1])
    first_data = i
    # Count the data lines before allocating anything for the claimed frame count.
    data_idx = [k for k in range(first_data, len(lines)) if lines[k].strip()]
    if claimed == 0:
        raise ParseError("'Frames:' is 0: the clip holds no motion", spath, header[0][1])
    if len(data_idx) < claimed:
        raise ParseError(
            f"the header claims {claimed} frames but the file holds {len(data_idx)} (truncated?)", spath, header[0][1]
        )
    if len(data_idx) > claimed:
        k = data_idx[claimed]
        raise ParseError(
            f"the header claims {claimed} frames but data goes on past them (line {k + 1}); fix 'Frames:'",
            spath,
            header[0][1],
        )
    nchan = sum(len(c) for c in channels)
    split = [lines[k].split() for k in data_idx]
    lens = np.fromiter(map(len, split), dtype=np.int64, count=len(split))
    bad = np.nonzero(lens != nchan)[0]
    if bad.size:
        k = int(bad[0])
        word = "few" if lens[k] < nchan else "many"
        raise ParseError(
            f"frame {k} has {int(lens[k])} values, too {word} for the {nchan} channels of the hierarchy",
            spath,
            data_idx[k] + 1,
        )
    try:
        values = np.array(list(itertools.chain.from_iterable(split)), dtype=np.float64).reshape(claimed, nchan)
    except ValueError:
        for k, toks in enumerate(split):
            for t in toks:
                if not _is_float(t):
                    raise ParseError(f"frame {k}: {t!r} is not a number", spath, data_idx[k] + 1) from None
        raise
    finite = np.isfinite(values)
    if not finite.all():
        k = int(np.nonzero(~finite.all(axis=1))[0][0])
        raise ParseError(f"frame {k} holds NaN or infinity", spath, data_idx[k] + 1)
    try:
        skeleton = Skeleton(
            names=tuple(names),
            parents=np.array(parents),
            offsets=np.array(offsets),
            end_site_parents=np.array(es_parents, dtype=np.int64),
            end_site_offsets=np.array(es_offsets, dtype=float).reshape(-1, 3),
            channels=tuple(channels),
        )
    except InvalidClipError as e:
        raise ParseError(str(e), spath, None) from None
    rotations, translations, hint = _channels_to_motion(skeleton, values)
    if units is None:
        unit, guessed = guess_unit(skeleton_height(skeleton)), True
    else:
        unit, guessed = (units if isinstance(units, Unit) else parse_unit(units)), False
    return Clip(
        skeleton=skeleton,
        rotations=rotations,
        translations=translations,
        frame_time=frame_time,
        unit=unit,
        name=p.stem,
        euler_hint=hint,
        unit_guessed=guessed,
    )


def _channel_columns(skeleton: Skeleton):
    """Per joint: (rotation column indices, their axes), (position column indices, their axes)."""
    col = 0
    out = []
    for ch in skeleton.channels:
        rot_cols, rot_axes, pos_cols, pos_axes = [], "", [], []
        for c in ch:
            if c in ROTATION_CHANNELS:
                rot_cols.append(col)
                rot_axes += c[0]
            else:
                pos_cols.append(col)
                pos_axes += c[0]
            col += 1
        out.append((rot_cols, rot_axes, pos_cols, pos_axes))
    return out


def _channels_to_motion(skeleton: Skeleton, values: np.ndarray):
    frames = values.shape[0]
    count = skeleton.joint_count
    rotations = np.zeros((frames, count, 4))
    rotations[..., 3] = 1.0
    translations = np.broadcast_to(skeleton.offsets, (frames, count, 3)).copy()
    hint = np.zeros((frames, count, 3))
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    for j, (rot_cols, rot_axes, pos_cols, pos_axes) in enumerate(_channel_columns(skeleton)):
        for c, a in zip(pos_cols, pos_axes):
            translations[:, j, "XYZ".index(a)] = values[:, c]
        if rot_axes:
            groups.setdefault(rot_axes, []).append((j, rot_cols))
    for axes, members in groups.items():
        joints = [m[0] for m in members]
        cols = np.array([m[1] for m in members])  # (n, k)
        angles = values[:, cols]  # (T, n, k)
        rotations[:, joints] = quat.from_euler(angles, axes)
        hint[:, joints, : len(axes)] = angles
    return rotations, translations, hint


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
    frames = clip.frame_count
    values = np.zeros((frames, sk.channel_count))
    layout = _channel_columns(sk)
    groups: dict[str, list[int]] = {}
    for j, (rot_cols, rot_axes, pos_cols, pos_axes) in enumerate(layout):
        for c, a in zip(pos_cols, pos_axes):
            values[:, c] = clip.translations[:, j, "XYZ".index(a)]
        if rot_axes:
            groups.setdefault(rot_axes, []).append(j)
    for axes, joints in groups.items():
        hint = None if clip.euler_hint is None else clip.euler_hint[:, joints]
        ang = _euler_angles(clip.rotations[:, joints], axes, hint)
        cols = np.array([layout[j][0] for j in joints])
        values[:, cols] = ang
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
