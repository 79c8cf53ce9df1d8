"""The encoder: a clip to its bytes. First its decisions (`plan_encoding`): which tracks are
coded, the lattice steps that meet the error bound, the keyframes and chunks, and the integer
streams that result; then `encode` lays them out as frames (`layout`) and decodes them back.

The bound is what `metrics.bound_errors` measures: ACL's metric (virtual vertices ``shell`` along
each joint's local axes, object space) and the world position of every joint and end site, every
frame. Every check here runs on `metrics.JointPoints` (each joint's origin, shell vertices and end
sites). The plan tightens until the decoded motion is within the bound everywhere and raises if
its final check fails; `encode` returns only bytes that decode to that motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from . import quat
from .clip import Clip
from .decoder import ClipDecoder, basis_matrix
from .errors import InvalidParameterError
from .keyframes import METHODS, select_keyframes, uniform
from .kinematics import forward_kinematics
from .lattice import Quantized, bases_for, chunk_of_frames, dequantize, quantize, splice
from .layout import FORMAT_VERSION, compress, pack_chunk, pack_meta, uncoded_rotations, uncoded_translations, zstd_level
from .metrics import ACL_SHELL_MM, JointPoints, point_errors, points_worst
from .repair import repair
from .streams import join, spline_prediction, split

__all__ = ["EncoderSettings", "Plan", "plan_encoding", "chunk_streams", "rebuild", "levers", "DEFAULT_METHOD",
           "EncodedClip", "encode", "WRITER"]

# The encoder's default keyframe selector: the best LRI-based one of issue 3's evaluation.
DEFAULT_METHOD = "lri-greedy"


EFFORTS = ("default", "high")


@dataclass(frozen=True)
class EncoderSettings:
    """What the encoder is asked for. Every field has a unit and a default.

    Attributes:
        max_error_mm: the bound, millimetres, on ACL's shell and on the world position of every
            joint and end site (default 0.1 mm = ACL's 0.01 cm).
        shell_mm: virtual vertex distance from each joint, millimetres (default 30 = ACL's 3 cm).
        keyframes: number of keyframes; None lets the encoder choose the smallest file.
        keyframe_ratio: keyframes as a fraction of frames (instead of ``keyframes``).
        method: keyframe selector (`keyframes.METHODS`), default ``lri-greedy``.
        residuals: False for keyframes only: the bound is met by keyframe placement alone. True
            allows residuals; from 0.25 mm up the encoder also tries keyframes only and keeps the
            smaller plan, which the file then records.
        chunk_frames: target frames per chunk, the unit of random access (default 256).
        effort: ``"default"``, or ``"high"`` to also grow each joint's step while the checked
            bound still holds, or while `repair` can mend what that breaks (many more
            quantization passes: about 6 % smaller, 20 to 35 times slower); the container then
            compresses at a higher zstd level too.
    """

    max_error_mm: float = 0.1
    shell_mm: float = ACL_SHELL_MM
    keyframes: int | None = None
    keyframe_ratio: float | None = None
    method: str = DEFAULT_METHOD
    residuals: bool = True
    chunk_frames: int = 256
    effort: str = "default"

    def __post_init__(self):
        if self.effort not in EFFORTS:
            raise InvalidParameterError(f"effort must be one of {', '.join(EFFORTS)}, got {self.effort!r}")
        if not np.isfinite(self.max_error_mm) or self.max_error_mm <= 0:
            raise InvalidParameterError(f"max_error must be a positive number of millimetres, got {self.max_error_mm!r}")
        if not np.isfinite(self.shell_mm) or self.shell_mm <= 0:
            raise InvalidParameterError(f"shell distance must be positive, got {self.shell_mm!r}")
        if self.method not in METHODS:
            raise InvalidParameterError(f"unknown keyframe method {self.method!r}; choose one of {', '.join(METHODS)}")
        if self.keyframes is not None and self.keyframe_ratio is not None:
            raise InvalidParameterError("give keyframes or keyframe_ratio, not both")
        if self.keyframe_ratio is not None and not (0 < self.keyframe_ratio <= 1):
            raise InvalidParameterError(f"keyframe_ratio must be in (0, 1], got {self.keyframe_ratio!r}")
        if self.keyframes is not None and self.keyframes < 2:
            raise InvalidParameterError(f"keyframes must be at least 2, got {self.keyframes!r}")
        if int(self.chunk_frames) < 2:
            raise InvalidParameterError(f"chunk_frames must be at least 2, got {self.chunk_frames!r}")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class Plan:
    """Everything the container stores for one clip, before bytes."""

    lattice: Quantized
    keys: np.ndarray  # sorted frame indices, every chunk's first and last frame included
    chunk_starts: np.ndarray  # (C,) first frame of each chunk
    const_rotations: np.ndarray  # (J, 4) used for joints whose rotation is not coded
    const_translations: np.ndarray  # (J, 3) used for joints whose translation is not coded
    max_error_mm: float  # measured worst error of the decoded motion (shell, joint and end-site positions)
    worst_joint: int
    worst_frame: int
    residuals: bool
    stats: dict = field(default_factory=dict)
    decoded: tuple | None = None  # the motion whose error was measured: (T, J, 4), (T, J, 3)
    bases: dict = field(default_factory=dict)  # chart bases stored: {index in rot_joints: float32 quaternion}


def levers(skeleton, shell: float) -> np.ndarray:
    """Per joint: the farthest any point below it (itself included) reaches, at rest: a joint
    below plus the shell, or an end site below.

    A rotation error of e radians at joint j moves those points by up to ``lever_j * e``.
    """
    count = skeleton.joint_count
    rest = skeleton.rest_positions(end_sites=True)
    # every point with the joint it hangs from and what it adds: the shell for a joint, nothing for an end site
    owner = np.concatenate([np.arange(count), skeleton.end_site_parents])
    extra = np.concatenate([np.full(count, shell), np.zeros(skeleton.end_site_parents.size)])
    lever = np.full(count, shell)
    point = np.arange(owner.size)
    anc = owner
    while point.size:  # one ancestor level up per pass, every point at once: depth passes
        np.maximum.at(lever, anc, np.linalg.norm(rest[point] - rest[anc], axis=1) + extra[point])
        anc = skeleton.parents[anc]
        keep = anc >= 0
        point, anc = point[keep], anc[keep]
    return lever


def chart_bases(rotations: np.ndarray, rot_joints: np.ndarray):
    """Per coded joint, the chart basis (`lattice.bases_for`), as matrices ``(R, 3, 3)`` and as
    the float32 quaternions the file stores ``{index in rot_joints: (4,)}``; the matrices are
    made from the stored quaternions, so encoder and decoder use the same."""
    mats = np.broadcast_to(np.eye(3), (rot_joints.size, 3, 3)).copy()
    q = quat.continuous(rotations[:, rot_joints], axis=0)
    found, vectors = bases_for(np.swapaxes(quat.to_mrp(q), 0, 1))
    idx = np.nonzero(found)[0]
    if idx.size == 0:
        return mats, {}
    bq = Rotation.from_matrix(vectors[idx]).as_quat().astype(np.float32)
    stored = {int(i): bq[k] for k, i in enumerate(idx)}
    for k, i in enumerate(idx):
        mats[i] = basis_matrix(bq[k])
    return mats, stored


def _coded_tracks(clip, tol: float, lever: np.ndarray):
    """Joints whose rotation / translation must be coded: they change by more than ``tol``."""
    rot = clip.rotations
    dev = quat.angle(quat.mul(quat.conj(rot[:1]), rot)).max(axis=0) * lever  # worst displacement
    rot_joints = np.nonzero(dev > tol)[0]
    has_pos = clip.skeleton.has_position
    tr_dev = np.linalg.norm(clip.translations - clip.translations[:1], axis=-1).max(axis=0)
    tr_joints = np.nonzero(has_pos & (tr_dev > tol))[0]
    return rot_joints, tr_joints


def _snapped_translations(clip, tr_joints, tol: float) -> np.ndarray:
    """The translations uncoded joints keep, ``(J, 3)``: the first frame's, or the joint's rest
    offset where that is within ``tol``. Exporters write position channels equal to the offset
    plus noise (Bandai: 1e-6 cm); the offset stores as the skeleton's own short numbers, and the
    final check covers the difference."""
    const = clip.translations[0].copy()
    offsets = clip.skeleton.offsets
    near = np.abs(const - offsets).max(axis=1) <= tol
    near[tr_joints] = False
    const[near] = offsets[near]
    return const


def _chunk_starts(frames: int, chunk_frames: int) -> np.ndarray:
    count = max(1, int(round(frames / chunk_frames)))
    return np.unique(np.round(np.linspace(0, frames, count + 1)[:-1]).astype(np.int64))


def rebuild(lat: Quantized, keys: np.ndarray, chunk_starts: np.ndarray, frames: int, residuals: bool,
            const_rot: np.ndarray, const_tr: np.ndarray):
    """The decoded motion ``(T, J, 4), (T, J, 3)`` for a plan, through the same stream code as
    the decoder (keys-only plans have zero residuals)."""
    ints = np.concatenate([lat.rot_ints.reshape(frames, -1), lat.tr_ints.reshape(frames, -1)], axis=1)
    if not residuals:
        ints = _keys_only(ints, keys, chunk_starts, frames)
    R, P = lat.rot_joints.size, lat.tr_joints.size
    rot_i = ints[:, : 3 * R].reshape(frames, R, 3)
    tr_i = ints[:, 3 * R :].reshape(frames, P, 3)
    rot, tr = dequantize(lat.rot_steps, lat.rot_ref, rot_i, lat.tr_steps, tr_i, chunk_starts, lat.rot_bases)
    out_r = np.broadcast_to(const_rot, (frames,) + const_rot.shape).copy()
    out_t = np.broadcast_to(const_tr, (frames,) + const_tr.shape).copy()
    out_r[:, lat.rot_joints] = rot
    out_t[:, lat.tr_joints] = tr
    return out_r, out_t


def _keys_only(ints, keys, chunk_starts, frames):
    out = np.empty_like(ints)
    bounds = np.append(chunk_starts, frames)
    for c in range(chunk_starts.size):
        a, b = bounds[c], bounds[c + 1]
        k = keys[(keys >= a) & (keys < b)] - a
        ks, _ = split(ints[a:b], k)
        out[a:b] = join(ks, np.zeros((b - a - k.size, ints.shape[1]), dtype=np.int64), k, b - a)
    return out


def chunk_streams(plan: Plan, frames: int):
    """Per chunk: (start, length, chunk-relative keys, ref ints (R, 3), key stream, residual stream)."""
    lat = plan.lattice
    ints = np.concatenate([lat.rot_ints.reshape(frames, -1), lat.tr_ints.reshape(frames, -1)], axis=1)
    bounds = np.append(plan.chunk_starts, frames)
    out = []
    for c in range(plan.chunk_starts.size):
        a, b = int(bounds[c]), int(bounds[c + 1])
        k = plan.keys[(plan.keys >= a) & (plan.keys < b)] - a
        ks, rs = split(ints[a:b], k)
        if not plan.residuals:
            rs = rs[:0]
        out.append((a, b - a, k, lat.rot_ref[c], ks, rs))
    return out


def _steps(scale: float, lever: np.ndarray, rot_joints, tr_joints):
    """Lattice steps: each joint's rotation error times its lever gets the same share; an MRP
    step is a quarter of the angle step (mrp = axis tan(angle / 4)). Rounded down to float32."""
    return _float32_down(0.25 * scale / lever[rot_joints]), _float32_down(np.full(tr_joints.size, scale))


def _float32_down(x: np.ndarray) -> np.ndarray:
    """The nearest float32 at or below x, as float64: steps store in 4 bytes, exactly."""
    f = x.astype(np.float32)
    f = np.where(f.astype(np.float64) > x, np.nextafter(f, np.float32(0)), f)
    return f.astype(np.float64)


def _measure(skeleton, world, rotations, translations, points):
    """Exact errors ``(T, J)`` of decoded local motion (`metrics.point_errors`)."""
    wr, wp = forward_kinematics(skeleton, rotations, translations)
    return point_errors(world[0], world[1], wr, wp, points, np.arange(skeleton.joint_count))


def plan_encoding(clip, settings: EncoderSettings, size_of=None) -> Plan:
    """Decide tracks, steps, keyframes and chunks so the decoded clip meets the bound.

    ``size_of(plan) -> bytes`` (supplied by the container) ranks keyframe layouts by the size
    they compress to; without it the entropy of the streams is used.
    """
    sk = clip.skeleton
    frames = clip.frame_count
    mm = clip.unit.mm
    # a hair under the bound: decoders may differ from the encoder's own decode by a few ulps
    # (SPEC.md 6.4), which must never tip a bone-frame over it
    bound = settings.max_error_mm / mm * (1.0 - 1e-9)
    shell = settings.shell_mm / mm
    points = JointPoints.of(sk, shell)
    by_joint = np.arange(sk.joint_count)[:, None]  # joint of each row of joint-major arrays
    world = forward_kinematics(sk, clip.rotations, clip.translations)
    world_r_jm = np.ascontiguousarray(np.swapaxes(world[0], 0, 1))  # joint-major, as quantize's
    world_p_jm = np.ascontiguousarray(np.swapaxes(world[1], 0, 1))
    world4 = (world[0], world[1], world_r_jm, world_p_jm)
    lever = levers(sk, shell)
    rot_joints, tr_joints = _coded_tracks(clip, 0.01 * bound, lever)
    const_rot = clip.rotations[0].copy()
    const_tr = _snapped_translations(clip, tr_joints, 0.01 * bound)
    starts = _chunk_starts(frames, int(settings.chunk_frames))
    ends = np.append(starts[1:] - 1, frames - 1)
    size_of = size_of or _entropy_bytes

    bases, basis_quats = chart_bases(clip.rotations, rot_joints)

    chunk_of = chunk_of_frames(starts, frames)

    def quantize_rows(rs, ts, rows, sub_starts, force=None):
        """`quantize` of the clip's frames ``rows`` (all when None), chunks starting at ``sub_starts``."""
        if rows is None:
            return quantize(sk, world[0], world[1], clip.rotations, const_tr[None], rot_joints, rs, tr_joints, ts,
                            sub_starts, bases, force)
        return quantize(sk, world[0][rows], world[1][rows], clip.rotations[rows], const_tr[None], rot_joints, rs,
                        tr_joints, ts, sub_starts, bases, force)

    def lattice_with(rs, ts, force=None, only=None, base=None):
        if only is None:
            lat = quantize_rows(rs, ts, None, starts, force)
        else:  # requantize frames ``only`` of ``base`` (with their chunks' first frames) and splice them in
            chunks = np.unique(chunk_of[only])
            whole = chunks[np.isin(starts[chunks], only)]
            rows = np.unique(np.concatenate([starts[chunks], only] + [np.arange(starts[c], ends[c] + 1) for c in whole]))
            sub_starts = np.searchsorted(rows, starts[chunks])
            sub_force = (np.searchsorted(rows, force[0]), force[1], force[2])
            part = quantize_rows(rs, ts, rows, sub_starts, sub_force)
            lat = splice(base, part, rows, chunks)
            _check_range(part, settings)
            return lat, rows
        _check_range(lat, settings)
        return lat

    def lattice_for(scale):
        return lattice_with(*_steps(scale, lever, rot_joints, tr_joints))

    def check(lat, keys, residuals):
        if residuals:  # every frame decodes to its lattice value: quantize's own FK is the decoder's
            return points_worst(world_r_jm, world_p_jm, lat.jm_world_rotations, lat.jm_world_positions, points, by_joint).T
        r, t = rebuild(lat, keys, starts, frames, residuals, const_rot, const_tr)
        return _measure(sk, world, r, t, points)

    cached: dict = {}

    # from KEYS_ONLY_FROM_MM up (or when asked) a keyframes-only plan is made too, and the pass
    # that tells the scale holding the bound is its lattice: every frame, at a share of the bound
    keys_only = not settings.residuals or (_key_count(settings, frames) is None and settings.max_error_mm >= KEYS_ONLY_FROM_MM
                                           and frames > 2)

    def hold_scale():
        """The scale that holds the bound, from one pass (`SCALE_GUESS`, or the keys-only lattice
        at `KEYS_ONLY_LATTICE` of the bound): the one that puts a high quantile of its errors
        (`HOLD_QUANTILE`) at `HOLD_AT` of the bound. From four chunks up, every other chunk is
        enough to tell it, where the pass is not the keys-only lattice."""
        if "hold" not in cached:
            if keys_only:
                scale, rows, probe = KEYS_ONLY_LATTICE * bound, np.arange(frames), starts
            else:
                scale, probe = SCALE_GUESS * bound, (starts[::2] if starts.size >= 4 else starts)
                rows = np.concatenate([np.arange(a, ends[c] + 1) for c, a in enumerate(starts) if a in probe])
            part = quantize_rows(*_steps(scale, lever, rot_joints, tr_joints), None if keys_only else rows,
                                 probe if keys_only else np.searchsorted(rows, probe))
            _check_range(part, settings)
            q, worst = _hold_quantile(world_r_jm[:, rows], world_p_jm[:, rows], part.jm_world_rotations,
                                      part.jm_world_positions, points, by_joint)
            stats["passes"] += 1
            stats["trace"] = [(scale / bound, q / bound)]
            cached["hold"] = scale * HOLD_AT * bound / max(q, 1e-30)
            if keys_only:
                cached["keys_lattice"] = (part, worst, scale)
        return cached["hold"]

    def keys_only_errors(lat, keys, rows):
        """The worst error of the keys-only decode at each of the frames ``rows`` (sorted),
        computed for those frames alone: the spline through each chunk's key integers
        (`streams`), then dequantized and forward kinematics, as `rebuild` and `_measure` do for
        every frame. Exact where over the bound; elsewhere a bound under it (`points_worst`'s)."""
        ints = cached.get("ints")
        if ints is None or cached.get("ints_of") is not lat:
            ints = np.concatenate([lat.rot_ints.reshape(frames, -1), lat.tr_ints.reshape(frames, -1)], axis=1)
            cached["ints"], cached["ints_of"] = ints, lat
        sub = ints[rows]
        is_key = np.zeros(frames, dtype=bool)
        is_key[keys] = True
        c_of = chunk_of[rows]
        between = ~is_key[rows]
        for c in np.unique(c_of[between]):
            sel = np.nonzero(between & (c_of == c))[0]
            k = keys[(keys >= starts[c]) & (keys <= ends[c])]
            sub[sel] = spline_prediction(k - starts[c], ints[k], rows[sel] - starts[c])
        R, P = lat.rot_joints.size, lat.tr_joints.size
        rot, tr = dequantize(lat.rot_steps, lat.rot_ref, sub[:, : 3 * R].reshape(rows.size, R, 3), lat.tr_steps,
                             sub[:, 3 * R :].reshape(rows.size, P, 3), None, lat.rot_bases, chunk=c_of)
        out_r = np.broadcast_to(const_rot, (rows.size,) + const_rot.shape).copy()
        out_t = np.broadcast_to(const_tr, (rows.size,) + const_tr.shape).copy()
        out_r[:, lat.rot_joints] = rot
        out_t[:, lat.tr_joints] = tr
        wr, wp = forward_kinematics(sk, out_r, out_t)
        W, P = world[0][rows], world[1][rows]
        dot = np.abs(np.einsum("...k,...k->...", W, wr))
        dp = P - wp
        upper = 2.0 * points.reach * np.sqrt(np.maximum(0.0, 1.0 - dot * dot)) + np.sqrt(np.einsum("...k,...k->...", dp, dp))
        over = np.nonzero(upper > bound)
        if over[0].size:
            upper[over] = point_errors(W[over], P[over], wr[over], wp[over], points, over[1])
        return upper.max(axis=1)

    def keys_only_search():
        """Keyframes only: a lattice at `KEYS_ONLY_LATTICE` of the bound (interpolation between
        keys has the rest of it); then either the requested number of keys from the selector,
        or evenly spaced keys for 2 % of the frames refined where the keys-only decode breaks
        the bound (`_refine_keys`)."""
        hold_scale()
        lat, worst, scale = cached["keys_lattice"]
        while worst > bound:  # every frame a key must hold the bound, or the refinement could not end
            scale *= 0.7
            lat = lattice_for(scale)
            worst = float(check(lat, None, True).max())
            stats["passes"] += 1
        wanted = _key_count(settings, frames)
        if wanted is not None:
            keys = _with_ends(_select(clip, wanted, settings.method), starts, ends)
            err = check(lat, keys, False)
            if float(err.max()) > bound:
                t, j = np.unravel_index(int(np.argmax(err)), err.shape)
                raise InvalidParameterError(
                    f"clip {clip.name!r}: {keys.size} keyframes without residuals cannot meet the bound of "
                    f"{settings.max_error_mm:g} mm (worst {float(err[t, j]) * mm:.3g} mm at joint "
                    f"{sk.names[j]!r}, frame {t}); leave out --keyframes/--keyframe-ratio to let the encoder "
                    f"place as many as the bound needs, loosen --max-error, or keep the residuals")
            return lat, keys, err
        seed = _with_ends(uniform(frames, max(2, int(KEYS_ONLY_SEED * frames))), starts, ends)
        keys = _refine_keys(seed, lambda keys, rows: keys_only_errors(lat, keys, rows), frames, bound, stats)
        err = check(lat, keys, False)  # every frame, through the decoder's own code
        while float(err.max()) > bound:  # never seen: the frames' own errors are the same numbers
            keys = np.union1d(keys, np.nonzero(err.max(axis=1) > bound)[0])
            err = check(lat, keys, False)
        return lat, keys, err

    stats: dict = {"passes": 0}
    residuals = settings.residuals
    if residuals:
        error_of = lambda lat: check(lat, None, True)  # noqa: E731
        if settings.effort == "high":
            lat, err = _search_scale(lattice_for, error_of, bound, stats)
            lat = _grow_steps(lat, lattice_with, error_of, bound, stats)
            err = error_of(lat)
            for factor in BOLDER_HIGH:  # the boldest that can be mended
                bolder = _bolder(sk, world4, lat.rot_steps * factor, lat.tr_steps, lattice_with, bound, points, starts, stats)
                if bolder is not None:
                    lat, err = bolder
                    break
            lat, err = _grow_mended(sk, world4, lat, err, lattice_with, bound, points, starts, stats)
        else:
            # from the scale that holds the bound go BOLDER, and search only if that cannot be mended
            scale = hold_scale()
            rs, ts = _steps(scale, lever, rot_joints, tr_joints)
            for factor in BOLDER_STEPS:  # a step less bold where the boldest cannot be mended
                bolder = _bolder(sk, world4, rs * factor, ts, lattice_with, bound, points, starts, stats)
                if bolder is not None:
                    lat, err = bolder
                    stats["scale"] = scale * factor
                    stats["bolder"] = factor
                    break
            else:
                lat, err = _search_scale(lattice_for, error_of, bound, stats)
        keys = _choose_keys(clip, settings, lat, starts, ends, size_of, const_rot, const_tr)
        if _key_count(settings, frames) is None and settings.max_error_mm >= KEYS_ONLY_FROM_MM and frames > 2:
            # at looser bounds a keyframes-only plan is often smaller: keep whichever is
            alt_lat, alt_keys, alt_err = keys_only_search()
            if size_of(Plan(alt_lat, alt_keys, starts, const_rot, const_tr, 0.0, 0, 0, False)) < size_of(
                    Plan(lat, keys, starts, const_rot, const_tr, 0.0, 0, 0, True)):
                lat, keys, err, residuals = alt_lat, alt_keys, alt_err, False
    else:
        lat, keys, err = keys_only_search()
    plan = Plan(lat, keys, starts, const_rot, const_tr, 0.0, 0, 0, residuals, stats)
    plan.bases = basis_quats
    # the final check, on the motion rebuilt from the chosen streams exactly as decoded
    if residuals:  # the lattice decodes the same whatever the keys: err stands
        plan.decoded = (lat.decoded_rotations, lat.decoded_translations)
    else:
        plan.decoded = rebuild(lat, keys, starts, frames, False, const_rot, const_tr)
        err = _measure(sk, world, plan.decoded[0], plan.decoded[1], points)
    t, j = np.unravel_index(int(np.argmax(err)), err.shape)
    plan.max_error_mm = float(err[t, j]) * mm
    plan.worst_joint, plan.worst_frame = int(j), int(t)
    if not plan.max_error_mm <= settings.max_error_mm:
        raise AssertionError(f"internal: the plan breaks its own bound ({plan.max_error_mm:.6g} mm at joint "
                             f"{sk.names[j]!r}, frame {t})")  # never written
    return plan


# Stored values are second differences (up to 4 |n|) and spline residuals, zigzagged into at
# most 32 bits: lattice integers up to 2**28 always fit.
_LATTICE_LIMIT = 2**28


def _check_range(lat: Quantized, settings: EncoderSettings):
    top = max(int(np.abs(lat.jm_rot_ints).max(initial=0)), int(np.abs(lat.jm_tr_ints).max(initial=0)))
    if top >= _LATTICE_LIMIT:
        raise InvalidParameterError(
            f"max_error {settings.max_error_mm:g} mm is too fine for this clip: its lattice needs "
            f"{top:,} steps where {_LATTICE_LIMIT:,} is the most a file stores; use a bound at least "
            f"{settings.max_error_mm * 2 * top / _LATTICE_LIMIT:.2g} mm")


# The step scale that lands on the bound is 0.49-0.62 of it on every dev clip measured: start there.
SCALE_GUESS = 0.55
# The scale that holds the bound, told from one pass: the one that puts this quantile of the
# bone-frame errors at HOLD_AT of the bound. The maximum itself jumps by +-8 % with any change
# of the rounding (a clip turned by 0.001 degree), and the file's size with it; a high quantile
# moves by 1-2 %. On the 105 HDM05 and Bandai dev clips at 0.1 mm, HOLD_AT from 0.74 to 0.86
# gave totals within 0.8 % of each other, 0.80 the smallest.
HOLD_QUANTILE = 0.99
HOLD_AT = 0.80


def _hold_quantile(wra, wpa, wrb, wpb, points, joints) -> tuple[float, float]:
    """The ``HOLD_QUANTILE`` quantile of the bone-frame errors and their maximum
    (`metrics.points_worst`, which computes both exactly)."""
    n = int(np.prod(wra.shape[:-1]))
    top = max(1, int(round((1.0 - HOLD_QUANTILE) * n)))
    err = points_worst(wra, wpa, wrb, wpb, points, joints, top=top).ravel()
    return float(np.partition(err, n - top)[n - top]), float(err.max())


def _search_scale(lattice_for, error_of, bound: float, stats: dict, tries: int = 3):
    """The largest global step scale we find whose decoded error is within the bound.

    Errors grow about linearly with the scale, so each try rescales by bound / error (a little
    under); accepted once within 92 % of the bound, or after ``tries``. The worst error is a
    maximum over every joint and frame and jumps by +-8 % between nearby scales, so chasing the
    last few per cent costs passes and gains little. If nothing held, the scale keeps halving
    until it does (the error goes to 0 with the scale).
    """
    scale = SCALE_GUESS * bound
    best = None
    for _ in range(tries):
        lat = lattice_for(scale)
        err = error_of(lat)
        stats["passes"] += 1
        worst = float(err.max())
        stats.setdefault("trace", []).append((scale / bound, worst / bound))
        if worst <= bound and (best is None or scale > best[0]):
            best = (scale, lat, err)
        if best is not None and best[2].max() >= 0.92 * bound:
            break
        new = scale * 0.975 * bound / max(worst, 1e-30)
        if best is not None and new <= best[0]:
            break
        scale = new
    while best is None:
        scale *= 0.5
        lat = lattice_for(scale)
        err = error_of(lat)
        stats["passes"] += 1
        if float(err.max()) <= bound:
            best = (scale, lat, err)
    stats["scale"] = best[0]
    return best[1], best[2]


# Rotation steps this much larger than the largest global scale that holds the bound, with the
# few bone-frames over it mended (`repair`): on 19 dev clips at 0.1 mm, 1.1 -> 2.0 % fewer
# bytes, 1.2 -> 3.6 %, 1.3 -> 4.9 %, 1.45 -> 4.8 % (6 clips could not be mended), 1.6 -> 1.6 %.
# Taken from one pass's estimate of that scale, not a search, it saves the search's passes.
BOLDER = 1.3
BOLDER_STEPS = (BOLDER, 1.15, 1.0)  # in turn, where the bolder cannot be mended
BOLDER_HIGH = (1.45, 1.3, 1.15)  # on the per-joint steps `_grow_steps` found


def _bolder(skeleton, world, rot_steps, tr_steps, lattice_with, bound: float, points, starts, stats: dict):
    """``(lattice, errors)`` with these steps and the bound held by `repair.repair`, or None
    when it cannot be mended. (Callers grow the rotation steps only: moving rotation integers
    cannot mend a translation's rounding.)"""
    rs = _float32_down(np.asarray(rot_steps, dtype=np.float64))
    trial = lattice_with(rs, tr_steps)
    passes = [1]

    def requantize(force):
        # only the frames with moved integers, and the first frame of their chunks (or the
        # whole chunk where its first frame moved: the references below it move too)
        passes[0] += 1
        return lattice_with(rs, tr_steps, force, only=force[0], base=trial)

    try:
        mended = repair(skeleton, world, trial, requantize, bound, points, starts)  # world: (W, P, W_jm, P_jm)
    except InvalidParameterError:  # a frame re-quantized apart from its spinning chunk ran off the lattice
        mended = None
    stats["passes"] += passes[0]
    if mended is None:
        return None
    bold, moved, err = mended
    stats["moved"] = moved
    return bold, err


# Effort "high", last: each joint's rotation step grown by these factors in turn, one joint at a
# time, where `repair` mends what that breaks. On 8 Bandai clips: 1.15 once -> 1.8 % fewer
# bytes for 2.6 times the time of effort high without it; 1.15 twice -> 2.7 %; 1.25 then 1.1
# -> 2.9 %, for 3.7 times.
GROW_MENDED = (1.25, 1.1)


def _grow_mended(skeleton, world, lat, err, lattice_with, bound, points, starts, stats):
    for factor in GROW_MENDED:
        for i in range(lat.rot_steps.size):
            rs = lat.rot_steps.copy()
            rs[i] *= factor
            bolder = _bolder(skeleton, world, rs, lat.tr_steps, lattice_with, bound, points, starts, stats)
            if bolder is not None:
                lat, err = bolder
    return lat, err


def _grow_steps(lat, lattice_with, error_of, bound: float, stats: dict, factor: float = 1.25, rounds: int = 2):
    """Grow one joint's step at a time by ``factor`` and keep it where the checked worst error
    still holds (effort "high"). Translation steps are tried too, as one group."""
    rs, ts = lat.rot_steps.copy(), lat.tr_steps.copy()
    for _ in range(rounds):
        grown = False
        for i in list(range(rs.size)) + ([-1] if ts.size else []):
            trial_r, trial_t = rs.copy(), ts.copy()
            if i >= 0:
                trial_r[i] = _float32_down(np.array([rs[i] * factor]))[0]
            else:
                trial_t = _float32_down(ts * factor)
            trial = lattice_with(trial_r, trial_t)
            stats["passes"] += 1
            if float(error_of(trial).max()) <= bound:
                rs, ts, lat, grown = trial_r, trial_t, trial, True
        if not grown:
            break
    return lat


def _key_count(settings: EncoderSettings, frames: int) -> int | None:
    if settings.keyframes is not None:
        return min(int(settings.keyframes), frames)
    if settings.keyframe_ratio is not None:
        return min(frames, max(2, int(round(settings.keyframe_ratio * frames))))
    return None


def _select(clip, count: int, method: str) -> np.ndarray:
    """Keyframes by ``method``; every frame when ``count`` reaches the clip's length."""
    if count >= clip.frame_count:
        return np.arange(clip.frame_count)
    return select_keyframes(clip, max(2, count), method)


def _with_ends(keys, starts, ends):
    return np.union1d(np.union1d(keys, starts), ends)


def _choose_keys(clip, settings, lat, starts, ends, size_of, const_rot, const_tr):
    frames = clip.frame_count
    wanted = _key_count(settings, frames)
    if wanted is None:
        # the encoder's choice: rank keyframe densities by the size their streams compress to
        # (evenly spaced keys stand in for the method's, which are placed once, at the winner)
        best = every = None
        for spacing in (1, 2, 3, 4, 6, 8, 12, 16):
            count = max(2, int(round((frames - 1) / spacing)) + 1)
            keys = _with_ends(np.round(np.linspace(0, frames - 1, min(count, frames))).astype(np.int64), starts, ends)
            size = size_of(Plan(lat, keys, starts, const_rot, const_tr, 0.0, 0, 0, True))
            every = every or (size, keys)
            if best is None or size < best[0]:
                best = (size, count)
            else:
                break  # sizes rise steadily past the best density
            if count >= frames and spacing > 1:
                break
        if best[1] >= frames:
            return every[1]
        # the method's keys at that density against every frame a key, by their own sizes: near
        # a tie of the stand-ins the method's keys can be far larger (CMU 131_01 at 0.1 mm: 16 %),
        # and which stand-in wins flips with as little as the performer's heading
        keys = _with_ends(_select(clip, best[1], settings.method), starts, ends)
        if size_of(Plan(lat, keys, starts, const_rot, const_tr, 0.0, 0, 0, True)) < every[0]:
            return keys
        return every[1]
    return _with_ends(_select(clip, wanted, settings.method), starts, ends)


# Keys-only: evenly spaced keys for this share of the frames, then the encoder inserts keys where
# the decoded motion breaks the bound. On 24 dev clips at 1 and 5 mm: 0.848 and 0.700 of the bytes
# of the fewest selector keys that hold the bound (benchmarks/bench_codec.py keys); seeds from
# 2 % to 20 % of the frames, by the selector or evenly spaced, gave results within 1 % of each
# other, and the selector's (LRI features of every frame) cost 13 % of an encode at 1 mm.
KEYS_ONLY_SEED = 0.02
# The key values' lattice scale, a share of the bound; interpolation between keys has the rest
# of the bound. It is also the pass that tells the scale holding the bound, so the keyframes-only
# plan costs no search of its own. Before, a search put the lattice's worst error at 0.6 of the
# bound (on six clips at 1 and 5 mm: 0.2 -> 164,061 and 75,474 bytes, 0.6 -> 131,788 and 63,052,
# 0.8 -> 129,670 and 64,842: a coarser lattice makes keys cheaper by more than it makes them
# denser), which this scale gives on a typical clip.
KEYS_ONLY_LATTICE = 0.33
# From this bound up, an encoder allowed residuals also tries a keyframes-only plan and keeps the
# smaller. On 12 dev clips keys-only was smaller on 0 at 0.1 mm, 6 at 0.3 mm, 9 at 1 mm and all
# at 10 mm (by 32 % in total there); below, trying would only cost encode time.
KEYS_ONLY_FROM_MM = 0.25


def _refine_keys(keys, frame_errors, frames: int, bound: float, stats: dict) -> np.ndarray:
    """Insert the worst frame of every segment between keys where the keys-only decode breaks
    the bound, until it holds nowhere. Keys decode to their lattice values, within the bound,
    so every round adds a frame to each failing segment and the loop ends (at the latest with
    every frame a key). ``frame_errors(keys, rows)`` gives the worst error of each of the frames
    ``rows``; after the first round only the frames whose spline a new key changes are measured
    again (a key moves the tangents of its neighbours: from the key two before it to the key two
    after)."""
    keys = np.unique(keys)
    worst = np.zeros(frames)
    rows = np.setdiff1d(np.arange(frames), keys)
    while True:
        if rows.size:
            worst[rows] = frame_errors(keys, rows)
        stats["passes"] += 1
        over = np.nonzero(worst > bound)[0]
        if over.size == 0:
            return keys
        seg = np.searchsorted(keys, over, side="right") - 1
        order = np.lexsort((-worst[over], seg))  # by segment, worst first
        first = np.ones(order.size, dtype=bool)
        first[1:] = seg[order][1:] != seg[order][:-1]
        new = over[order][first]
        keys = np.union1d(keys, new)
        worst[new] = 0.0  # a key decodes to its lattice value, within the bound
        pos = np.searchsorted(keys, new)
        lo, hi = keys[np.maximum(pos - 2, 0)], keys[np.minimum(pos + 2, keys.size - 1)]
        mark = np.zeros(frames + 1, dtype=np.int64)
        np.add.at(mark, lo + 1, 1)
        np.add.at(mark, hi, -1)
        changed = np.cumsum(mark[:frames]) > 0
        changed[keys] = False
        rows = np.nonzero(changed)[0]


def _entropy_bytes(plan: Plan) -> float:
    """Order-0 entropy of the plan's integer streams, in bytes: a stand-in for the coder."""
    total = 0.0
    frames = int(plan.lattice.rot_ints.shape[0])
    for _, _, _, _, ks, rs in chunk_streams(plan, frames):
        for s in (ks, rs):
            if s.size:
                _, counts = np.unique(s, return_counts=True)
                p = counts / counts.sum()
                total += float(-(counts * np.log2(p)).sum()) / 8.0
    return total


# -- the clip as bytes ------------------------------------------------------------------------------

WRITER = "mocodec 0.1.0"
RANK_LEVEL = 3  # zstd level for ranking keyframe layouts (docs/performance.md)


@dataclass
class EncodedClip:
    """One encoded clip: its frames (the metadata frame, then one per chunk, each a zstd frame)
    and what was measured; any container can store it (`formats.container.write_archive`)."""

    name: str
    frames: list[bytes]
    first_frames: list[int]  # per frame: 0 for the metadata, then each chunk's first frame
    config: dict  # the settings, writer and format version
    meta: dict  # the metadata frame's fields (SPEC 4)
    raw_bytes: int  # 7 float32 per joint per frame: the raw basis

    lossless = False  # a lossless clip (SPEC 11) is `lossless_clip.LosslessClip`

    @property
    def size(self) -> int:
        return sum(len(f) for f in self.frames)

    def meta_frame(self, meta: dict, level: int) -> bytes:
        """A metadata frame for ``meta`` (this clip's fields as a container edits them)."""
        return compress(pack_meta(meta), level)


def _plan_size(plan: Plan) -> int:
    frames = int(plan.lattice.rot_ints.shape[0])
    return sum(len(compress(pack_chunk(L, k, ref, ks, rs), RANK_LEVEL)) for _, L, k, ref, ks, rs in chunk_streams(plan, frames))


def _meta(clip: Clip, plan: Plan) -> dict:
    lat = plan.lattice
    return {
        "name": clip.name,
        "frame_count": clip.frame_count,
        "frame_time": clip.frame_time,
        "unit": {"name": clip.unit.name, "metres": clip.unit.metres, "guessed": clip.unit_guessed},
        "skeleton": clip.skeleton.to_dict(),
        "rotation_joints": lat.rot_joints.tolist(),
        "rotation_steps": lat.rot_steps.tolist(),
        "translation_joints": lat.tr_joints.tolist(),
        "translation_steps": lat.tr_steps.tolist(),
        # constants only for the tracks not coded; translations of joints without position
        # channels are the skeleton's offsets
        "constant_rotations": plan.const_rotations[uncoded_rotations(clip.skeleton, lat.rot_joints)].tolist(),
        "constant_translations": plan.const_translations[uncoded_translations(clip.skeleton, lat.tr_joints)].tolist(),
        "chunk_starts": plan.chunk_starts.tolist(),
        # chart bases: positions in rotation_joints, and their float32 quaternions
        "basis_joints": sorted(int(i) for i in plan.bases),
        "basis_quaternions": [plan.bases[i].astype(np.float64).tolist() for i in sorted(plan.bases)],
        "residuals": plan.residuals,
        "keyframe_count": int(plan.keys.size),
        "max_error_mm": plan.max_error_mm,
        "worst_joint": clip.skeleton.names[plan.worst_joint],
        "worst_frame": plan.worst_frame,
    }


def encode(clip: Clip, settings: EncoderSettings | None = None, source: dict | None = None) -> EncodedClip:
    """Encode a clip under ``settings``: plan, metadata frame, chunk frames. The bytes are
    decoded by `decoder.ClipDecoder` and checked before they are returned, so nothing that
    breaks the bound ever leaves the encoder. ``source``: informative, the file it came from."""
    settings = settings or EncoderSettings()
    if not isinstance(clip, Clip):
        raise InvalidParameterError(f"encode needs a Clip, got {type(clip).__name__}")
    plan = plan_encoding(clip, settings, size_of=_plan_size)
    meta = _meta(clip, plan)
    if source:
        meta["source"] = source
    level = zstd_level(settings.effort)
    frames = [compress(pack_meta(meta), level)]
    firsts = [0]
    for start, L, k, ref, ks, rs in chunk_streams(plan, clip.frame_count):
        frames.append(compress(pack_chunk(L, k, ref, ks, rs), level))
        firsts.append(start)
    config = {"settings": settings.to_dict(), "writer": WRITER, "format_version": FORMAT_VERSION}
    enc = EncodedClip(clip.name, frames, firsts, config, meta, raw_bytes=clip.frame_count * clip.joint_count * 7 * 4)
    # decode what is about to be returned: it must be the motion whose error the plan measured
    # on every joint and frame (and found within the bound)
    back = ClipDecoder(frames[0], what="(encoder check)").decode(frames[1:])
    rot, tr = plan.decoded
    same_rot = np.abs(np.abs(np.einsum("tjk,tjk->tj", back.rotations, rot)) - 1.0).max() <= 1e-12
    if not same_rot or np.abs(back.translations - tr).max() > 1e-9 * max(1.0, np.abs(tr).max()):
        raise AssertionError("internal: the encoded bytes do not decode to the checked motion")  # never returned
    return enc
