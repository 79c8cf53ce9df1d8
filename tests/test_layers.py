"""The layers: the codec is bytes in, arrays out, with no container under it; imports point one
way (codec <- formats <- tools), without cycles or another module's private names."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mocodec.codec.decoder import ClipDecoder
from mocodec.codec.encoder import EncoderSettings, encode
from mocodec.codec.errors import FormatError
from mocodec.codec.layout import decompress, dictionary_decompressor
from mocodec.formats.container import Archive, write_archive
from mocodec.formats.load import load_clip

REPO = Path(__file__).resolve().parents[1]
LAYERS = ("codec", "formats", "tools")  # installed as mocodec.<layer>; each may import only those before it


def same_clip(a, b):
    for x, y in ((a.rotations, b.rotations), (a.translations, b.translations)):
        assert x.shape == y.shape and np.array_equal(x, y)
    assert a.skeleton.names == b.skeleton.names and a.frame_time == b.frame_time and a.unit == b.unit


def test_clip_decodes_from_plain_bytes_as_from_the_file(data_dir, tmp_path):
    clip = load_clip(data_dir / "hdm05/amc/HDM_bd_depositFloorR_001_120.amc")
    enc = encode(clip, EncoderSettings(chunk_frames=64))
    frames = [bytes(f) for f in enc.frames]  # nothing but bytes: no file, no HDF5
    assert len(frames) > 4 and all(type(f) is bytes for f in frames)
    dec = ClipDecoder(frames[0])
    path = tmp_path / "c.mch5"
    write_archive(path, [enc])
    with Archive(path) as a:
        name = a.names[0]
        same_clip(dec.decode(frames[1:], name=name), a.decode(name))
        # a range across chunk boundaries, starting and ending inside chunks
        start, stop = int(dec.starts[1]) - 5, int(dec.starts[3]) + 7
        part = dec.decode(frames[1:], start, stop)
        same_clip(part, a.decode(name, start, stop))
        # the same range from a function that hands over only the chunks asked for
        asked = []
        same_clip(dec.decode(lambda c: asked.append(c) or frames[1 + c], start, stop), part)
        assert asked == [0, 1, 2, 3]
        for t in (0.0, 0.5 / dec.rate, (int(dec.starts[2]) - 0.25) / dec.rate, (clip.frame_count - 1) / dec.rate):
            for x, y in zip(dec.pose(t, frames[1:]), a.pose(name, t)):
                assert np.array_equal(x, y)
    with pytest.raises(FormatError, match="chunk frames given"):
        dec.decode(frames[1:-1])


def test_archive_frames_decode_as_bytes_with_shared_skeleton_and_dictionary(data_dir, tmp_path):
    """An archive's stored frames, taken out as bytes, decode with the skeletons and dictionary
    handed to the decoder as a mapping and a decompressor."""
    import h5py

    files = sorted((data_dir / "bandai_namco").glob("*.bvh"))[:8]
    path = tmp_path / "many.mch5"
    write_archive(path, [encode(load_clip(f).frames(0, 40)) for f in files], dictionary=True)
    with h5py.File(path, "r") as f:  # SPEC 2: the catalog frame holds u32 n, JSON, then the index
        raw = f["frames"][()].tobytes()
        catalog = decompress(f["frames"].attrs["catalog"].tobytes(), "catalog")
        skeletons = {k: ds[()].tobytes() for k, ds in f["skeletons"].items()}
        dctx = dictionary_decompressor(decompress(f["dictionary"][()].tobytes(), "dictionary"), "dictionary")
    n = int.from_bytes(catalog[:4], "little")
    index = np.frombuffer(catalog, dtype="<u8", offset=4 + n).reshape(-1, 4)
    with Archive(path) as a:
        for entry in json.loads(catalog[4 : 4 + n])["clips"]:
            name, (lo, hi) = entry["name"], entry["rows"]
            frames = [raw[int(o) : int(o) + int(m)] for o, m, _, _ in index[lo:hi]]
            dec = ClipDecoder(frames[0], skeletons, dctx)
            assert "skeleton_ref" in dec.meta
            same_clip(dec.decode(frames[1:], name=name), a.decode(name))
        with pytest.raises(FormatError, match="is not in /skeletons"):
            ClipDecoder(frames[0], {}, dctx)


def modules():
    """{dotted name: path} of every module of the package (``codec.quat``, ``tools.cli``, ...)."""
    return {f"{layer}.{p.stem}": p for layer in LAYERS for p in sorted((REPO / layer).glob("*.py"))}


def imports(path: Path, name: str):
    """(imported module, names taken from it, line) for each import in the file, at module level
    or inside a function, relative ones resolved to dotted names like ``codec.layout``."""
    tree = ast.parse(path.read_text(), str(path))
    package = name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name.removeprefix("mocodec."), [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module.removeprefix("mocodec.")
            else:
                parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            names = [a.name for a in node.names]
            if base in LAYERS and not node.module:  # from . import quat, layout
                out += [(f"{base}.{n}", [], node.lineno) for n in names]
            else:
                out.append((base, names, node.lineno))
    return out


def test_codec_imports_nothing_from_formats_tools_or_h5py():
    bad = []
    for name, path in modules().items():
        layer = LAYERS.index(name.split(".")[0])
        for mod, _, line in imports(path, name):
            root = mod.split(".")[0]
            if root in LAYERS and LAYERS.index(root) > layer:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {mod}")
            if layer == 0 and root == "h5py":
                bad.append(f"{path.relative_to(REPO)}:{line} imports h5py")
    assert not bad, "\n".join(bad)
    codec = [f"mocodec.codec.{p.stem}" for p in sorted((REPO / "codec").glob("*.py"))]
    code = (f"import sys\nfor m in {codec!r}: __import__(m)\n"
            "print(sorted(m for m in sys.modules if m == 'h5py' or m.startswith(('mocodec.formats', 'mocodec.tools'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_no_import_cycle_and_no_private_names_across_modules():
    """Not even through an import inside a function (`cli` and `codec_cmd` once imported each other so)."""
    mods = modules()
    graph = {name: sorted({m for m, _, _ in imports(path, name) if m in mods and m != name})
             for name, path in mods.items()}
    state, cycles = {}, []

    def visit(n, trail):
        state[n] = "open"
        for m in graph[n]:
            if state.get(m) == "open":
                cycles.append(" -> ".join(trail[trail.index(m):] + [m]))
            elif m not in state:
                visit(m, trail + [m])
        state[n] = "done"

    for n in graph:
        if n not in state:
            visit(n, [n])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)
    private = []
    for name, path in mods.items():
        for mod, names, line in imports(path, name):
            taken = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if taken and mod != name:
                private.append(f"{path.relative_to(REPO)}:{line} takes {', '.join(taken)} from {mod}")
        # module._private through an imported module of the package
        tree = ast.parse(path.read_text())
        aliases = {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.level
                   for a in node.names if f"{name.split('.')[0]}.{a.name}" in mods}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                private.append(f"{path.relative_to(REPO)}:{node.lineno} uses {node.value.id}.{node.attr}")
    assert not private, "\n".join(private)
