"""Acclaim ASF (skeleton) and AMC (motion) reading, as CMU and HDM05 write them.

The ASF/AMC model, and how it maps onto mocodec's joint model:

- Each bone has a ``direction`` and ``length`` (in rest-pose world axes) and an ``axis`` that
  orients its local frame: ``C = R(axis)``, Euler angles applied in the order the axis line names
  (``XYZ``: about x first, i.e. ``C = Rz · Ry · Rx``).
- An AMC line gives the bone's degrees of freedom in the order of its ``dof`` line; they form
  ``M`` the same way. The bone's world rotation is ``W = W_parent · C · M · C⁻¹``.
- So a mocodec joint per bone, whose frame is aligned with the world axes at rest (as in BVH),
  has local rotation ``C · M · C⁻¹``; its offset is the parent bone's ``direction · length`` (the
  bone starts where its parent ends); a leaf bone's end becomes an end site.
- Units: ASF ``:units length L`` means lengths are inches divided by L (CMU and HDM05: L = 0.45,
  so one unit is 0.0564 m). ``angle deg|rad`` in the ASF, ``:DEGREES``/``:RADIANS`` in the AMC.
- The frame rate is not stored in AMC files; it is a parameter (120 Hz for CMU and HDM05).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..codec.channels import POS_DOFS as _POS_DOFS
from ..codec.channels import ROT_DOFS as _ROT_DOFS
from ..codec.channels import amc_motion
from ..codec.clip import Clip
from ..codec.errors import InputNotFoundError, InvalidClipError, InvalidParameterError, ParseError
from ..codec.skeleton import Skeleton
from ..codec.units import UNITS, Unit
from ._text import (MAX_ABS, MAX_FRAME_TIME, MIN_FRAME_TIME, Chunk, check_input, chunks, encoding_of,
                    first_bad_number, floats, iter_lines, parse_number, read_bytes, read_text)

__all__ = ["read_asf", "read_amc", "find_asf", "choose_asf", "AsfSkeleton"]

_CONTROL = re.compile(r"[\x00-\x1f\x7f]")  # in a name that reaches a terminal
_AXES = {"".join(p) for p in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")}
# ``:units length L``: lengths are inches / L. CMU and HDM05 write 0.45; a scale outside this
# range would make a unit of less than a micrometre or more than a kilometre.
_LENGTH_SCALE = (1e-4, 1e4)


class AsfSkeleton:
    """A parsed ASF file: the mocodec skeleton plus what AMC decoding needs per joint.

    ``found`` says how the file was chosen for an AMC: ``"given"`` (named by the caller) or
    what `choose_asf` found (``"found beside the AMC"``, ...); error messages repeat it.
    """

    def __init__(self, path, skeleton, unit, degrees, dofs, axes, root_order, root_position, root_orientation,
                 found: str = "given"):
        self.path = path
        self.skeleton: Skeleton = skeleton
        self.unit: Unit = unit
        self.degrees: bool = degrees
        self.dofs: list[tuple[str, ...]] = dofs  # per joint, AMC value order (root: its `order`)
        self.axes: np.ndarray = axes  # (J, 4) quaternions C per joint
        self.root_order = root_order
        self.root_position = root_position
        self.root_orientation = root_orientation
        self.found = found

    def describe(self) -> str:
        """``HDM_bd.asf (found beside the AMC)``: the file, and how it was chosen unless given."""
        name = Path(self.path).name
        return name if self.found == "given" else f"{name} ({self.found}; pass --asf if it is not this clip's skeleton)"


def _numbers(tokens, count, what, path, lineno, limit=MAX_ABS):
    if len(tokens) < count:
        raise ParseError(f"{what} needs {count} numbers, found {len(tokens)}", path, lineno)
    return [parse_number(t, what, path, lineno, limit) for t in tokens[:count]]


def _axis_order(token: str, what: str, path: str, lineno: int) -> str:
    order = token.upper()
    if order not in _AXES:
        raise ParseError(f"{what} order {token!r} must be a permutation of XYZ", path, lineno)
    return order


def _euler_quats(angles: list, orders: list[str], degrees: bool) -> np.ndarray:
    """``(n, 4)`` quaternions of angle triples applied about the axes of their order in turn
    (extrinsic), one scipy call per distinct order."""
    out = np.zeros((len(angles), 4))
    if not angles:
        return out
    angles = np.asarray(angles, dtype=np.float64).reshape(-1, 3)
    orders = np.asarray(orders)
    for order in np.unique(orders):
        rows = np.flatnonzero(orders == order)
        out[rows] = Rotation.from_euler(str(order).lower(), angles[rows], degrees=degrees).as_quat()
    return out


def read_asf(path, found: str = "given") -> AsfSkeleton:
    """Parse an ASF skeleton file.

    Raises ParseError, naming the file and line, for anything malformed: also numbers that are
    not plain decimals, not finite or beyond ±1e9, a ``:units length`` outside 1e-4..1e4, and
    axis orders or dofs that are not a permutation of X, Y, Z or that repeat.
    """
    p, text = read_text(path)
    spath = str(p)
    section = None
    length_scale = 1.0
    degrees = True
    root = {"order": ("tx", "ty", "tz", "rx", "ry", "rz"), "axis": "XYZ", "position": [0.0] * 3, "orientation": [0.0] * 3}
    bones: dict[str, dict] = {}
    bone_order: list[str] = []
    current: dict | None = None
    hierarchy: dict[str, list[str]] = {}
    hierarchy_lines: dict[str, int] = {}
    in_hier = False
    for lineno, raw in iter_lines(text):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        key = tokens[0].lower()
        if key.startswith(":"):
            section = key[1:]
            if section not in ("version", "name", "units", "documentation", "root", "bonedata", "hierarchy", "skin"):
                raise ParseError(f"unknown ASF section {tokens[0]!r}", spath, lineno)
            continue
        if section == "units":
            if key == "length":
                length_scale = _numbers(tokens[1:], 1, "length", spath, lineno)[0]
                if not _LENGTH_SCALE[0] <= length_scale <= _LENGTH_SCALE[1]:
                    raise ParseError(f"length {length_scale:g} must be a positive scale from {_LENGTH_SCALE[0]:g} "
                                     f"to {_LENGTH_SCALE[1]:g} (lengths are inches divided by it; CMU writes 0.45)",
                                     spath, lineno)
            elif key == "angle":
                if len(tokens) < 2 or tokens[1].lower() not in ("deg", "rad"):
                    raise ParseError("angle must be 'deg' or 'rad'", spath, lineno)
                degrees = tokens[1].lower() == "deg"
            continue
        if section == "root":
            if key == "order":
                order = tuple(t.lower() for t in tokens[1:])
                if any(o not in _ROT_DOFS + _POS_DOFS for o in order) or len(set(order)) != len(order):
                    raise ParseError(f"root order {' '.join(tokens[1:])!r}: expected TX TY TZ RX RY RZ in some order", spath, lineno)
                root["order"] = order
            elif key == "axis":
                root["axis"] = _axis_order(tokens[1], "root axis", spath, lineno) if len(tokens) > 1 else "XYZ"
            elif key == "position":
                root["position"] = _numbers(tokens[1:], 3, "root position", spath, lineno)
            elif key == "orientation":
                root["orientation"] = _numbers(tokens[1:], 3, "root orientation", spath, lineno)
            else:
                raise ParseError(f"unknown keyword {tokens[0]!r} in :root", spath, lineno)
            continue
        if section == "bonedata":
            if key == "begin":
                if current is not None:
                    raise ParseError("'begin' inside a bone block: the block before has no 'end'", spath, lineno)
                current = {"dof": (), "direction": None, "length": None, "axis": ([0.0] * 3, "XYZ"), "line": lineno}
                continue
            if current is None:
                if key == "limits" or key.startswith("("):
                    continue
                raise ParseError(f"{tokens[0]!r} outside a begin/end bone block", spath, lineno)
            if key == "end":
                name = current.get("name")
                if not name:
                    raise ParseError("a bone block without a name", spath, current["line"])
                if current["direction"] is None or current["length"] is None:
                    raise ParseError(f"bone {name!r} lacks its direction or length", spath, current["line"])
                if name in bones or name == "root":
                    raise ParseError(f"bone name {name!r} is used twice", spath, current["line"])
                bones[name] = current
                bone_order.append(name)
                current = None
            elif key == "id":
                pass
            elif key == "name":
                if len(tokens) < 2:
                    raise ParseError("name without a value", spath, lineno)
                if _CONTROL.search(tokens[1]):
                    raise ParseError(f"bone name {tokens[1]!r} holds a control character", spath, lineno)
                current["name"] = tokens[1]
            elif key == "direction":
                current["direction"] = _numbers(tokens[1:], 3, "direction", spath, lineno)
            elif key == "length":
                current["length"] = _numbers(tokens[1:], 1, "length", spath, lineno)[0]
            elif key == "axis":
                angles = _numbers(tokens[1:], 3, "axis", spath, lineno)
                order = _axis_order(tokens[4], "axis", spath, lineno) if len(tokens) > 4 else "XYZ"
                current["axis"] = (angles, order)
            elif key == "dof":
                dof = tuple(t.lower() for t in tokens[1:])
                unknown = [d for d in dof if d not in _ROT_DOFS + _POS_DOFS + ("l",)]
                if unknown:
                    raise ParseError(f"unknown dof {unknown[0]!r}", spath, lineno)
                if any(d not in _ROT_DOFS for d in dof):
                    raise ParseError(
                        f"bone {current.get('name', '?')!r}: translation or length dofs on a bone are not supported", spath, lineno
                    )
                if len(set(dof)) != len(dof):
                    raise ParseError(f"bone {current.get('name', '?')!r}: a dof is named twice", spath, lineno)
                current["dof"] = dof
            elif key in ("limits", "bodymass", "cofmass") or key.startswith("("):
                pass
            else:
                raise ParseError(f"unknown keyword {tokens[0]!r} in a bone block", spath, lineno)
            continue
        if section == "hierarchy":
            if key == "begin":
                in_hier = True
            elif key == "end":
                in_hier = False
            elif in_hier:
                parent = tokens[0]
                if parent in hierarchy:
                    raise ParseError(f"{parent!r} has two hierarchy lines", spath, lineno)
                hierarchy[parent] = tokens[1:]
                hierarchy_lines[parent] = lineno
            else:
                raise ParseError("hierarchy entry outside begin/end", spath, lineno)
            continue
        # :version, :name, :documentation, :skin carry nothing we need
    del text
    if current is not None:
        raise ParseError("the last bone block has no 'end' (truncated?)", spath, current["line"])
    if not bones:
        raise ParseError("no :bonedata bones", spath, None)
    # joint order: root, then depth first through the hierarchy
    names: list[str] = []
    parents: list[int] = []
    stack = [("root", -1)]
    placed = set()
    while stack:
        name, par = stack.pop()
        if name in placed:
            raise ParseError(f"bone {name!r} appears twice in the hierarchy", spath, hierarchy_lines.get(name))
        if name != "root" and name not in bones:
            raise ParseError(f"the hierarchy names bone {name!r}, which :bonedata does not define", spath, None)
        placed.add(name)
        names.append(name)
        parents.append(par)
        idx = len(names) - 1
        for child in reversed(hierarchy.get(name, [])):
            stack.append((child, idx))
    missing = [b for b in bone_order if b not in placed]
    if missing:
        raise ParseError(f"bone {missing[0]!r} is not connected to the root in :hierarchy", spath, bones[missing[0]]["line"])
    count = len(names)
    bone_vec = np.zeros((count, 3))
    dofs: list[tuple[str, ...]] = []
    angles, orders = [], []
    for j, n in enumerate(names):
        if n == "root":
            angles.append(root["orientation"])
            orders.append(root["axis"])
            dofs.append(root["order"])
            continue
        b = bones[n]
        d = np.asarray(b["direction"])
        norm = np.linalg.norm(d)
        bone_vec[j] = d / norm * b["length"] if norm > 0 else 0.0
        angles.append(b["axis"][0])
        orders.append(b["axis"][1])
        dofs.append(b["dof"])
    axes = _euler_quats(angles, orders, degrees)
    par = np.array(parents)
    offsets = np.zeros((count, 3))
    offsets[1:] = bone_vec[par[1:]]
    offsets[0] = root["position"]
    kids = np.bincount(par[par >= 0], minlength=count)
    leaves = np.nonzero((kids == 0) & (np.arange(count) > 0))[0]
    channels = tuple(
        ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation") if j == 0 else ("Zrotation", "Yrotation", "Xrotation")
        for j in range(count)
    )
    try:
        skeleton = Skeleton(
            names=tuple(names),
            parents=par,
            offsets=offsets,
            end_site_parents=leaves,
            end_site_offsets=bone_vec[leaves],
            channels=channels,
        )
    except InvalidClipError as e:
        raise ParseError(str(e), spath, None) from None
    unit = UNITS["acclaim"] if abs(length_scale - 0.45) < 1e-12 else Unit(f"inch/{length_scale:g}", 0.0254 / length_scale)
    return AsfSkeleton(spath, skeleton, unit, degrees, dofs, axes, root["order"], root["position"], root["orientation"],
                       found=found)


_HEADER_ASF = re.compile(rb"^#!OML:ASF\s+(.+?)\s*$", re.MULTILINE)


def choose_asf(amc_path) -> tuple[Path, str]:
    """The skeleton file of an AMC and how it was found (the rules are `find_asf`'s):
    ``(path, reason)``, the reason one of ``"found beside the AMC"``, ``"found in ../asf"``
    (the only one near it), ``"named in the AMC's header"``, or ``"the one of 3 .asf files
    near the AMC whose name starts like the AMC's"``."""
    amc = check_input(amc_path)
    folder = amc.parent
    cands = [c for c in sorted(folder.glob("*.[aA][sS][fF]")) if c.is_file()]
    near = "beside the AMC"
    if not cands:
        parent = folder.parent
        cands = [c for c in sorted(parent.glob("*.[aA][sS][fF]")) + sorted(parent.glob("*/*.[aA][sS][fF]")) if c.is_file()]
        near = "near the AMC"
    if not cands:
        raise InputNotFoundError(f"{amc}: no .asf skeleton file found beside it; pass --asf SKELETON.asf", str(amc))
    if len(cands) == 1:
        c = cands[0]
        if c.parent == folder:
            return c, "found beside the AMC"
        rel = ".." if c.parent == folder.parent else "../" + c.parent.name
        return c, f"found in {rel}"
    # the header's "#!OML:ASF some\path\name.asf": only its file name is compared, never opened
    with open(amc, "rb") as f:
        head = f.read(4096)
    m = _HEADER_ASF.search(head)
    if m:
        named = re.split(rb"[\\/]", m.group(1))[-1].decode("latin-1").lower()
        hits = [c for c in cands if c.name.lower() == named]
        if len(hits) == 1:
            return hits[0], "named in the AMC's header"
    stem = amc.stem.lower()

    def common(a: str, b: str) -> int:
        n = 0
        for x, y in zip(a, b):
            if x != y:
                break
            n += 1
        return n

    scores = sorted(((common(c.stem.lower(), stem), c) for c in cands), key=lambda s: -s[0])
    if scores[0][0] >= 2 and scores[0][0] > scores[1][0]:
        return scores[0][1], f"the one of {len(cands)} .asf files {near} whose name starts like the AMC's"
    raise InvalidParameterError(
        f"{amc}: several skeleton files could belong to it ({', '.join(c.name for c in cands[:5])}); pass --asf SKELETON.asf"
    )


def find_asf(amc_path) -> Path:
    """The skeleton file of an AMC: the one ``.asf`` in its folder, else the best-named nearby one.

    Looks in the AMC's folder, then in its parent folder and the parent's subfolders (HDM05 keeps
    ``asf/`` beside ``amc/``). With several candidates, the one whose file name the AMC header
    (``#!OML:ASF ...``) names, else the one whose name shares the longest prefix with the AMC's
    (``HDM_bd.asf`` for ``HDM_bd_kick_001_120.amc``); a tie is an error that asks for ``--asf``.
    `choose_asf` also says which of these rules picked it.
    """
    return choose_asf(amc_path)[0]


def check_fps(fps) -> float:
    """``fps`` as a float when it is a frame rate a capture can have (1/60 Hz to 100 kHz)."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"fps must be a number of frames per second, got {fps!r}") from None
    if not (1.0 / MAX_FRAME_TIME <= value <= 1.0 / MIN_FRAME_TIME):
        raise InvalidParameterError(
            f"fps {fps!r} is not a frame rate a capture has: give 1/{MAX_FRAME_TIME:g} to {1 / MIN_FRAME_TIME:,.0f} Hz")
    return value


def read_amc(path, asf=None, fps: float = 120.0) -> Clip:
    """Read an AMC motion with its ASF skeleton into a `Clip`.

    Args:
        path: the ``.amc`` file.
        asf: the ``.asf`` file, or an `AsfSkeleton` already read; default: `find_asf`.
        fps: frames per second (AMC does not store it); 120 for CMU and HDM05; 1/60 to 100,000.

    Raises:
        InputNotFoundError: the AMC (or ASF) is missing, or no ASF is found for it.
        InvalidParameterError: ``fps`` out of range, or several ASF files could be its skeleton.
        ParseError: with the file and line: a malformed AMC or ASF, and an ASF whose bones do
            not match the AMC (a bone the ASF lacks, or a different number of values than the
            bone's dofs), named with the bone and the ASF used.

    Time and memory are linear in the file's size: the frame count is the frame lines the file
    holds, and the values are allocated only once every frame is known to hold a line per bone.
    """
    rate = check_fps(fps)
    if asf is None:
        asf_path, found = choose_asf(path)
        skel = read_asf(asf_path, found=found)
    else:
        skel = asf if isinstance(asf, AsfSkeleton) else read_asf(asf)
    p, data = read_bytes(path)
    spath = str(p)
    values, _, degrees = _amc_values(data, spath, skel)
    del data
    rotations, translations = amc_motion(skel.skeleton, skel.dofs, skel.axes, values, degrees)
    del values
    try:
        return Clip(
            skeleton=skel.skeleton,
            rotations=rotations,
            translations=translations,
            frame_time=1.0 / rate,
            unit=skel.unit,
            name=p.stem,
        )
    except InvalidClipError as e:
        raise ParseError(str(e), spath, None) from None


_DIGIT = np.zeros(256, dtype=bool)
_DIGIT[list(b"0123456789")] = True


class _AmcChunk:
    """One chunk of an AMC's lines, classified: comment/directive lines, frame-number lines and
    bone lines (the frame each belongs to and, with ``names``, its joint), as arrays of line
    indices into ``ch.line_first``."""

    def __init__(self, ch: Chunk, arr: np.ndarray, frames_before: int, names: "_Names | None" = None):
        self.ch = ch
        first = ch.line_first
        s0 = ch.starts[first]
        e0 = ch.ends[first]
        head = arr[s0]
        comment = (head == ord("#")) | (head == ord(":"))
        # a frame line: one token of ASCII digits (and-reduced over each token's bytes)
        cand = np.flatnonzero((ch.line_tokens == 1) & ~comment)
        frame = np.zeros(first.size, dtype=bool)
        if cand.size:
            spans = np.empty(2 * cand.size, dtype=np.int64)
            spans[0::2], spans[1::2] = s0[cand], e0[cand]
            frame[cand] = np.logical_and.reduceat(np.append(_DIGIT[arr], False), spans)[0::2]
        self.comment = np.flatnonzero(comment)
        self.frame_lines = np.flatnonzero(frame)
        self.bone_lines = np.flatnonzero(~comment & ~frame)
        # the frame each bone line belongs to: frame lines before it (global, 0-based)
        self.frame_of = frames_before + np.searchsorted(self.frame_lines, self.bone_lines) - 1
        self.values = ch.line_tokens[self.bone_lines] - 1
        if names is not None:
            self.joint = names.find(arr, s0[self.bone_lines], e0[self.bone_lines])


class _Names:
    """Joint names as one sorted fixed-width byte array: a chunk's bone tokens are looked up
    all at once (``searchsorted``), not one dict lookup per line."""

    def __init__(self, names: list[str], codec: str):
        keep = []
        for j, n in enumerate(names):
            try:
                keep.append((n.encode(codec), j))
            except UnicodeEncodeError:
                pass  # no AMC token in this encoding can name it
        self.width = max((len(b) for b, _ in keep), default=0)
        table = np.array([b for b, _ in keep], dtype=f"S{max(self.width, 1)}")
        order = np.argsort(table, kind="stable")
        self.sorted = table[order]
        self.joint = np.array([j for _, j in keep], dtype=np.int64)[order]

    def find(self, arr: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Joint index of each token ``arr[starts[i]:ends[i]]``, -1 where no joint has that name."""
        out = np.full(starts.size, -1, dtype=np.int64)
        w = self.width
        if not w or not starts.size:
            return out
        length = ends - starts
        cols = np.arange(w)
        idx = np.minimum(starts[:, None] + cols, arr.size - 1)
        keys = np.where(cols < length[:, None], arr[idx], 0).astype(np.uint8).view(f"S{w}").reshape(-1)
        pos = np.minimum(np.searchsorted(self.sorted, keys), self.sorted.size - 1)
        hit = (length <= w) & (self.sorted[pos] == keys)  # (a token holds no NUL: padding is safe)
        out[hit] = self.joint[pos[hit]]
        return out


def _amc_values(data: bytes, path: str, skel: AsfSkeleton):
    """``(values (T, width), columns per joint, degrees)`` of an AMC (see `read_amc`)."""
    sk = skel.skeleton
    asf_name = skel.describe()
    codec = encoding_of(data)
    names = _Names(sk.names, codec)
    ndof = np.array([len(d) for d in skel.dofs], dtype=np.int64)
    col0 = np.cumsum(ndof) - ndof
    width = int(ndof.sum())
    dof_joints = np.flatnonzero(ndof > 0)
    degrees = skel.degrees
    frames = 0
    parts = []  # per chunk: (start, stop, first line, frame-line count, bone lines: frame, joint)
    for ch in chunks(data, 0, 1):
        arr = np.frombuffer(data, dtype=np.uint8, count=ch.stop - ch.start, offset=ch.start)
        a = _AmcChunk(ch, arr, frames, names)
        for i in a.comment:
            t = ch.token(int(ch.line_first[i])).upper()
            if t.startswith(b":RADIANS"):
                degrees = False
            elif t.startswith(b":DEGREES"):
                degrees = True
        # the first wrong bone line, in file order: before any frame number, a bone the ASF
        # lacks or has no dofs for, or a different number of values than the bone's dofs
        j = a.joint
        n_ok = np.where(j >= 0, ndof[np.maximum(j, 0)], -1)
        wrong = (a.frame_of < 0) | (j < 0) | (n_ok <= 0) | (a.values != n_ok)
        if wrong.any():
            k = int(np.argmax(wrong))
            line_idx = int(a.bone_lines[k])
            line = int(ch.line_number[line_idx])
            name = ch.token(int(ch.line_first[line_idx])).decode(codec, "replace")
            if a.frame_of[k] < 0:
                raise ParseError(f"expected a frame number before {name!r}", path, line)
            if j[k] < 0:
                raise ParseError(f"bone {name!r} is not in the skeleton {asf_name}", path, line)
            n = int(ndof[j[k]])
            if n == 0:
                raise ParseError(f"bone {name!r} has no degrees of freedom in the skeleton {asf_name} but has values here", path, line)
            got = int(a.values[k])
            word = "few" if got < n else "many"
            raise ParseError(f"bone {name!r} has {got} values, too {word} for its {n} dofs in the skeleton {asf_name}", path, line)
        frames += a.frame_lines.size
        if ch.starts.size:
            parts.append((ch.start, ch.stop, ch.first_line, a.frame_lines.size, a.frame_of.astype(np.int64), j))
    if frames == 0:
        raise ParseError("no frames (expected lines with a frame number, then one line per bone)", path, None)
    # every frame holds one line per bone with dofs: checked before the values are allocated,
    # with arrays the size of the bone lines present (never of the frames a file claims)
    frame_of = np.concatenate([q[4] for q in parts]) if parts else np.zeros(0, dtype=np.int64)
    joint = np.concatenate([q[5] for q in parts]) if parts else np.zeros(0, dtype=np.int64)
    key = frame_of * sk.joint_count + joint
    order = np.argsort(key, kind="stable")
    ranked = key[order]
    again = order[1:][ranked[1:] == ranked[:-1]]  # a bone's second line in a frame (file order)
    del key, order, ranked
    first_again = int(frame_of[again].min()) if again.size else frames
    nb = dof_joints.size
    first_short = frames
    if again.size or frame_of.size != frames * nb:
        # without a repeated bone a frame is complete when it has nb lines
        present, count = np.unique(frame_of, return_counts=True)
        gap = np.flatnonzero(present != np.arange(present.size))
        first_short = int(gap[0]) if gap.size else present.size
        low = np.flatnonzero(count < nb)
        if low.size:
            first_short = min(first_short, int(present[low[0]]))
    if first_again < frames and first_again <= first_short:
        second = int(again[frame_of[again] == first_again].min())
        raise ParseError(f"bone {sk.names[joint[second]]!r} has a second line in frame {first_again}", path,
                         _bone_line_number(data, parts, second))
    if first_short < frames:
        present = set(joint[frame_of == first_short].tolist())
        bone = next(int(b) for b in dof_joints if int(b) not in present)
        raise ParseError(f"frame {first_short} has no line for bone {sk.names[bone]!r} of the skeleton {asf_name}", path,
                         _frame_line_number(data, parts, first_short))
    del frame_of, joint, again
    values = np.empty((frames, width))
    flat = values.reshape(-1)
    odd = None
    for a_start, a_stop, first_line, _, f_of, j in parts:
        ch = Chunk(data, a_start, a_stop, first_line)
        arr = np.frombuffer(data, dtype=np.uint8, count=a_stop - a_start, offset=a_start)
        ac = _AmcChunk(ch, arr, 0)
        counts = ndof[j]
        got = _value_tokens(ch, arr, ac, int(counts.sum()), path, codec)
        base = f_of * width + col0[j]
        offs = np.cumsum(counts) - counts
        dest = np.repeat(base - offs, counts) + np.arange(int(counts.sum()))
        flat[dest] = got
        if odd is None:
            out = ~(np.abs(got) <= MAX_ABS)
            if out.any():
                i = int(np.argmax(out))
                k = int(np.searchsorted(offs, i, side="right")) - 1
                odd = (float(got[i]), sk.names[j[k]], int(f_of[k]), int(ch.line_number[ac.bone_lines[k]]))
    if odd is not None:
        v, bone, f, line = odd
        if not np.isfinite(v):
            raise ParseError(f"frame {f} holds NaN or infinity (bone {bone!r})", path, line)
        raise ParseError(f"frame {f}, bone {bone!r}: {v:.6g} is beyond ±{MAX_ABS:g}, more than any capture holds", path, line)
    start = {sk.names[j]: (int(j), int(col0[j]), int(ndof[j])) for j in dof_joints}
    return values, start, degrees


def _value_tokens(ch: Chunk, arr: np.ndarray, ac: _AmcChunk, count: int, path: str, codec: str) -> np.ndarray:
    """The numbers on the bone lines of a chunk, in file order: everything else (comments,
    frame numbers, bone names) blanked out, then numpy's parser on the rest."""
    first = ch.line_first
    last_token = first + ch.line_tokens - 1
    skip_lines = np.concatenate([ac.comment, ac.frame_lines])
    lo = np.concatenate([ch.starts[first[skip_lines]], ch.starts[first[ac.bone_lines]]])
    hi = np.concatenate([ch.ends[last_token[skip_lines]], ch.ends[first[ac.bone_lines]]])
    edge = np.zeros(arr.size + 1, dtype=np.int8)
    edge[lo] = 1  # token starts and ends never coincide: a token ends at whitespace
    edge[hi] = -1
    keep = np.where(np.cumsum(edge[:-1], dtype=np.int32) > 0, np.uint8(32), arr)
    buf = keep.tobytes()
    del keep, edge
    got = floats(buf, 0, len(buf), count)
    if got is not None:
        return got
    # the first token that is not a number, with its line
    for k, li in enumerate(ac.bone_lines):
        t0 = int(first[li])
        tokens = [ch.token(t) for t in range(t0 + 1, t0 + int(ch.line_tokens[li]))]
        i = first_bad_number(tokens)
        if i is not None:
            raise ParseError(f"{tokens[i].decode(codec, 'replace')!r} is not a number", path, int(ch.line_number[li]))
    return np.array([float(t) for t in buf.split()])  # numpy refused valid text: parse one by one


def _bone_line_number(data: bytes, parts, index: int) -> int:
    """The line number of the ``index``-th bone line of the file."""
    for a_start, a_stop, first_line, _, f_of, _ in parts:
        if index < f_of.size:
            ch = Chunk(data, a_start, a_stop, first_line)
            arr = np.frombuffer(data, dtype=np.uint8, count=a_stop - a_start, offset=a_start)
            return int(ch.line_number[_AmcChunk(ch, arr, 0).bone_lines[index]])
        index -= f_of.size
    return None


def _frame_line_number(data: bytes, parts, frame: int) -> int:
    """The line number of the frame-number line that starts frame ``frame``."""
    for a_start, a_stop, first_line, nframes, _, _ in parts:
        if frame < nframes:
            ch = Chunk(data, a_start, a_stop, first_line)
            arr = np.frombuffer(data, dtype=np.uint8, count=a_stop - a_start, offset=a_start)
            return int(ch.line_number[_AmcChunk(ch, arr, 0).frame_lines[frame]])
        frame -= nframes
    return None
