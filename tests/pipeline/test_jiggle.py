"""``physrig jiggle``: the shaking belly end to end, and its bad input."""

import json

import av
import numpy as np
import pytest

from tests.conftest import assert_clean_failure


def write_obj(path, V, F):
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")


def test_belly_jiggles_to_mp4(physrig, tmp_path):
    out = tmp_path / "j.mp4"
    proc = physrig("jiggle", "--seconds", "0.5", "--fps", "20", "--size", "160x120", "--show-nodes", "-o", out)
    assert proc.returncode == 0, proc.stderr
    with av.open(str(out)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == 10
    # Boundary nodes are drawn red and free nodes blue.
    red = (frames[0][..., 0] > 150) & (frames[0][..., 1] < 90) & (frames[0][..., 2] < 90)
    blue = (frames[0][..., 2] > 150) & (frames[0][..., 0] < 110)
    assert red.sum() > 20 and blue.sum() > 20
    # The shaken body moves between frames.
    assert np.abs(frames[3].astype(int) - frames[0].astype(int)).mean() > 0.5


def test_soft_belly_keeps_every_tetrahedron_right_side_out(physrig, tmp_path):
    """A tenth of the default stiffness, shaken for the whole default clip: vector springs
    with finite-element weights turn no tetrahedron inside out (the paper's length springs
    turned thousands at this stiffness)."""
    proc = physrig("jiggle", "--stiffness", "20", "--size", "96x72", "-o", tmp_path / "soft.mp4")
    assert proc.returncode == 0, proc.stderr
    assert "(120 frames, 4.00 s; 0 tetrahedra inside out over them)" in proc.stdout, proc.stdout
    assert "inside out" not in proc.stderr


def test_open_mesh_gets_a_shell(physrig, tmp_path):
    from rig._shapes import icosphere

    V, F = icosphere(2)
    keep = (V[F][:, :, 2] > -0.3).all(axis=1)  # a sphere with a hole: open
    used = np.unique(F[keep])
    write_obj(tmp_path / "cap.obj", V[used] * 0.1, np.searchsorted(used, F[keep]))
    proc = physrig("jiggle", tmp_path / "cap.obj", "--seconds", "0.2", "--size", "96x96", "-o", tmp_path / "cap.mp4")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "cap.mp4").is_file()


def test_non_manifold_mesh_is_refused(physrig, tmp_path):
    from rig._shapes import icosphere

    V, F = icosphere(1)
    V = np.vstack([V * 0.1, [[0.3, 0.3, 0.3]]])
    F = np.vstack([F, [[F[0, 0], F[0, 1], len(V) - 1]]])
    write_obj(tmp_path / "fin.obj", V, F)
    proc = physrig("jiggle", tmp_path / "fin.obj", "-o", tmp_path / "x.mp4")
    assert_clean_failure(proc, r"non-manifold")
    assert not (tmp_path / "x.mp4").exists()


@pytest.mark.parametrize("flag, value, message", [
    ("--density", "0", r"--density.*must be positive"),
    ("--stiffness", "-5", r"--stiffness.*must be positive"),
    ("--damping", "-1", r"--damping.*zero or positive"),
])
def test_bad_physical_parameters(physrig, tmp_path, flag, value, message):
    assert_clean_failure(physrig("jiggle", flag, value, "-o", tmp_path / "x.mp4"), message)


def test_boundary_out_of_range(physrig, tmp_path):
    (tmp_path / "b.json").write_text(json.dumps({"vertices": [0, 1, 99999]}))
    proc = physrig("jiggle", "--boundary", tmp_path / "b.json", "-o", tmp_path / "x.mp4")
    assert_clean_failure(proc, r"vertices must lie in \[0, 642\), found \[0, 99999\]")
    assert not (tmp_path / "x.mp4").exists()


def test_boundary_from_file_fixes_those_columns(tmp_path):
    from pipeline._jiggle import read_boundary

    (tmp_path / "b.json").write_text(json.dumps({"vertices": [2], "nodes": [5]}))
    mask = read_boundary(tmp_path / "b.json", n_surface=4, n_nodes=13)
    np.testing.assert_array_equal(np.flatnonzero(mask), [2, 5, 6, 10])


def test_a_physics_file_sets_the_jiggle(tmp_path):
    """jiggle --physics: the file's fixed vertices hold the body there (the free nodes' motion
    falls)."""
    from pipeline._jiggle import JiggleConfig, run_jiggle
    from rig import PhysicsSettings, belly, write_physics

    V, _ = belly()
    front = np.flatnonzero(V[:, 2] > np.percentile(V[:, 2], 40))
    write_physics(tmp_path / "held.json", PhysicsSettings(len(V), stiffness=200.0, fixed=front))
    write_physics(tmp_path / "plain.json", PhysicsSettings(len(V), stiffness=200.0))
    motion = {}
    for name in ("plain", "held"):
        out = tmp_path / f"{name}.mp4"
        run_jiggle(JiggleConfig(output=out, seconds=1.0, width=96, height=96, physics_file=tmp_path / f"{name}.json"))
        with av.open(str(out)) as c:
            frames = np.array([f.to_ndarray(format="gray").astype(float) for f in c.decode(video=0)])
        motion[name] = np.abs(np.diff(frames[15:], axis=0)).mean()  # after the shaking: the jiggle alone
    assert motion["held"] < 0.5 * motion["plain"]
