"""The exporters, on a take whose every number is known: what each file says must be what
was handed over (a tool that imports it sees the performance), each format chosen by the
registry's suffix, not the path's."""

import csv
import json
import math

import numpy as np
import pytest

from export import EXPORTERS, GLTF_TO_BLENDER, Take, read_pc2, write_exports, write_pc2
from physrig import UsageError
from rig import Performance, primitive_vertices
from tests.rig.test_rig_io import tetra_rig

FPS = 25.0


def _yaw_pose(yaw: float, t=(0.01, -0.02, 0.5)) -> np.ndarray:
    """Camera from rig (OpenCV axes) of a head turned by ``yaw`` about its up axis, facing the camera."""
    c, s = math.cos(yaw), math.sin(yaw)
    turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    P = np.eye(4)
    P[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ turn  # facing the camera: the rig's +Z towards the camera's -z
    P[:3, 3] = t
    return P


@pytest.fixture
def take():
    rig = tetra_rig()
    T = 5
    weights = np.linspace(0, 1, T)[:, None] * np.array([[1.0, 0.25]])
    yaws = np.radians([0.0, 5.0, 10.0, 15.0, 20.0])
    pose = np.stack([_yaw_pose(y) for y in yaws])
    residual = np.full(T, 0.5)
    weights[2], pose[2], residual[2] = np.nan, np.nan, np.nan  # a frame with no face
    perf = Performance(weights, list(rig.names), pose, np.eye(3), residual, np.arange(T) / FPS, np.zeros((0, 3)))
    surfaces = np.stack([rig.evaluate(np.nan_to_num(w)) for w in weights])
    return Take(perf, FPS, rig, surfaces, {"frames": T, "fps": FPS})


def test_live_link_csv_holds_the_weights_and_the_head_turn(take, tmp_path):
    """At the video's own frames (``csv_fps`` None): each row is a frame with a face, its
    weights and head angles as handed over."""
    from dataclasses import replace

    path = tmp_path / "w.csv"
    write_exports(replace(take, csv_fps=None), {".csv": path})
    rows = list(csv.reader(path.open()))
    header, body = rows[0], rows[1:]
    assert header[:4] == ["Timecode", "BlendShapeCount", "Up", "Side"] and header[4] == "HeadYaw"
    assert len(body) == 4  # the frame with no face is left out
    present = [0, 1, 3, 4]
    got = np.array([[float(v) for v in r[2:4]] for r in body])
    np.testing.assert_allclose(got, take.performance.weights[present], atol=1e-6)
    yaw = np.array([float(r[header.index("HeadYaw")]) for r in body])
    np.testing.assert_allclose(np.abs(yaw), np.radians([0.0, 5.0, 15.0, 20.0]), atol=1e-6)
    for column in ("HeadPitch", "HeadRoll"):  # a turn about the head's up axis alone
        np.testing.assert_allclose([float(r[header.index(column)]) for r in body], 0.0, atol=1e-6)
    assert [r[0] for r in body][:2] == ["00:00:00:00.000", "00:00:00:01.000"]


def test_pc2_is_the_surface_in_blender_axes(take, tmp_path):
    path = tmp_path / "s.pc2"
    write_exports(take, {".pc2": path})
    points, start, sampling = read_pc2(path)
    order = primitive_vertices(take.character)
    assert points.shape == (5, len(order), 3) and (start, sampling) == (0.0, 1.0)  # frames, as Blender writes them
    np.testing.assert_allclose(points, take.surfaces[:, order] @ GLTF_TO_BLENDER.T, atol=1e-7)
    np.testing.assert_allclose(GLTF_TO_BLENDER @ [0.0, 1.0, 0.0], [0, 0, 1])  # glTF's up is Blender's +Z
    np.testing.assert_allclose(GLTF_TO_BLENDER @ [0.0, 0.0, 1.0], [0, -1, 0])  # facing +Z is facing -Y


def test_animated_glb_plays_the_present_frames(take, tmp_path):
    from rig import read_glb
    from rig._gltf import _parse_glb, _read_accessor

    path = tmp_path / "a.glb"
    write_exports(take, {".glb": path})
    rig = read_glb(path)
    assert rig.names == take.character.names
    gltf, binary = _parse_glb(path.read_bytes(), str(path))
    (animation,) = gltf["animations"]
    by_path = {ch["target"]["path"]: animation["samplers"][ch["sampler"]] for ch in animation["channels"]}
    times = _read_accessor(gltf, binary, by_path["weights"]["input"], "a")[:, 0]
    np.testing.assert_allclose(times, np.array([0, 1, 3, 4]) / FPS, atol=1e-6)
    weights = _read_accessor(gltf, binary, by_path["weights"]["output"], "a").reshape(4, 2)
    np.testing.assert_allclose(weights, take.performance.weights[[0, 1, 3, 4]], atol=1e-6)
    q = _read_accessor(gltf, binary, by_path["rotation"]["output"], "a")  # (x, y, z, w)
    angle = 2 * np.degrees(np.arctan2(np.linalg.norm(q[:, :3], axis=1), np.abs(q[:, 3])))
    np.testing.assert_allclose(angle, [0.0, 5.0, 15.0, 20.0], atol=1e-4)  # the head's turn, as seen
    t = _read_accessor(gltf, binary, by_path["translation"]["output"], "a")
    np.testing.assert_allclose(t, 0.0, atol=1e-7)  # relative to the first frame; the head did not move


def test_the_report_is_the_dict(take, tmp_path):
    path = tmp_path / "r.json"
    write_exports(take, {".json": path})
    assert json.loads(path.read_text()) == take.report


def test_the_registry_key_chooses_the_format_and_missing_parts_are_named(take, tmp_path):
    written = write_exports(take, {".csv": tmp_path / "weights.txt", ".glb": None})
    assert written == [tmp_path / "weights.txt"]
    assert (tmp_path / "weights.txt").read_text().startswith("Timecode,")
    assert set(EXPORTERS) == {".csv", ".glb", ".pc2", ".json"}
    bare = Take(take.performance, FPS)
    with pytest.raises(UsageError, match="GLB needs the take's character"):
        write_exports(bare, {".glb": tmp_path / "x.glb"})
    with pytest.raises(UsageError, match="point cache needs the take's character"):
        write_exports(bare, {".pc2": tmp_path / "x.pc2"})
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "x.pc2").exists()


def test_write_pc2_without_an_order_keeps_the_points(tmp_path):
    frames = np.random.default_rng(0).normal(size=(3, 7, 3))
    write_pc2(tmp_path / "p.pc2", frames)
    points, start, sampling = read_pc2(tmp_path / "p.pc2")
    np.testing.assert_allclose(points, frames.astype(np.float32))
    assert (start, sampling) == (0.0, 1.0)
