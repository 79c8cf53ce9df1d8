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

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..codec import quat
from ..codec.clip import Clip
from ..codec.errors import InputNotFoundError, InvalidClipError, InvalidParameterError, ParseError
from ..codec.skeleton import Skeleton
from ..codec.units import UNITS, Unit
from ._text import check_input, read_text

__all__ = ["read_asf", "read_amc", "find_asf", "AsfSkeleton"]

_ROT_DOFS = ("rx", "ry", "rz")
_POS_DOFS = ("tx", "ty", "tz")


class AsfSkeleton:
    """A parsed ASF file: the mocodec skeleton plus what AMC decoding needs per joint."""

    def __init__(self, path, skeleton, unit, degrees, dofs, axes, root_order, root_position, root_orientation):
        self.path = path
        self.skeleton: Skeleton = skeleton
        self.unit: Unit = unit
        self.degrees: bool = degrees
        self.dofs: list[tuple[str, ...]] = dofs  # per joint, AMC value order (root: its `order`)
        self.axes: np.ndarray = axes  # (J, 4) quaternions C per joint
        self.root_order = root_order
        self.root_position = root_position
        self.root_orientation = root_orientation


def _numbers(tokens, count, what, path, lineno):
    if len(tokens) < count:
        raise ParseError(f"{what} needs {count} numbers, found {len(tokens)}", path, lineno)
    try:
        values = [float(t) for t in tokens[:count]]
    except ValueError:
        raise ParseError(f"{what}: {' '.join(tokens[:count])!r} holds a value that is not a number", path, lineno) from None
    if not np.all(np.isfinite(values)):
        raise ParseError(f"{what} holds NaN or infinity", path, lineno)
    return values


def _euler_quat(angles, order: str, degrees: bool) -> np.ndarray:
    """Quaternion of angles applied about the axes of ``order`` in turn (extrinsic)."""
    return Rotation.from_euler(order.lower(), angles, degrees=degrees).as_quat()


def read_asf(path) -> AsfSkeleton:
    """Parse an ASF skeleton file."""
    p, text = read_text(path)
    spath = str(p)
    lines = text.splitlines()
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
    for i, raw in enumerate(lines):
        lineno = i + 1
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
                if length_scale <= 0:
                    raise ParseError("length must be positive", spath, lineno)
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
                root["axis"] = tokens[1].upper() if len(tokens) > 1 else "XYZ"
            elif key == "position":
                root["position"] = _numbers(tokens[1:], 3, "root position", spath, lineno)
            elif key == "orientation":
                root["orientation"] = _numbers(tokens[1:], 3, "root orientation", spath, lineno)
            else:
                raise ParseError(f"unknown keyword {tokens[0]!r} in :root", spath, lineno)
            continue
        if section == "bonedata":
            if key == "begin":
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
                current["name"] = tokens[1]
            elif key == "direction":
                current["direction"] = _numbers(tokens[1:], 3, "direction", spath, lineno)
            elif key == "length":
                current["length"] = _numbers(tokens[1:], 1, "length", spath, lineno)[0]
            elif key == "axis":
                angles = _numbers(tokens[1:], 3, "axis", spath, lineno)
                order = tokens[4].upper() if len(tokens) > 4 else "XYZ"
                if sorted(order) != ["X", "Y", "Z"]:
                    raise ParseError(f"axis order {order!r} must be a permutation of XYZ", spath, lineno)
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
    axes = np.zeros((count, 4))
    dofs: list[tuple[str, ...]] = []
    for j, n in enumerate(names):
        if n == "root":
            axes[j] = _euler_quat(root["orientation"], root["axis"], degrees)
            dofs.append(root["order"])
            continue
        b = bones[n]
        d = np.asarray(b["direction"])
        norm = np.linalg.norm(d)
        bone_vec[j] = d / norm * b["length"] if norm > 0 else 0.0
        axes[j] = _euler_quat(b["axis"][0], b["axis"][1], degrees)
        dofs.append(b["dof"])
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
    return AsfSkeleton(spath, skeleton, unit, degrees, dofs, axes, root["order"], root["position"], root["orientation"])


def find_asf(amc_path) -> Path:
    """The skeleton file of an AMC: the one ``.asf`` in its folder, else the best-named nearby one.

    Looks in the AMC's folder, then in its parent folder and the parent's subfolders (HDM05 keeps
    ``asf/`` beside ``amc/``). With several candidates, the one the AMC header names, else the one
    whose name shares the longest prefix with the AMC's (``HDM_bd.asf`` for
    ``HDM_bd_kick_001_120.amc``); a tie is an error that asks for ``--asf``.
    """
    amc = check_input(amc_path)
    folder = amc.parent
    cands = sorted(folder.glob("*.[aA][sS][fF]"))
    if not cands:
        parent = folder.parent
        cands = sorted(parent.glob("*.[aA][sS][fF]")) + sorted(parent.glob("*/*.[aA][sS][fF]"))
    if not cands:
        raise InputNotFoundError(f"{amc}: no .asf skeleton file found beside it; pass --asf SKELETON.asf", str(amc))
    if len(cands) == 1:
        return cands[0]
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
        return scores[0][1]
    raise InvalidParameterError(
        f"{amc}: several skeleton files could belong to it ({', '.join(c.name for c in cands[:5])}); pass --asf SKELETON.asf"
    )


def read_amc(path, asf=None, fps: float = 120.0) -> Clip:
    """Read an AMC motion with its ASF skeleton into a `Clip`.

    Args:
        path: the ``.amc`` file.
        asf: the ``.asf`` file, or an `AsfSkeleton` already read; default: `find_asf`.
        fps: frames per second (AMC does not store it); 120 for CMU and HDM05.
    """
    if not np.isfinite(fps) or fps <= 0:
        raise InvalidParameterError(f"fps must be a positive number, got {fps!r}")
    if asf is None:
        asf = find_asf(path)
    skel = asf if isinstance(asf, AsfSkeleton) else read_asf(asf)
    p, text = read_text(path)
    spath = str(p)
    sk = skel.skeleton
    degrees = skel.degrees
    # AMC value layout: per joint with dofs, a run of columns
    start: dict[str, tuple[int, int, int]] = {}
    col = 0
    for j, (n, dof) in enumerate(zip(sk.names, skel.dofs)):
        if dof:
            start[n] = (j, col, len(dof))
            col += len(dof)
    width = col
    lines = text.splitlines()
    frame_lines: list[int] = []
    body: list[tuple[int, list[str]]] = []
    for i, raw in enumerate(lines):
        s = raw.strip()
        if not s or s[0] in "#:":
            if s.upper().startswith(":RADIANS"):
                degrees = False
            elif s.upper().startswith(":DEGREES"):
                degrees = True
            continue
        toks = s.split()
        if len(toks) == 1 and toks[0].isdigit():
            frame_lines.append(i)
            continue
        if not frame_lines:
            raise ParseError(f"expected a frame number before {toks[0]!r}", spath, i + 1)
        body.append((i, toks))
    frames = len(frame_lines)
    if frames == 0:
        raise ParseError("no frames (expected lines with a frame number, then one line per bone)", spath, None)
    values = np.full((frames, width), np.nan)
    frame_of_line = np.searchsorted(np.array(frame_lines), [b[0] for b in body]) - 1
    flat: list[str] = []
    where: list[int] = []
    token_lines: list[int] = []
    for (i, toks), f in zip(body, frame_of_line):
        entry = start.get(toks[0])
        if entry is None:
            if toks[0] in sk.names:
                raise ParseError(f"bone {toks[0]!r} has no degrees of freedom in the ASF but has values here", spath, i + 1)
            raise ParseError(f"bone {toks[0]!r} is not in the skeleton {Path(skel.path).name}", spath, i + 1)
        _, c0, n = entry
        if len(toks) - 1 != n:
            word = "few" if len(toks) - 1 < n else "many"
            raise ParseError(f"bone {toks[0]!r} has {len(toks) - 1} values, too {word} for its {n} dofs", spath, i + 1)
        flat.extend(toks[1:])
        token_lines.extend([i] * n)
        base = f * width + c0
        where.extend(range(base, base + n))
    try:
        parsed = np.array(flat, dtype=np.float64)
    except ValueError:
        for i, toks in body:
            for t in toks[1:]:
                try:
                    float(t)
                except ValueError:
                    raise ParseError(f"{t!r} is not a number", spath, i + 1) from None
        raise
    values.reshape(-1)[np.array(where, dtype=np.int64)] = parsed
    bad = np.isnan(values)
    if bad.any() or not np.isfinite(parsed).all():
        nonfinite = ~np.isfinite(parsed)
        if nonfinite.any():
            k = int(np.nonzero(nonfinite)[0][0])
            f = where[k] // width
            raise ParseError(f"frame {f} holds NaN or infinity", spath, token_lines[k] + 1)
        f, c = np.argwhere(bad)[0]
        bone = next(n for n, (_, c0, k) in start.items() if c0 <= c < c0 + k)
        raise ParseError(f"frame {f} has no line for bone {bone!r}", spath, frame_lines[f] + 1)
    rotations, translations = _amc_motion(skel, values, start, degrees)
    return Clip(
        skeleton=sk,
        rotations=rotations,
        translations=translations,
        frame_time=1.0 / fps,
        unit=skel.unit,
        name=p.stem,
    )


def _amc_motion(skel: AsfSkeleton, values: np.ndarray, start, degrees: bool):
    sk = skel.skeleton
    frames = values.shape[0]
    count = sk.joint_count
    rotations = np.zeros((frames, count, 4))
    rotations[..., 3] = 1.0
    translations = np.broadcast_to(sk.offsets, (frames, count, 3)).copy()
    groups: dict[str, list[tuple[int, int]]] = {}
    for name, (j, c0, n) in start.items():
        dof = skel.dofs[j]
        order = "".join(d[1] for d in dof if d in _ROT_DOFS)
        if order:
            cols = [c0 + k for k, d in enumerate(dof) if d in _ROT_DOFS]
            groups.setdefault(order, []).append((j, cols))
        for k, d in enumerate(dof):
            if d in _POS_DOFS:  # root only (bones with translation dofs are rejected by read_asf)
                # AMC root translations are absolute (the ASF position is the rest pose only)
                translations[:, j, "xyz".index(d[1])] = values[:, c0 + k]
    for order, members in groups.items():
        joints = [m[0] for m in members]
        cols = np.array([m[1] for m in members])
        m = quat.from_euler(values[:, cols], order, degrees=degrees)  # (T, n, 4), extrinsic
        c = skel.axes[joints]
        rotations[:, joints] = quat.mul(quat.mul(c, m), quat.conj(c))
    return rotations, translations
