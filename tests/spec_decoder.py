"""An independent decoder written from SPEC.md alone: numpy, h5py, zstandard and the standard
library; nothing of mocodec. It proves SPEC.md is enough to read the format."""

from __future__ import annotations

import hashlib
import json
import struct
import zlib

import h5py
import numpy as np
import zstandard


class SpecError(Exception):
    pass


def _text(v):
    if isinstance(v, np.ndarray):
        v = v[()]
    return v.decode() if isinstance(v, bytes) else str(v)


def _planes(buf, pos, rows, cols):
    width = buf[pos]
    pos += 1
    count = rows * cols
    u = np.zeros(count, dtype=np.int64)
    for p in range(width):
        u |= np.frombuffer(buf, dtype=np.uint8, count=count, offset=pos).astype(np.int64) << (8 * p)
        pos += count
    signed = (u >> 1) ^ -(u & 1)
    return signed.reshape(cols, rows).T, pos  # value m = col * rows + row


def _spline(x, y, t):
    """SPEC 6.2 for one column: keys x (float), values y (float), query t (float)."""
    K = len(x)
    if K == 1:
        return np.full(len(t), y[0])
    h = [x[i + 1] - x[i] for i in range(K - 1)]
    d = [(y[i + 1] - y[i]) / h[i] for i in range(K - 1)]
    if K == 2:
        m = [d[0], d[0]]
    else:
        m = [0.0] * K
        for i in range(1, K - 1):
            m[i] = (h[i] * d[i - 1] + h[i - 1] * d[i]) / (h[i - 1] + h[i])
        m[0] = d[0] + (d[0] - d[1]) * h[0] / (h[0] + h[1])
        m[K - 1] = d[K - 2] + (d[K - 2] - d[K - 3]) * h[K - 2] / (h[K - 2] + h[K - 3])
    out = []
    for tt in t:
        i = max(j for j in range(K - 1) if x[j] <= tt)
        hh = x[i + 1] - x[i]
        s = (tt - x[i]) / hh
        s2 = s * s
        s3 = s2 * s
        out.append((2 * s3 - 3 * s2 + 1) * y[i] + (s3 - 2 * s2 + s) * hh * m[i] + (-2 * s3 + 3 * s2) * y[i + 1] + (s3 - s2) * hh * m[i + 1])
    return np.array(out)


def _basis(b):
    x, y, z, w = b / np.sqrt(b[0] ** 2 + b[1] ** 2 + b[2] ** 2 + b[3] ** 2)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _E(u, sigma, B):
    p = (np.asarray(u, dtype=np.float64) * sigma) @ B.T
    sq = (p[..., 0] ** 2 + p[..., 1] ** 2 + p[..., 2] ** 2)[..., None]
    return np.concatenate([2 * p / (1 + sq), (1 - sq) / (1 + sq)], axis=-1)


def _hamilton(a, b):
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


MiB = 1 << 20


def _inflate(raw: bytes, limit: int, dctx=None) -> bytes:
    """SPEC 7.1: one Zstandard frame of at most ``limit`` bytes, refused before allocating more."""
    size = zstandard.frame_content_size(raw)
    if size > limit:
        raise SpecError("frame over its limit")
    d = dctx or zstandard.ZstdDecompressor()
    return d.decompress(raw) if size >= 0 else d.decompress(raw, max_output_size=limit)


def _own_dataset(f, group, name: str, file_size: int):
    """SPEC 2: a 1-D uint8 dataset reached by a hard link, its bytes in the file, no filter."""
    key = name.encode()
    if not group.id.links.exists(key):
        return None
    if group.id.links.get_info(key).type != h5py.h5l.TYPE_HARD:
        raise SpecError("not a hard link")
    obj = group[name]
    if isinstance(obj, h5py.Group):
        return obj
    plist = obj.id.get_create_plist()
    if (plist.get_layout() not in (h5py.h5d.COMPACT, h5py.h5d.CONTIGUOUS, h5py.h5d.CHUNKED) or plist.get_external_count()
            or plist.get_nfilters()):
        raise SpecError("bytes outside the file, or a filter")
    if obj.dtype != np.uint8 or len(obj.shape) != 1 or obj.shape[0] > file_size:
        raise SpecError("not 1-D uint8 within the file")
    return obj


def _small_attr(obj, name: str, limit: int):
    aid = h5py.h5a.open(obj.id, name.encode())
    if aid.get_storage_size() > limit:
        raise SpecError("attribute too large")
    return obj.attrs[name]


def _json(text: bytes):
    try:
        return json.loads(text.decode("utf-8"))
    except RecursionError:
        raise SpecError("JSON nested too deeply") from None


def _name_ok(name) -> bool:
    """SPEC 2.1's clip name rules."""
    import unicodedata

    return (isinstance(name, str) and 1 <= len(name.encode("utf-8", "surrogatepass")) <= 200 and "/" not in name
            and "\\" not in name and name not in (".", "..")
            and not any(unicodedata.category(c) in ("Cc", "Cf", "Cs", "Zl", "Zp") for c in name))


def _catalog(f, frames_len: int, file_size: int):
    """SPEC 2: the catalog's JSON and its index (F, 4), checked."""
    raw = np.asarray(_small_attr(f["frames"], "catalog", file_size), dtype=np.uint8).tobytes()
    crc = np.asarray(_small_attr(f["frames"], "catalog_crc32", 64))
    if crc.shape != () or zlib.crc32(raw) != int(crc):
        raise SpecError("catalog crc")
    data = _inflate(raw, 4 + 64 * MiB + 32 * (frames_len // 9))
    n = struct.unpack_from("<I", data, 0)[0]
    if (len(data) - 4 - n) % 32:
        raise SpecError("catalog index")
    catalog = _json(data[4 : 4 + n])
    index = np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4)
    spans, names = [], set()
    for e in catalog["clips"]:
        a, b = e["rows"]
        if not _name_ok(e["name"]) or e["name"] in names or not (0 <= a and a + 2 <= b <= len(index)):
            raise SpecError("clip entry")
        if not isinstance(e.get("config", {}), dict):
            raise SpecError("clip config")
        names.add(e["name"])
        spans.append((a, b))
    if not isinstance(catalog.get("config", {}), dict):
        raise SpecError("config")
    spans.sort()
    if any(spans[i][1] > spans[i + 1][0] for i in range(len(spans) - 1)):
        raise SpecError("clips overlap")
    rows = sorted((int(index[r, 0]), int(index[r, 1])) for a, b in spans for r in range(a, b))
    if any(length < 9 for _, length in rows):
        raise SpecError("frame shorter than any zstd frame")
    inside = [(o, o + n) for o, n in rows if o + n <= frames_len]
    if any(inside[i][1] > inside[i + 1][0] for i in range(len(inside) - 1)):
        raise SpecError("frames overlap")
    return catalog, index


def _frame(ds, rows, row, dctx, limit):
    return _inflate(_raw(ds, rows, row), limit, dctx)


def _decompressor(f, file_size):
    """SPEC 3.1: the file's dictionary, if it has one."""
    ds = _own_dataset(f, f, "dictionary", file_size)
    if ds is None:
        return zstandard.ZstdDecompressor()
    raw = ds[()].tobytes()
    if zlib.crc32(raw) != int(_small_attr(ds, "crc32", 64)):
        raise SpecError("dictionary crc")
    content = _inflate(raw, 16 * MiB)
    return zstandard.ZstdDecompressor(dict_data=zstandard.ZstdCompressionDict(content))


def _metadata(data):
    n = struct.unpack_from("<I", data, 0)[0]
    meta = _json(data[4 : 4 + n])
    pos = 4 + n
    for outer, key in (("skeleton", "offsets"), ("skeleton", "end_site_offsets"), (None, "rotation_steps"),
                       (None, "translation_steps"), (None, "constant_rotations"), (None, "constant_translations"),
        (None, "basis_quaternions")):
        holder = meta.get(outer, {}) if outer else meta
        if key not in holder:  # a skeleton frame, or a clip whose skeleton is shared
            continue
        if not isinstance(holder[key], dict):  # stored as JSON numbers
            width = {"offsets": 3, "end_site_offsets": 3, "constant_rotations": 4, "constant_translations": 3,
                     "basis_quaternions": 4}
            arr = np.asarray(holder[key], dtype=np.float64)
            holder[key] = arr.reshape(-1, width[key]) if key in width else arr
            continue
        shape = tuple(holder[key]["shape"])
        dtype = "<f4" if holder[key].get("dtype") == "f4" else "<f8"
        count = int(np.prod(shape))
        if count < 0 or pos + count * np.dtype(dtype).itemsize > len(data):
            raise SpecError("binary array past the end")
        holder[key] = np.frombuffer(data, dtype=dtype, count=count, offset=pos).reshape(shape).astype(np.float64)
        pos += np.dtype(dtype).itemsize * count
    if pos != len(data):
        raise SpecError("metadata length")
    return meta


def _check_meta(meta, stored_bytes: int):
    """SPEC 4's types and ranges, and SPEC 7.1's expansion limit."""
    import unicodedata

    def is_int(v, lo, hi):
        return type(v) is int and lo <= v <= hi

    def ints(v, lo, hi, increasing=False):
        ok = isinstance(v, list) and all(is_int(x, lo, hi) for x in v)
        return ok and (not increasing or all(v[i] < v[i + 1] for i in range(len(v) - 1)))

    def finite(a):
        return np.isfinite(np.asarray(a, dtype=np.float64)).all()

    def clean(t):
        return isinstance(t, str) and not any(unicodedata.category(c) in ("Cc", "Cf", "Cs", "Zl", "Zp") for c in t)

    sk = meta["skeleton"]
    J = len(sk["names"])
    T = meta["frame_count"]
    ft = meta["frame_time"]
    unit = meta["unit"]
    checks = [
        is_int(T, 1, 2**31 - 1) and T * J <= 4096 * stored_bytes,
        type(ft) in (int, float) and np.isfinite(ft) and ft > 0 and np.isfinite(1 / ft),
        isinstance(unit, dict) and clean(unit.get("name")) and 0 < len(unit["name"]) <= 64
        and type(unit.get("metres")) in (int, float) and np.isfinite(unit["metres"]) and unit["metres"] > 0,
        all(clean(n) and 0 < len(n) <= 256 for n in sk["names"]),
        ints(sk["parents"], -1, J - 1) and len(sk["parents"]) == J and all(p < j for j, p in enumerate(sk["parents"])),
        np.shape(sk["offsets"]) == (J, 3) and finite(sk["offsets"]),
        ints(sk["end_site_parents"], 0, J - 1) and np.shape(sk["end_site_offsets"]) == (len(sk["end_site_parents"]), 3),
        ints(meta["rotation_joints"], 0, J - 1, True) and ints(meta["translation_joints"], 0, J - 1, True),
        ints(meta["chunk_starts"], 0, T - 1, True) and meta["chunk_starts"][:1] == [0],
        ints(meta.get("basis_joints", []), 0, len(meta["rotation_joints"]) - 1, True),
        isinstance(meta["residuals"], bool),
        all(isinstance(c, list) and all(x in ("Xrotation", "Yrotation", "Zrotation", "Xposition", "Yposition", "Zposition")
                                        for x in c) for c in sk["channels"]) and len(sk["channels"]) == J,
        is_int(meta.get("keyframe_count", 0), 0, 2**31),
        isinstance(meta.get("source", {}), dict),
    ]
    if not all(checks):
        raise SpecError(f"metadata field out of range (check {checks.index(False)})")
    rs, ts = np.asarray(meta["rotation_steps"], float), np.asarray(meta["translation_steps"], float)
    cr = np.asarray(meta["constant_rotations"], float).reshape(-1, 4)
    bq = np.asarray(meta.get("basis_quaternions", []), float).reshape(-1, 4)
    if not (finite(rs) and ((rs > 0) & (rs <= 1)).all() and finite(ts) and ((ts > 0) & (ts <= 1e30)).all()
            and finite(cr) and (np.abs(np.linalg.norm(cr, axis=1) - 1) <= 1e-6).all()
            and finite(meta["constant_translations"])
            and finite(bq) and (np.abs(np.linalg.norm(bq, axis=1) - 1) <= 1e-3).all()):
        raise SpecError("steps or constants out of range")


def decode_collection(folder) -> dict:
    """SPEC 9: every clip of a collection folder, shard by shard, each shard checked against the index."""
    import os
    import re

    folder = os.path.realpath(folder)
    with open(os.path.join(folder, "index.mcc"), "rb") as f:
        data = f.read()
    line, sep, body = data.partition(b"\n")
    m = re.fullmatch(rb"mocodec-collection ([0-9]+) ([0-9a-f]{8})", line)
    if not m or sep != b"\n":
        raise SpecError("index first line")
    if int(m.group(1)) != 1:
        raise SpecError("collection version")
    if zlib.crc32(body) != int(m.group(2), 16):
        raise SpecError("index crc")
    shards = json.loads(body)["shards"]
    if not shards:
        raise SpecError("no shards")
    out, files = {}, set()
    for s in shards:
        name = s["file"]
        if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,250}\.mch5", name) or ".." in name or name in files:
            raise SpecError("shard file name")
        files.add(name)
        for c in s["clips"]:
            if not _name_ok(c) or c in out:
                raise SpecError("clip name")
            out[c] = None
        path = os.path.realpath(os.path.join(folder, name))
        if os.path.dirname(path) != folder:
            raise SpecError("shard outside the folder")
        if not os.path.isfile(path):
            raise SpecError("shard missing")
        if os.path.getsize(path) != s["bytes"]:
            raise SpecError("shard size")
        clips = decode_file(path)  # checks the shard first (SPEC 2): only then is its catalog CRC read
        with h5py.File(path, "r") as f:
            if int(f["frames"].attrs["catalog_crc32"]) != s["catalog_crc32"]:
                raise SpecError("shard catalog crc")
        if list(clips) != s["clips"]:
            raise SpecError("shard clips")
        out.update(clips)
    return out


def _shared_skeleton(f, ref, file_size):
    """SPEC 4.1."""
    group = _own_dataset(f, f, "skeletons", file_size)
    sds = None if group is None else _own_dataset(f, group, ref, file_size)
    if sds is None:
        raise SpecError("no such skeleton")
    raw = sds[()].tobytes()
    if zlib.crc32(raw) != int(_small_attr(sds, "crc32", 64)):
        raise SpecError("skeleton crc")
    return _metadata(_inflate(raw, 64 * MiB))["skeleton"]


# -- SPEC 10: tiered clips ---------------------------------------------------------------------------

def _wrap(x, bits):
    return (x + (1 << (bits - 1))) % (1 << bits) - (1 << (bits - 1))


def _f32_bits(v):
    return struct.unpack("<i", struct.pack("<f", v))[0]


def _reference(v, encoding):
    """SPEC 10.2: the reference integer of a held float32 value."""
    if encoding == 0:
        return _f32_bits(v)
    return max(-32767, min(32767, int(np.floor(v * 32767.0 + 0.5))))


def _keys_block(data, J, T, held):
    """SPEC 10.2: the records of a keys block, predicted from ``held`` ({(joint, channel): {frame: value tuple}})."""
    (R,) = struct.unpack_from("<I", data, 0)
    pos, records = 4, []
    for _ in range(R):
        joint, channel, encoding, predictor, K, first = struct.unpack_from("<HBBBII", data, pos)
        pos += 13
        if joint >= J or channel > 1 or encoding > 1 or predictor > 2 or (encoding == 1 and channel != 0) or K < 1:
            raise SpecError("record header")
        C = 4 if channel == 0 else 3
        gaps, pos = _planes(data, pos, K - 1, 1)
        d, pos = _planes(data, pos, K, C)
        frames = [first]
        for g in gaps[:, 0]:
            if g < 1:
                raise SpecError("frames")
            frames.append(frames[-1] + int(g))
        if frames[-1] > T - 1:
            raise SpecError("frame past the end")
        bits = 16 if encoding == 1 else 32
        if d.min() < -(1 << (bits - 1)) or d.max() >= 1 << (bits - 1):
            raise SpecError("residual")
        have = held.get((joint, channel), {})
        hf = sorted(have)
        values = []
        for c in range(C):
            ref = {h: _reference(have[h][c], encoding) for h in hf}
            s = []
            if predictor == 2:
                before = [h for h in hf if h < frames[0]]
                if not before:
                    raise SpecError("predictor 2 without keys")
                s1 = ref[before[-1]]
                s2 = ref[before[-2]] if len(before) > 1 else s1
            for i in range(K):
                if predictor == 0:
                    pred = 0 if i == 0 else (s[0] if i == 1 else 2 * s[-1] - s[-2])
                elif predictor == 2:
                    prev1 = s[-1] if i >= 1 else s1
                    prev2 = s[i - 2] if i >= 2 else (s1 if i == 1 else s2)
                    pred = 2 * prev1 - prev2
                else:
                    if not hf:
                        raise SpecError("predictor 1 without keys")
                    f = frames[i]
                    if f in ref:
                        pred = ref[f]
                    elif f < hf[0]:
                        pred = ref[hf[0]]
                    elif f > hf[-1]:
                        pred = ref[hf[-1]]
                    else:
                        a = max(h for h in hf if h < f)
                        b = min(h for h in hf if h > f)
                        pred = ref[a] if b - a >= 1 << 21 else ref[a] + ((ref[b] - ref[a]) * (f - a)) // (b - a)
                s.append(_wrap(pred + int(d[i, c]), bits))
            values.append(s)
        out = []
        for i in range(K):
            v = []
            for c in range(C):
                si = values[c][i]
                if encoding == 1:
                    if si == -32768:
                        raise SpecError("short")
                    v.append(float(np.float32(si * (1.0 / 32767.0))))
                else:
                    x = struct.unpack("<f", struct.pack("<i", si))[0]
                    if not np.isfinite(x):
                        raise SpecError("value")
                    v.append(x)
            if channel == 0 and abs(np.sqrt(sum(x * x for x in v)) - 1.0) > 1e-3:
                raise SpecError("unit")
            out.append((frames[i], tuple(v)))
        records.append((joint, channel, out))
    if pos != len(data):
        raise SpecError("bytes after the records")
    return records


def _slerp(a, b, alpha):
    """SPEC 10.3: glTF's slerp as three.js's slerpFlat computes it."""
    a, b = np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)
    if (a == b).all():
        return a
    d = float(a @ b)
    if d < 0:
        b, d = -b, -d
    s = 1.0 - alpha
    if d < 0.9995:
        theta = np.arccos(d)
        return a * (np.sin(s * theta) / np.sin(theta)) + b * (np.sin(alpha * theta) / np.sin(theta))
    q = a * s + b * alpha
    return q / np.sqrt(q @ q)


def decode_tiers(meta, frames, tier=None):
    """SPEC 10: a tiered clip at ``tier`` (default: the last): rotations (T, J, 4), translations (T, J, 3)."""
    if meta.get("interpolation", "LINEAR") != "LINEAR" or len(meta["tiers"]) != len(frames):
        raise SpecError("tiered metadata")
    sk = meta["skeleton"]
    J, T, fps = len(sk["names"]), meta["frame_count"], float(meta["fps"])
    tier = len(frames) - 1 if tier is None else tier
    held = {}
    for t in range(tier + 1):
        for joint, channel, keys in _keys_block(frames[t], J, T, held):
            held.setdefault((joint, channel), {}).update(dict(keys))
    rot = np.array([meta["rest_rotations"]] * T, dtype=np.float64)
    tr = np.array([meta["rest_translations"]] * T, dtype=np.float64)
    for (joint, channel), keys in held.items():
        fr = sorted(keys)
        times = [float(np.float32(f / fps)) for f in fr]
        for i in range(T):
            tau = i / fps
            if tau < times[0]:
                v = np.array(keys[fr[0]])
            elif tau >= times[-1]:
                v = np.array(keys[fr[-1]])
            else:
                k = max(m for m in range(len(fr)) if times[m] <= tau)
                alpha = (tau - times[k]) / (times[k + 1] - times[k])
                a, b = keys[fr[k]], keys[fr[k + 1]]
                v = _slerp(a, b, alpha) if channel == 0 else np.array(a) * (1 - alpha) + np.array(b) * alpha
            (rot if channel == 0 else tr)[i, joint] = v
    return rot / np.sqrt((rot * rot).sum(axis=-1, keepdims=True)), tr / float(meta["unit"]["metres"])


def decode_file(path, tier=None) -> dict:
    """{clip name: (rotations (T, J, 4), translations (T, J, 3))}; a folder is a collection (SPEC 9);
    tiered clips at ``tier`` (default: their finest). The source files of a version 2 file are
    restored too (`restore_files`), so that a damaged one fails here as well."""
    import os

    if os.path.isdir(path):
        return decode_collection(path)
    out = {}
    file_size = os.path.getsize(path)
    with h5py.File(path, "r") as f:
        if _text(_small_attr(f, "format", 1024)) != "mocodec":
            raise SpecError("format")
        version = np.asarray(_small_attr(f, "format_version", 64))
        if version.shape != () or version.dtype.kind not in "iu" or int(version) not in (1, 2, 3):
            raise SpecError("version")
        ds = _own_dataset(f, f, "frames", file_size)
        if ds is None:
            raise SpecError("no /frames")
        dctx = _decompressor(f, file_size)
        catalog, index = _catalog(f, ds.shape[0], file_size)
        for entry in catalog["clips"]:
            name = entry["name"]
            rows = index[entry["rows"][0] : entry["rows"][1]]
            first = _frame(ds, rows, 0, dctx, 64 * MiB)
            n = struct.unpack_from("<I", first, 0)[0]
            head = _json(first[4 : 4 + n])
            if isinstance(head, dict) and head.get("kind") == "lossless":  # SPEC 11
                out[name] = _lossless(f, ds, rows, first, dctx, file_size)[0]
                continue
            meta = _metadata(first)
            if "skeleton_ref" in meta:  # SPEC 4.1
                meta["skeleton"] = _shared_skeleton(f, meta["skeleton_ref"], file_size)
            if meta.get("kind") == "keys":  # SPEC 10
                sk = meta["skeleton"]
                if meta["frame_count"] * len(sk["names"]) > 4096 * int(rows[:, 1].sum()):  # SPEC 7.1
                    raise SpecError("frame_count past what the clip's bytes can hold")
                frames = [_frame(ds, rows, k + 1, dctx, 64 * MiB) for k in range(len(rows) - 1)]
                out[name] = decode_tiers(meta, frames, tier)
                continue
            _check_meta(meta, int(rows[:, 1].sum()))
            sk = meta["skeleton"]
            J = len(sk["names"])
            T = meta["frame_count"]
            rj, tj = meta["rotation_joints"], meta["translation_joints"]
            R, P = len(rj), len(tj)
            has_pos = [any(c.endswith("position") for c in ch) for ch in sk["channels"]]
            rot = np.zeros((T, J, 4))
            tr = np.zeros((T, J, 3))
            uncoded_r = [j for j in range(J) if j not in rj]
            rot[:, uncoded_r] = meta["constant_rotations"]
            uncoded_t = [j for j in range(J) if has_pos[j] and j not in tj]
            tr[:] = sk["offsets"]
            tr[:, uncoded_t] = meta["constant_translations"]
            starts = meta["chunk_starts"] + [T]
            for c in range(len(starts) - 1):
                L = starts[c + 1] - starts[c]
                buf = _frame(ds, rows, c + 1, dctx, 24 + 4 * (L - 1 + 3 * R + L * 3 * (R + P)))
                L, K, N, C, A = struct.unpack_from("<5I", buf, 0)
                pos = 20
                gaps, pos = _planes(buf, pos, K - 1, 1)
                keys = np.concatenate([[0], np.cumsum(gaps[:, 0])]).astype(np.int64)
                refs, pos = _planes(buf, pos, 1, A)
                d, pos = _planes(buf, pos, K, C)
                r, pos = _planes(buf, pos, N, C) if N else (None, pos)
                if d.size and int(np.abs(d).max()) * (1 + K * (K + 1) // 2) >= 2**58:  # SPEC 7.1
                    raise SpecError("key stream past its limit")
                if pos != len(buf) or L != starts[c + 1] - starts[c] or C != 3 * R + 3 * P:
                    raise SpecError("chunk")
                v = np.zeros_like(d)
                for i in range(K):
                    v[i] = d[i] + (0 if i == 0 else (v[0] if i == 1 else 2 * v[i - 1] - v[i - 2]))
                n = np.zeros((L, C), dtype=np.int64)
                n[keys] = v
                others = [t for t in range(L) if t not in set(keys.tolist())]
                if others:
                    xs = keys.astype(np.float64)
                    ts = np.array(others, dtype=np.float64)
                    for col in range(C):
                        pred = np.floor(_spline(list(xs), list(v[:, col].astype(np.float64)), ts) + 0.5).astype(np.int64)
                        n[others, col] = pred + (r[:, col] if N else 0)
                a = starts[c]
                refs = refs.reshape(R, 3)
                bases = {int(i): _basis(q) for i, q in zip(meta["basis_joints"], meta["basis_quaternions"])}
                for i, j in enumerate(rj):
                    sigma = meta["rotation_steps"][i]
                    B = bases.get(i, np.eye(3))
                    rho = _E(refs[i], sigma, B)
                    rot[a : a + L, j] = _hamilton(rho, _E(n[:, 3 * i : 3 * i + 3], sigma, B))
                for i, j in enumerate(tj):
                    tr[a : a + L, j] = n[:, 3 * R + 3 * i : 3 * R + 3 * i + 3] * meta["translation_steps"][i]
            out[name] = (rot, tr)
    if catalog.get("files"):
        restore_files(path)
    return out


# -- SPEC 11: lossless clips and source files ------------------------------------------------------

_BAD_CHARS = set('/\\:*?"<>|') | {chr(i) for i in range(32)}
_RESERVED = {"con", "prn", "aux", "nul"} | {f"com{i}" for i in range(10)} | {f"lpt{i}" for i in range(10)}


def _check_path(path):
    """SPEC 11.1: a path a decoder may write."""
    if not isinstance(path, str) or not path:
        raise SpecError("path")
    for part in path.split("/"):
        if part in ("", ".", "..") or any(ch in _BAD_CHARS for ch in part) or part[-1] in " ." \
                or part.split(".")[0].lower() in _RESERVED:
            raise SpecError(f"unsafe path {path!r}")


def restore_files(path) -> dict:
    """SPEC 11.1: {stored path: the file's bytes}, every path and SHA-256 checked; a folder is a
    collection (SPEC 9: its shards checked by `decode_collection`), each path once over them."""
    import os

    if os.path.isdir(path):
        decode_collection(path)
        with open(os.path.join(path, "index.mcc"), "rb") as f:
            shards = json.loads(f.read().partition(b"\n")[2])["shards"]
        out = {}
        for s in shards:
            for name, data in restore_files(os.path.join(path, s["file"])).items():
                if name in out:
                    raise SpecError("path in two shards")
                out[name] = data
        return out
    out = {}
    file_size = os.path.getsize(path)
    with h5py.File(path, "r") as f:
        ds = _own_dataset(f, f, "frames", file_size)
        if ds is None:
            raise SpecError("no /frames")
        dctx = _decompressor(f, file_size)
        catalog, index = _catalog(f, ds.shape[0], file_size)
        clips = {e["name"]: e for e in catalog["clips"]}
        taken = set()
        for e in catalog["clips"]:
            taken |= set(range(e["rows"][0], e["rows"][1]))
        for entry in catalog.get("files", []):
            _check_path(entry["path"])
            if entry["path"] in out:
                raise SpecError("path repeated")
            if "row" in entry:
                row = entry["row"]
                if row in taken or not 0 <= row < index.shape[0]:
                    raise SpecError("file row")
                taken.add(row)
                data = _frame(ds, index, row, zstandard.ZstdDecompressor(), 4096 * int(index[row, 1]) + MiB)
            else:
                e = clips[entry["clip"]]
                rows = index[e["rows"][0] : e["rows"][1]]
                data = _lossless(f, ds, rows, _frame(ds, rows, 0, dctx, 64 * MiB), dctx, file_size)[1]
            if "sha256" in entry and hashlib.sha256(data).hexdigest() != entry["sha256"]:
                raise SpecError("sha256")
            out[entry["path"]] = data
    return out


def _uplanes(buf, pos, count, width=None):
    """SPEC 11.3: u-planes of ``count`` values (Python ints)."""
    if width is None:
        width = buf[pos]
        pos += 1
        if width > 8 or (width == 0) != (count == 0):
            raise SpecError("plane width")
    if pos + width * count > len(buf):
        raise SpecError("planes past the end")
    vals = [0] * count
    for p in range(width):
        plane = buf[pos : pos + count]
        for m in range(count):
            vals[m] |= plane[m] << (8 * p)
        pos += count
    return vals, pos


_FINE_WIDTH = (0, 1, 1, 2, 2, 3, 3, 3, 4, 4, 5, 5, 5, 6, 6, 7, 7, 8, 8)


def _digits(a):
    return len(str(a)) if a > 0 else 0


def _chunk7(blob, cols, L_want, dctx):
    """SPEC 11.3: a lossless chunk's integers m, codes and fine values (each [c][t]), and its
    number and gap exceptions ({index: bytes})."""
    if len(blob) < 4:
        raise SpecError("chunk header")
    n = struct.unpack_from("<I", blob, 0)[0]
    if 4 + n > len(blob):
        raise SpecError("chunk frame")
    buf, low = _inflate(blob[4 : 4 + n], 64 * MiB, dctx), blob[4 + n :]
    L, C = struct.unpack_from("<2I", buf, 0)
    if L != L_want or C != len(cols):
        raise SpecError("chunk sizes")
    pos = 8
    modes = list(buf[pos : pos + C])
    shifts = list(buf[pos + C : pos + 2 * C])
    pos += 2 * C
    order = [md & 3 for md in modes]
    unwrapped = [bool(md & 4) for md in modes]
    still = [bool(md & 8) for md in modes]
    referenced = [bool(md & 16) for md in modes]
    for c in range(C):
        if modes[c] > 31 or shifts[c] > 56 or (still[c] and (order[c] or unwrapped[c] or referenced[c] or shifts[c])):
            raise SpecError("mode")
    lo = {}
    for c in range(C):
        if unwrapped[c]:
            lo[c] = struct.unpack_from("<q", buf, pos)[0]
            pos += 8
    refs = [c for c in range(C) if referenced[c]]
    ref = {c: struct.unpack_from("<H", buf, pos + 2 * i)[0] for i, c in enumerate(refs)}
    pos += 2 * len(refs)
    coef = {c: struct.unpack_from("<h", buf, pos + 2 * i)[0] for i, c in enumerate(refs)}
    pos += 2 * len(refs)
    if any(ref[c] >= c for c in refs):
        raise SpecError("reference")
    z = [[0] * L for _ in range(C)]
    vals, pos = _uplanes(buf, pos, sum(still))
    for c, v in zip([c for c in range(C) if still[c]], vals):
        z[c][0] = v
    warm = [min(max(order[c], 1), L) for c in range(C)]
    vals, pos = _uplanes(buf, pos, sum(warm[c] for c in range(C) if not still[c]))
    it = iter(vals)
    for c in range(C):
        if not still[c]:
            for t in range(warm[c]):
                z[c][t] = next(it)
    high = [(c, t) for c in range(C) if not still[c] for t in range(warm[c], L)]
    vals, pos = _uplanes(buf, pos, len(high))
    bit = 0
    for s in sorted({shifts[c] for c in range(C) if shifts[c] > 0}):
        for (c, t), h in zip(high, vals):
            if shifts[c] == s:
                b = 0
                for j in range(s):
                    if bit // 8 >= len(low):
                        raise SpecError("low bits")
                    b |= ((low[bit // 8] >> (bit % 8)) & 1) << j
                    bit += 1
                z[c][t] = (h << s) | b
        bit = (bit + 7) // 8 * 8
    for (c, t), h in zip(high, vals):
        if shifts[c] == 0:
            z[c][t] = h
    if bit // 8 != len(low):
        raise SpecError("low bits left over")
    r = [[(v >> 1) ^ -(v & 1) for v in col] for col in z]
    for c in refs:
        for t in range(3, L):
            r[c][t] += (coef[c] * r[ref[c]][t] + 32) // 64
    m = []
    for c in range(C):
        x = list(r[c])
        for j in range(order[c] - 1, -1, -1):
            for t in range(j + 1, L):
                x[t] += x[t - 1]
        if unwrapped[c]:
            if not 0 <= cols[c]["scale"] <= 15:
                raise SpecError("unwrap scale")
            turn = 360 * 10 ** cols[c]["scale"]
            x = [lo[c] + (v - lo[c]) % turn for v in x]
        if still[c]:
            x = [x[0]] * L
        m.append(x)
    stored = [(c, t) for c in range(C) for t in (range(1) if still[c] else range(L))]
    code = [[0] * L for _ in range(C)]
    for c, t in stored:
        if m[c][t] == 0:
            if pos >= len(buf):
                raise SpecError("codes")
            code[c][t] = buf[pos]
            pos += 1
    for c in range(C):
        if still[c]:
            code[c] = [code[c][0]] * L
    fine = [[0] * L for _ in range(C)]

    def count(c, t):
        col = cols[c]
        if col["style"] != 2:
            return 0
        if m[c][t] != 0:
            return max(0, col["digits"] - _digits(abs(m[c][t])))
        return col["digits"] if code[c][t] >= 2 else 0

    k_of = {(c, t): count(c, t) for c, t in stored}
    for k in sorted({k for k in k_of.values() if k > 0}):
        sel = [ct for ct in stored if k_of[ct] == k]
        vals, pos = _uplanes(buf, pos, len(sel), _FINE_WIDTH[k])
        for (c, t), v in zip(sel, vals):
            if v >= 10**k:
                raise SpecError("fine digits")
            fine[c][t] = v
    for c in range(C):
        if still[c]:
            fine[c] = [fine[c][0]] * L
    exceptions = []
    for limit in (L * C, L * (C + 1)):
        K = struct.unpack_from("<I", buf, pos)[0]
        pos += 4
        found = {}
        if K:
            gaps, pos = _uplanes(buf, pos, K)
            lengths, pos = _uplanes(buf, pos, K)
            e = -1
            for g, ln in zip(gaps, lengths):
                e += 1 + g
                if e >= limit or pos + ln > len(buf):
                    raise SpecError("exception")
                found[e] = bytes(buf[pos : pos + ln])
                pos += ln
        exceptions.append(found)
    if pos != len(buf):
        raise SpecError("chunk bytes left over")
    return m, code, fine, exceptions[0], exceptions[1]


def _number7(col, m, code, fine):
    """SPEC 11.4: (the number's decimal value as (negative, A, q): V = ±A·10^-q, its text)."""
    style, d, P, S = col["style"], col["digits"], col["digits"], col["scale"]
    if style in (0, 1):
        neg = m < 0 or (m == 0 and code % 2 == 1)
        A, q = abs(m), d
        if style == 1:
            z = d - col["least"]
            while z > 0 and A % 10 == 0 and A:
                A, q, z = A // 10, q - 1, z - 1
            if A == 0:
                q = col["least"]
        return (neg, abs(m), d), _plain(neg, A, q, col["lead"])
    if m != 0:
        g = _digits(abs(m))
        M = abs(m) * 10 ** (P - g) + fine if g <= P else abs(m) // 10 ** (g - P)
        e = S + P - g
        neg = m < 0
    elif code < 2:
        return (code == 1, 0, 0), b"-0" if code == 1 else b"0"
    else:
        M, e, neg = fine, S + P + code // 2 - 1, code % 2 == 1
    x = P - 1 - e
    if x < -4 or x >= P:
        digits = str(M).rstrip("0") or "0"
        mant = digits[0] + ("." + digits[1:] if len(digits) > 1 else "")
        text = ("-" if neg else "") + mant + ("E" if col["upper"] else "e") + ("-" if x < 0 else "+") + str(abs(x)).zfill(col["expw"])
        return (neg, M, e), text.encode()
    q, A = e, M
    while q > 0 and A % 10 == 0:
        A, q = A // 10, q - 1
    return (neg, M, e), _plain(neg, A, q, col["lead"])


def _plain(neg, A, q, lead):
    whole, frac = divmod(A, 10**q)
    head = str(whole) if whole > 0 else ("" if lead == 0 and q > 0 else "0")
    return (("-" if neg else "") + head + ("." + str(frac).zfill(q) if q > 0 else "")).encode()


def _lossless(f, ds, rows, first, dctx, file_size):
    """SPEC 11.2-11.6: a lossless clip's (motion (rotations, translations), source file bytes)."""
    n = struct.unpack_from("<I", first, 0)[0]
    meta = _json(first[4 : 4 + n])
    if "skeleton_ref" in meta:
        meta["skeleton"] = _shared_skeleton(f, meta["skeleton_ref"], file_size)
    C = meta["columns"]
    lengths = meta["text_lengths"]
    if len(lengths) != C + 3 or 4 + n + 12 * C + sum(lengths) != len(first):
        raise SpecError("lossless metadata lengths")
    cols, delta = [], []
    for c in range(C):
        style, digits, least, lead, expw, upper, scale, dv = struct.unpack_from("<6Bhi", first, 4 + n + 12 * c)
        if style > 2 or digits > 17 or least > digits or expw > 4 or abs(scale) > 400 or (style == 2 and digits < 1):
            raise SpecError("lossless column")
        cols.append({"style": style, "digits": digits, "least": least, "lead": lead, "expw": expw, "upper": upper, "scale": scale})
        delta.append(dv)
    vcol = [sum(delta[: c + 1]) - 1 for c in range(C)]
    pos = 4 + n + 12 * C
    parts = []
    for ln in lengths:
        parts.append(first[pos : pos + ln])
        pos += ln
    head, tail, gaps = parts[0], parts[1], parts[2:]
    sk = meta["skeleton"]
    J, T = len(sk["names"]), meta["frame_count"]
    channels = meta["motion"]["channels"]
    if channels == "bvh":
        layout = [(j, ch) for j in range(J) for ch in sk["channels"][j]]
    elif channels == "amc":
        layout = [(j, d) for j in range(J) for d in sk["acclaim"]["dofs"][j]]
    else:
        raise SpecError("motion channels")
    W = len(layout)
    if sorted(v for v in vcol if v >= 0) != list(range(W)) or any(v < -1 for v in vcol):
        raise SpecError("value columns")
    starts = meta["chunk_starts"] + [T]
    text = [head]
    values = np.zeros((T, W))
    for c in range(len(starts) - 1):
        L = starts[c + 1] - starts[c]
        m, code, fine, nexc, gexc = _chunk7(_raw(ds, rows, c + 1), cols, L, dctx)
        for t in range(L):
            for c2 in range(C + 1):
                text.append(gexc.get(t * (C + 1) + c2, gaps[c2]))
                if c2 == C:
                    break
                k = t * C + c2
                (neg, A, q), num = _number7(cols[c2], m[c2][t], code[c2][t], fine[c2][t])
                if k in nexc:
                    num = nexc[k]
                    v = float(num)
                else:
                    v = -float(f"{A}e{-q}") if neg else float(f"{A}e{-q}")
                text.append(num)
                if vcol[c2] >= 0:
                    values[starts[c] + t, vcol[c2]] = v
    text.append(tail)
    return _motion7(meta, sk, layout, values), b"".join(text)


def _raw(ds, rows, row):
    """SPEC 3 steps 1-2: a frame's stored bytes, checked (a lossless chunk is not one zstd frame)."""
    off, length, crc, _ = (int(v) for v in rows[row])
    if off + length > ds.shape[0]:
        raise SpecError("truncated")
    raw = ds[off : off + length].tobytes()
    if zlib.crc32(raw) != crc:
        raise SpecError("crc")
    return raw


def _axis_quat(axis, theta):
    q = np.zeros(theta.shape + (4,))
    q[..., "xyz".index(axis)] = np.sin(theta / 2)
    q[..., 3] = np.cos(theta / 2)
    return q


def _motion7(meta, sk, layout, values):
    """SPEC 11.6: rotations (T, J, 4) and translations (T, J, 3) from channel values (T, W)."""
    T = values.shape[0]
    J = len(sk["names"])
    offsets = np.asarray(sk["offsets"], dtype=np.float64).reshape(J, 3)
    rot = np.zeros((T, J, 4))
    rot[..., 3] = 1.0
    tr = np.broadcast_to(offsets, (T, J, 3)).copy()
    amc = meta["motion"]["channels"] == "amc"
    degrees = meta["motion"].get("degrees", True) if amc else True
    for j in range(J):
        q = None
        for w, (jj, ch) in enumerate(layout):
            if jj != j:
                continue
            axis = ch[1] if amc else ch[0].lower()
            if (amc and ch[0] == "t") or (not amc and ch.endswith("position")):
                tr[:, j, "xyz".index(axis)] = values[:, w]
                continue
            theta = values[:, w] * (np.pi / 180.0) if degrees else values[:, w]
            r = _axis_quat(axis, theta)
            q = r if q is None else (_hamilton(r, q) if amc else _hamilton(q, r))
        if q is not None:
            if amc:
                a = np.asarray(sk["acclaim"]["axes"][j], dtype=np.float64)
                ai = a * np.array([-1.0, -1.0, -1.0, 1.0])
                q = _hamilton(_hamilton(np.broadcast_to(a, q.shape), q), np.broadcast_to(ai, q.shape))
            rot[:, j] = q
    return rot, tr
