"""What the hostile-input cases are made of: real inputs made by physrig itself (a short
synthetic clip, its track, a small rig and mesh, a GLB) and the damaged, hostile or
look-alike files made from them, and the runner that checks what a user relies on."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from rig import save_rig, write_glb
from tests.rig.test_rig_io import tetra_rig

TETRA_OBJ = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def build_assets(root: Path) -> dict[str, Path]:
    """The valid inputs every case copies from: a 1.5-s clip (physrig synth) and its track
    (physrig track), a small rig (.npz and .glb), a closed mesh, JSON side files."""
    from pipeline.cli import main

    root.mkdir(parents=True, exist_ok=True)
    assert main(["synth", "-o", str(root / "synth"), "--seconds", "1.5", "--fps", "15", "--size", "320x240",
                 "--random-state", "3"]) == 0
    clip = root / "clip.mp4"
    shutil.copy(root / "synth" / "video.mp4", clip)
    assert main(["track", str(clip), "-o", str(root / "track.npz")]) == 0
    save_rig(root / "rig.npz", tetra_rig())
    write_glb(root / "rig.glb", tetra_rig())
    (root / "mesh.obj").write_text(TETRA_OBJ)
    (root / "beta.json").write_text(json.dumps({"default": 1.0, "regions": [{"part": "skin", "beta": 2.0}]}))
    (root / "boundary.json").write_text(json.dumps({"vertices": [0, 1]}))
    (root / "pairs.json").write_text(json.dumps({"pairs": [{"source": 0, "target": 0}]}))
    (root / "override.json").write_text(json.dumps({"landmarks": {"1": {"vertex": 0}}}))
    return {p.name: p for p in root.iterdir() if p.is_file()}


# ---------------------------------------------------------------- damaged files


def glb_edit(edit):
    """A maker of a GLB: the valid one with its JSON edited by ``edit(gltf)`` (in place, or
    returning the JSON value to write instead)."""
    def make(assets, path):
        shutil.copy(assets["rig.glb"], path)
        gltf = json.loads(_json_chunk(path))
        out = edit(gltf)
        _rewrite_raw_json(path, gltf if out is None else out)
    return make


def _json_chunk(path: Path) -> bytes:
    import struct

    data = path.read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    return data[20:20 + jlen]


def _rewrite_raw_json(path: Path, value) -> None:
    import struct

    data = path.read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    js = json.dumps(value).encode()
    js += b" " * ((-len(js)) % 4)
    rest = data[20 + jlen:]
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 20 + len(js) + len(rest)) + struct.pack("<II", len(js), 0x4E4F534A)
                     + js + rest)


def npz_edit(source: str, edit):
    """A maker of an .npz: the arrays of ``source`` edited by ``edit(dict)``."""
    def make(assets, path):
        with np.load(assets[source], allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        edit(arrays)
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
    return make


def text(content: str | bytes):
    def make(assets, path):
        path.write_bytes(content.encode() if isinstance(content, str) else content)
    return make


def copy_of(name: str, cut: float | None = None):
    def make(assets, path):
        data = assets[name].read_bytes()
        path.write_bytes(data[:int(len(data) * cut)] if cut else data)
    return make


def pickled(assets, path):
    with open(path, "wb") as fh:
        np.savez(fh, format_version=np.array([{"a": 1}], dtype=object))


def fifo(assets, path):
    os.mkfifo(path)


def folder(assets, path):
    path.mkdir()


# ---------------------------------------------------------------- the runner


def snapshot(root: Path) -> dict[str, str]:
    """Every file under ``root`` (symlinks as their target) with its SHA-256."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = "-> " + os.readlink(p)
        elif p.is_file() and not p.is_fifo():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run_cli(argv: list[str], capfd) -> tuple[int, str, str]:
    """``physrig ARGV`` in this process (its imports paid once for all cases); exit status,
    stdout and stderr as a user sees them."""
    from pipeline.cli import main

    capfd.readouterr()
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capfd.readouterr()
    return code, out, err


def assert_one_line(err: str, match: str, prefix: str = "error") -> None:
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert re.search(match, lines[0]), lines[0]
    assert ".partial" not in lines[0], lines[0]
    assert f": {prefix}: " in lines[0] or (prefix == "error" and "error:" in lines[0]), lines[0]


@contextlib.contextmanager
def tmpfs(path: Path, size: str = "2m", readonly: bool = False):
    """A small memory file system at ``path`` (root: the disk-full and read-only cases)."""
    path.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}" + (",ro" if readonly else ""), "tmpfs", str(path)],
                   check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


@contextlib.contextmanager
def readonly_bind(src: Path, dst: Path):
    """``src`` seen read-only at ``dst``."""
    dst.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "--bind", str(src), str(dst)], check=True)
    try:
        subprocess.run(["mount", "-o", "remount,ro,bind", str(dst)], check=True)
        yield dst
    finally:
        subprocess.run(["umount", "-l", str(dst)], check=False)
