"""Bad input through the command line: one line naming the problem, non-zero exit, no output."""


import numpy as np
import pytest

from rig import save_rig, write_glb
from tests.conftest import assert_clean_failure
from tests.rig.test_rig_io import _rewrite_glb, tetra_rig


def _glb_with_short_target(path):
    write_glb(path, tetra_rig())

    def shorten(gltf):
        gltf["accessors"][gltf["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]]["count"] = 1

    _rewrite_glb(path, path, shorten)


def _make(kind, d):
    if kind == "missing":
        return d / "nope.npz"
    if kind == "corrupt":
        p = d / "rig.npz"
        save_rig(p, tetra_rig())
        p.write_bytes(p.read_bytes()[:200])
        return p
    if kind == "not_a_rig":
        p = d / "rig.npz"
        np.savez(p, hello=np.arange(3))
        return p
    if kind == "no_faces":
        p = d / "cloud.obj"
        p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
        return p
    if kind == "short_morph":
        p = d / "bad.glb"
        _glb_with_short_target(p)
        return p
    raise AssertionError(kind)


@pytest.mark.parametrize("kind, message", [
    ("missing", r"rig file not found: .*nope\.npz"),
    ("corrupt", r"cannot read rig file .*damaged"),
    ("not_a_rig", r"cannot read rig file"),
    ("no_faces", r"no faces found"),
    ("short_morph", r"morph target 'up' .* 1 positions, the mesh has \d+ vertices"),
])
def test_bad_rig_files(physrig, tmp_path, kind, message):
    src = tmp_path / "in"
    src.mkdir()
    rig = _make(kind, src)
    out = tmp_path / "out"
    proc = physrig("preview", "--rig", rig, "--expressions", "up", "--seconds", "0.1", "--size", "64x64",
                   "-o", out / "p.mp4")
    assert_clean_failure(proc, message)
    assert not out.exists() or not list(out.iterdir())


def test_unknown_expression(physrig, tmp_path):
    proc = physrig("preview", "--expressions", "jawOpen,smirkLeft", "-o", tmp_path / "p.mp4")
    assert_clean_failure(proc, r"unknown expression 'smirkLeft'; the rig has: .*jawOpen")
    assert not list(tmp_path.iterdir())


def test_unwritable_output_path(physrig, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    proc = physrig("preview", "--expressions", "jawOpen", "--seconds", "0.1", "-o", blocker / "p.mp4")
    assert_clean_failure(proc, r"cannot .*a_file.*choose another path")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_output_path_is_a_directory(physrig, tmp_path):
    proc = physrig("preview", "--expressions", "jawOpen", "--seconds", "0.1", "-o", tmp_path)
    assert_clean_failure(proc, r"is a directory")
    assert not list(tmp_path.iterdir())
