"""An independent decoder written from SPEC.md alone: numpy, h5py, zstandard and the standard
library; nothing of mocodec. It proves SPEC.md is enough to read the format."""

from __future__ import annotations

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


def _catalog(f):
    """SPEC 2: the catalog's JSON and its index (F, 4)."""
    raw = np.asarray(f["frames"].attrs["catalog"], dtype=np.uint8).tobytes()
    if zlib.crc32(raw) != int(f["frames"].attrs["catalog_crc32"]):
        raise SpecError("catalog crc")
    data = zstandard.ZstdDecompressor().decompress(raw)
    n = struct.unpack_from("<I", data, 0)[0]
    if (len(data) - 4 - n) % 32:
        raise SpecError("catalog index")
    return json.loads(data[4 : 4 + n]), np.frombuffer(data, dtype="<u8", offset=4 + n).reshape(-1, 4)


def _frame(ds, rows, row, dctx):
    off, length, crc, _ = (int(v) for v in rows[row])
    if off + length > ds.shape[0]:
        raise SpecError("truncated")
    raw = ds[off : off + length].tobytes()
    if zlib.crc32(raw) != crc:
        raise SpecError("crc")
    return dctx.decompress(raw)


def _decompressor(f):
    """SPEC 3.1: the file's dictionary, if it has one."""
    if "dictionary" not in f:
        return zstandard.ZstdDecompressor()
    raw = f["dictionary"][()].tobytes()
    if zlib.crc32(raw) != int(f["dictionary"].attrs["crc32"]):
        raise SpecError("dictionary crc")
    content = zstandard.ZstdDecompressor().decompress(raw)
    return zstandard.ZstdDecompressor(dict_data=zstandard.ZstdCompressionDict(content))


def _metadata(data):
    n = struct.unpack_from("<I", data, 0)[0]
    meta = json.loads(data[4 : 4 + n])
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
        holder[key] = np.frombuffer(data, dtype=dtype, count=count, offset=pos).reshape(shape).astype(np.float64)
        pos += np.dtype(dtype).itemsize * count
    if pos != len(data):
        raise SpecError("metadata length")
    return meta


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
            if not c or "/" in c or "\\" in c or ".." in c or any(ord(x) < 32 or ord(x) == 127 for x in c) or c in out:
                raise SpecError("clip name")
            out[c] = None
        path = os.path.realpath(os.path.join(folder, name))
        if os.path.dirname(path) != folder:
            raise SpecError("shard outside the folder")
        if not os.path.isfile(path):
            raise SpecError("shard missing")
        if os.path.getsize(path) != s["bytes"]:
            raise SpecError("shard size")
        with h5py.File(path, "r") as f:
            if int(f["frames"].attrs["catalog_crc32"]) != s["catalog_crc32"]:
                raise SpecError("shard catalog crc")
        clips = decode_file(path)
        if list(clips) != s["clips"]:
            raise SpecError("shard clips")
        out.update(clips)
    return out


def decode_file(path) -> dict:
    """{clip name: (rotations (T, J, 4), translations (T, J, 3))}; a folder is a collection (SPEC 9)."""
    import os

    if os.path.isdir(path):
        return decode_collection(path)
    out = {}
    with h5py.File(path, "r") as f:
        if _text(f.attrs["format"]) != "mocodec":
            raise SpecError("format")
        if int(f.attrs["format_version"]) != 1:
            raise SpecError("version")
        dctx = _decompressor(f)
        catalog, index = _catalog(f)
        ds = f["frames"]
        for entry in catalog["clips"]:
            name = entry["name"]
            rows = index[entry["rows"][0] : entry["rows"][1]]
            meta = _metadata(_frame(ds, rows, 0, dctx))
            if "skeleton_ref" in meta:  # SPEC 4.1
                sds = f["skeletons"][meta["skeleton_ref"]]
                raw = sds[()].tobytes()
                if zlib.crc32(raw) != int(sds.attrs["crc32"]):
                    raise SpecError("skeleton crc")
                meta["skeleton"] = _metadata(zstandard.ZstdDecompressor().decompress(raw))["skeleton"]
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
                buf = _frame(ds, rows, c + 1, dctx)
                L, K, N, C, A = struct.unpack_from("<5I", buf, 0)
                pos = 20
                gaps, pos = _planes(buf, pos, K - 1, 1)
                keys = np.concatenate([[0], np.cumsum(gaps[:, 0])]).astype(np.int64)
                refs, pos = _planes(buf, pos, 1, A)
                d, pos = _planes(buf, pos, K, C)
                r, pos = _planes(buf, pos, N, C) if N else (None, pos)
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
    return out
