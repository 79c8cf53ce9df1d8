"""Lossless mode (issue 14): bytes against xz -9e and zstd -19 --long, and speed.

    python benchmarks/bench_lossless.py [--sets hdm05,bandai,cmu,xia] [--quick]

For each dev set (ASF files included beside their AMCs; CMU is both CMU folders), prints the
source bytes, the bytes of the .mch5 file `mocodec encode SET OUT.mch5 --lossless` writes (one
archive per set), and in the same run the same files through xz -9e (Python's lzma, preset 9 |
EXTREME, as ``xz -9e`` writes) and zstd -19 --long (window 2^27, long-distance matching), each
file compressed on its own and the whole set as one tar; then the ratios to xz -9e, and the
encode and restore speed in MB of source text per CPU second (one core): of the library calls
(`encode_source` + `write_archive`, `Archive.read_file`) and of the whole commands (``mocodec
encode --lossless --jobs 1`` and ``mocodec restore`` as child processes, their user + system
CPU time, start-up included). Every file is checked to restore byte for byte (same sha256), by
the library and by the command. ``--quick`` skips the whole-set tar baselines.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import lzma
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import zstandard

from _common import DATA
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.lossless import TextFile, encode_source, relative_names

SETS = {
    "hdm05": ["hdm05"],
    "bandai": ["bandai_namco"],
    "cmu": ["cmu_asfamc", "cmu_bvh"],
    "xia": ["xia_style"],
}


def files_of(folders: list) -> list:
    return sorted(p for f in folders for p in (DATA / f).rglob("*") if p.suffix.lower() in (".bvh", ".amc", ".asf"))


def child_cpu(cmd: list) -> float:
    """User + system CPU seconds of one command run as a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=dict(os.environ, OMP_NUM_THREADS="1"))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def whole_commands(folders: list, paths: list, names: list, d: Path) -> tuple[float, float, list]:
    """CPU seconds of ``mocodec encode --lossless --jobs 1`` and ``mocodec restore`` on the set,
    and the files the command did not restore byte for byte."""
    out, back = d / "cmd.mch5", d / "back"
    mocodec = [sys.executable, "-m", "mocodec.tools.cli"]
    encode = child_cpu(mocodec + ["encode", *[str(DATA / f) for f in folders], str(out), "--lossless", "--jobs", "1"])
    restore = child_cpu(mocodec + ["restore", str(out), str(back)])
    common = Path(os.path.commonpath([str(p.parent) for p in paths]))
    bad = [n for p in paths if (back / (n := str(p.relative_to(common)))).read_bytes() != p.read_bytes()]
    return encode, restore, bad


def xz(data: bytes) -> int:
    return len(lzma.compress(data, preset=9 | lzma.PRESET_EXTREME))


_ZSTD_LONG = zstandard.ZstdCompressionParameters.from_level(19, window_log=27, enable_ldm=True)


def zstd_long(data: bytes) -> int:
    return len(zstandard.ZstdCompressor(compression_params=_ZSTD_LONG).compress(data))


def tar_of(paths: list) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.GNU_FORMAT) as tar:
        for p in paths:
            tar.add(p, arcname=str(p.relative_to(DATA)))
    return buf.getvalue()


def measure(name: str, folders: list, quick: bool) -> dict:
    paths = files_of(folders)
    datas = [p.read_bytes() for p in paths]
    raw = sum(map(len, datas))
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / f"{name}.mch5"
        t = time.process_time()
        stored = [encode_source(p, n) for p, n in zip(paths, relative_names(paths))]
        write_archive(out, [s for s in stored if not isinstance(s, TextFile)], texts=[s for s in stored if isinstance(s, TextFile)])
        encode = time.process_time() - t
        ours = out.stat().st_size
        t = time.process_time()
        with Archive(out) as a:
            back = {n: a.read_file(n) for n in a.files}
        restore = time.process_time() - t
        cmd_encode, cmd_restore, cmd_bad = whole_commands(folders, paths, relative_names(paths), Path(d))
    names = relative_names(paths)
    bad = [n for n, dat in zip(names, datas) if hashlib.sha256(back.get(n, b"")).digest() != hashlib.sha256(dat).digest()]
    row = {
        "set": name,
        "files": len(paths),
        "raw": raw,
        "ours": ours,
        "xz_each": sum(map(xz, datas)),
        "zstd_each": sum(map(zstd_long, datas)),
        "encode_mbs": raw / encode / 1e6,
        "restore_mbs": raw / restore / 1e6,
        "cmd_encode_mbs": raw / cmd_encode / 1e6,
        "cmd_restore_mbs": raw / cmd_restore / 1e6,
        "bad": bad + [f"{n} (by the command)" for n in cmd_bad],
        "text_files": sum(isinstance(s, TextFile) and s.note is not None for s in stored),
    }
    if not quick:
        tar = tar_of(paths)
        row["xz_tar"] = xz(tar)
        row["zstd_tar"] = zstd_long(tar)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(SETS), help=f"comma-separated sets (default: all: {','.join(SETS)})")
    ap.add_argument("--quick", action="store_true", help="skip the whole-set tar baselines")
    args = ap.parse_args()
    rows = [measure(n, SETS[n], args.quick) for n in args.sets.split(",")]
    head = f"{'set':11s} {'files':>5s} {'source':>10s} {'mocodec':>9s} {'xz -9e':>9s} {'zstd-19L':>9s} {'/xz':>6s} {'/zstd':>6s}"
    if not args.quick:
        head += f" {'xz tar':>9s} {'zstd tar':>9s} {'/xz tar':>7s}"
    head += f" {'enc MB/s':>8s} {'res MB/s':>8s} {'cmd enc':>7s} {'cmd res':>7s}"
    print(head)
    for r in rows:
        line = (
            f"{r['set']:11s} {r['files']:5d} {r['raw']:10d} {r['ours']:9d} {r['xz_each']:9d} {r['zstd_each']:9d} "
            f"{r['ours'] / r['xz_each']:6.3f} {r['ours'] / r['zstd_each']:6.3f}"
        )
        if not args.quick:
            line += f" {r['xz_tar']:9d} {r['zstd_tar']:9d} {r['ours'] / r['xz_tar']:7.3f}"
        line += f" {r['encode_mbs']:8.1f} {r['restore_mbs']:8.1f} {r['cmd_encode_mbs']:7.1f} {r['cmd_restore_mbs']:7.1f}"
        print(line)
        if r["bad"]:
            print(f"  NOT RESTORED BYTE FOR BYTE: {', '.join(r['bad'])}")
        if r["text_files"]:
            print(f"  {r['text_files']} BVH/AMC file(s) kept as text only (not decodable as motion)")
    raw = sum(r["raw"] for r in rows)
    print(f"all sets: {sum(r['ours'] for r in rows) / sum(r['xz_each'] for r in rows):.3f} x xz -9e (each file); "
          f"{raw / 1e6:.1f} MB of source; MB/s are MB of source text per CPU second, one core "
          "(library calls, then whole commands)")


if __name__ == "__main__":
    main()
