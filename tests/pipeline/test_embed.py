"""The automatic landmark embedding, checked on views it was not built from."""

import json

import numpy as np
import pytest

from physrig import NoFaceError, RigFormatError
from pipeline._embed import apply_overrides, build_embedding, view_pose
from rig import Rig, load_rig, save_rig


@pytest.fixture(scope="module")
def embedded(default_rig):
    embedding, report = build_embedding(default_rig)
    return embedding, report


def track_render(rig, pose, V=None):
    from physrig.paths import face_model_dir
    from render import FaceRenderer, RenderOptions
    from tracking import FaceDetector, LandmarkModel

    d = FaceDetector(face_model_dir() / "face_detector.onnx")
    lm = LandmarkModel(face_model_dir() / "face_landmarks_detector.onnx")
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions()) as r:
        frame = r.render(rig.neutral if V is None else V, pose)
        camera = r.camera
    res = lm.run(frame.color, d.detect(frame.color)[0].roi())
    for _ in range(2):
        res = lm.run(frame.color, res.next_roi())
    return res.points, camera


@pytest.mark.parametrize("yaw, pitch", [(6.0, 3.0), (-16.0, -5.0)])
def test_embedding_reprojects_onto_the_tracked_landmarks_of_a_new_view(default_rig, embedded, yaw, pitch):
    embedding, _ = embedded
    pose = view_pose(yaw, pitch)
    tracked, camera = track_render(default_rig, pose)
    pts = embedding.points(default_rig.neutral, default_rig.faces)
    uv, _ = camera.project(pts @ pose[:3, :3].T + pose[:3, 3])
    err = np.linalg.norm(uv - tracked, axis=1)
    inner = ~embedding.contour
    # The face is about 150 px wide here: 2.5 px is under 2% of it.
    assert err[inner].mean() < 2.5 and np.percentile(err[inner], 95) < 5.0


@pytest.mark.parametrize("yaw, pitch", [(28.0, -22.0), (-12.0, 24.0)])
def test_the_tracker_model_predicts_the_landmarks_of_a_new_view_and_expression(default_rig, embedded, yaw, pitch):
    """Turned and smiling, off the grid the sliding was measured on: the surface points
    plus the measured sliding and motion land nearer the tracker's landmarks than the
    surface points do."""
    from dataclasses import replace

    from pipeline._synth import camera_from_world
    from rig import SubspaceFitter

    embedding, _ = embedded
    rig = replace(default_rig, embedding=embedding)
    a = np.zeros(len(rig.names))
    a[[rig.names.index(n) for n in ("mouthSmileLeft", "mouthSmileRight")]] = 0.6
    a[rig.names.index("jawOpen")] = 0.3
    pose = view_pose(yaw, pitch)
    tracked, camera = track_render(rig, pose, rig.evaluate(a))
    M = camera_from_world(camera) @ pose
    K = camera.intrinsics()

    def error(model_rig):
        X = SubspaceFitter(model_rig, K).model_points(a, M[:3, :3], M[:3, 3]) @ M[:3, :3].T + M[:3, 3]
        return np.linalg.norm(X[:, :2] / X[:, 2:] * K[0, 0] + K[:2, 2] - tracked, axis=1).mean()

    modelled, surface = error(rig), error(replace(rig, embedding=embedding.surface_only()))
    # Pixels, mean over the 478 (the face is about 150 px wide: 3 px is 2% of it).
    assert modelled < 0.6 * surface and modelled < 3.0


def test_embedding_puts_landmarks_where_they_belong(default_rig, embedded):
    embedding, report = embedded
    assert report.views >= 5 and embedding.mask.all()
    pts = embedding.points(default_rig.neutral, default_rig.faces)
    skin = default_rig.vertices_of_part("skin")
    nose_tip = default_rig.neutral[skin][np.argmax(default_rig.neutral[skin, 2])]
    assert np.linalg.norm(pts[1] - nose_tip) < 0.01  # landmark 1 is the nose tip
    part = np.asarray(default_rig.part_names)[default_rig.face_part[embedding.triangle]]
    assert part[468] == "eye_right" and part[473] == "eye_left"  # iris centres on the eyeballs
    # The face mesh's landmarks lie on the skin, so that each blink moves its upper lid's
    # landmarks down to the lower lid's (a lid landmark snapped to the eyeball stays put).
    assert (part[:468] == "skin").all(), np.flatnonzero(part[:468] != "skin")
    assert set(part[468:478]) == {"eye_left", "eye_right"}
    for shape, upper, lower in (("eyeBlinkLeft", 386, 374), ("eyeBlinkRight", 159, 145)):
        closed = embedding.points(default_rig.neutral + default_rig.deltas[default_rig.names.index(shape)],
                                  default_rig.faces)
        assert closed[upper, 1] - closed[lower, 1] < 0.25 * (pts[upper, 1] - pts[lower, 1])
    # Each inner-lip landmark on its own lip: the closed lips touch, and a lower rim's
    # landmark on the upper lip would stay behind when the jaw opens. The lower rim
    # drops with the outer lower lip (17), the upper rim hardly moves.
    from rig._lips import LOWER_INNER, UPPER_INNER

    opened = embedding.points(default_rig.neutral + default_rig.deltas[default_rig.names.index("jawOpen")],
                              default_rig.faces)
    drop = pts[:, 1] - opened[:, 1]
    assert (drop[list(LOWER_INNER)] > 0.5 * drop[17]).all(), drop[list(LOWER_INNER)] / drop[17]
    assert (drop[list(UPPER_INNER)] < 0.35 * drop[17]).all(), drop[list(UPPER_INNER)] / drop[17]
    assert pts[152, 1] < pts[1, 1] - 0.05  # the chin below the nose
    assert embedding.contour.sum() == 36 and embedding.contour[[10, 152, 234, 454]].all()


def test_embedding_round_trips_with_the_rig(default_rig, embedded, tmp_path):
    from dataclasses import replace

    embedding, _ = embedded
    save_rig(tmp_path / "r.npz", replace(default_rig, embedding=embedding))
    back = load_rig(tmp_path / "r.npz").embedding
    np.testing.assert_array_equal(back.triangle, embedding.triangle)
    np.testing.assert_array_equal(back.bary, embedding.bary)
    np.testing.assert_array_equal(back.contour, embedding.contour)
    for name in ("view_yaw", "view_pitch", "view_offsets", "motion"):
        np.testing.assert_array_equal(getattr(back, name), getattr(embedding, name))


def test_overrides_replace_entries(default_rig, embedded, tmp_path):
    embedding, _ = embedded
    v = int(default_rig.vertices_of_part("skin")[100])
    (tmp_path / "o.json").write_text(json.dumps({"landmarks": {"1": {"vertex": v}}}))
    out = apply_overrides(embedding, default_rig, tmp_path / "o.json")
    np.testing.assert_allclose(out.points(default_rig.neutral, default_rig.faces)[1], default_rig.neutral[v])
    np.testing.assert_array_equal(out.triangle[2:], embedding.triangle[2:])
    # A point placed by hand follows its surface point: nothing measured is kept for it.
    assert not out.view_offsets[:, :, 1].any() and out.view_offsets[:, :, 2].any()
    np.testing.assert_allclose(out.motion[1], out.surface_motion(default_rig.deltas, default_rig.faces)[1])
    (tmp_path / "bad.json").write_text(json.dumps({"landmarks": {"999": {"vertex": 0}}}))
    with pytest.raises(RigFormatError, match="landmark 999 out of range"):
        apply_overrides(embedding, default_rig, tmp_path / "bad.json")


def test_a_rig_that_is_no_face_is_refused():
    from rig._shapes import icosphere

    V, F = icosphere(3)
    blob = Rig(V * 0.1, np.zeros((0, len(V), 3)), [], F)
    with pytest.raises(NoFaceError, match="found the rig's face in [01] of"):
        build_embedding(blob)


def test_the_embedding_cache_is_trusted_only_when_whole(default_rig, tmp_path):
    from pipeline._embed import cached_embedding

    first = cached_embedding(default_rig, tmp_path)
    (entry,) = tmp_path.glob("embedding-*.npz")
    again = cached_embedding(default_rig, tmp_path)  # read back, not rebuilt
    np.testing.assert_array_equal(again.view_offsets, first.view_offsets)
    assert entry.stat().st_mtime_ns == next(tmp_path.glob("embedding-*.npz")).stat().st_mtime_ns
    entry.write_bytes(entry.read_bytes()[:1000])  # an interrupted copy, say
    rebuilt = cached_embedding(default_rig, tmp_path)
    for name in ("triangle", "bary", "mask", "view_offsets", "motion"):  # two builds are the same, bit for bit
        np.testing.assert_array_equal(getattr(rebuilt, name), getattr(first, name))
    assert [p.name for p in tmp_path.iterdir()] == [entry.name]  # whole again, nothing partial beside it
    read = cached_embedding(default_rig, tmp_path)
    for name in ("triangle", "bary", "view_offsets", "motion"):
        np.testing.assert_array_equal(getattr(read, name), getattr(rebuilt, name))


def test_embed_command_writes_the_rig_with_its_tracker_model(physrig, tmp_path):
    from tests.conftest import assert_clean_failure

    out = tmp_path / "embedded.npz"
    proc = physrig("embed", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "478 of 478 landmarks" in proc.stdout and "25 directions" in proc.stdout
    embedding = load_rig(out).embedding
    assert embedding.view_offsets.shape == (5, 5, 478, 3) and embedding.motion.shape == (478, 3, 52)
    assert_clean_failure(physrig("embed", "--rig", tmp_path / "missing.npz", "-o", tmp_path / "x.npz"),
                         "rig file not found")
    assert not (tmp_path / "x.npz").exists()


def test_the_tracked_motion_is_triangulated_from_the_views_it_was_seen_in():
    """Pixel motions that a known rig-space motion makes in the frontal and four turned
    views give that motion back, depth and all (which the surface's motion, here another
    one, would not)."""
    from pipeline._embed import MOTION_VIEWS, _projection_jacobian, _triangulate
    from render import Camera

    pose = np.eye(4)
    pose[2, 3] = 0.5  # half a metre in front of the face, looking down -Z at it
    camera = Camera(np.radians(30.0), 640, 480, pose)
    rng = np.random.default_rng(1)
    points = rng.uniform(-0.06, 0.06, (50, 3))  # about a face's extent, metres
    true = rng.normal(0.0, 0.003, (50, 3))  # a few millimetres, the size of an expression
    surface = true + rng.normal(0.0, 0.003, (50, 3))  # the surface's motion: another one
    views = []
    for yaw, pitch in MOTION_VIEWS:
        pose = view_pose(-yaw, pitch)
        before = camera.project(points @ pose[:3, :3].T + pose[:3, 3])[0]
        after = camera.project((points + true) @ pose[:3, :3].T + pose[:3, 3])[0]
        views.append((_projection_jacobian(camera, pose, points), after - before))
    # The projection is linearized: its error is about the motion over the camera's
    # distance, 1-2% here; 3% of the largest motion allows for that alone.
    size = np.abs(true).max()
    assert np.abs(_triangulate(views, surface) - true).max() < 0.03 * size
    # One view: still its pixel motion, however the depth is split (1% of the largest:
    # the hold's share).
    J, moved = views[0]
    frontal = _triangulate(views[:1], surface)
    assert np.abs(np.einsum("lij,lj->li", J, frontal) - moved).max() < 0.01 * np.abs(moved).max()
