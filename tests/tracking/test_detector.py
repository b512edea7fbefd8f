"""BlazeFace decoding and the landmark model, on a real photo."""

import numpy as np
import pytest

from tests.footage import FACE, place
from tracking import FaceDetector, LandmarkModel, ssd_anchors, weighted_nms


@pytest.fixture(scope="module")
def models():
    from pipeline import ensure_assets

    d = ensure_assets()["face_landmarker"]
    return FaceDetector(d / "face_detector.onnx"), LandmarkModel(d / "face_landmarks_detector.onnx")


def test_anchor_layout():
    a = ssd_anchors()
    assert a.shape == (896, 2)
    # 16x16 cells x 2 anchors (stride 8), then 8x8 cells x 6 (three stride-16 layers).
    np.testing.assert_allclose(a[0], [0.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(a[1], a[0])
    np.testing.assert_allclose(a[2], [1.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(a[512], [0.5 / 8, 0.5 / 8])
    np.testing.assert_allclose(a[512:518], np.tile([0.5 / 8, 0.5 / 8], (6, 1)))
    np.testing.assert_allclose(a[-1], [7.5 / 8, 7.5 / 8])


def test_weighted_nms_averages_overlaps_by_score():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 10, 10], [50, 50, 10, 10]], dtype=float)
    kps = np.zeros((3, 6, 2))
    kps[1] += 3.0
    out = weighted_nms(np.array([0.9, 0.6, 0.8]), boxes, kps, threshold=0.3)
    assert [round(s, 6) for s, _, _ in out] == [0.9, 0.8]
    np.testing.assert_allclose(out[0][1], [0.6 / 1.5, 0, 10, 10])  # (0.9*0 + 0.6*1) / 1.5
    np.testing.assert_allclose(out[0][2], np.full((6, 2), 0.6 * 3 / 1.5))
    np.testing.assert_allclose(out[1][1], boxes[2])


def test_detector_finds_the_face_and_nothing_in_a_blank_frame(models, astronaut):
    det, _ = models
    faces = det.detect(astronaut)
    assert len(faces) == 1
    f = faces[0]
    assert f.score > 0.9
    x, y, w, h = f.box
    assert x < FACE[0] < x + w and y < FACE[1] < y + h and 60 < w < 140
    assert f.keypoints[0, 0] < f.keypoints[1, 0]  # the subject's right eye is on the image's left
    assert det.detect(np.full((480, 640, 3), 90, np.uint8)) == []


@pytest.mark.parametrize("angle, scale, mirror", [(0, 1.0, False), (30, 1.0, False), (-30, 1.0, False),
                                                  (0, 0.7, False), (0, 1.5, False), (15, 1.2, True)])
def test_landmarks_follow_the_face_under_rotation_scale_and_mirroring(models, astronaut, angle, scale, mirror):
    """Equivariance: landmarks found in a transformed frame equal the transformed landmarks
    of the upright photo, to a few pixels (the model is not exactly equivariant)."""
    det, lm = models
    base_frame, M0 = place(astronaut)
    base = lm.run(base_frame, det.detect(base_frame)[0].roi())
    base = lm.run(base_frame, base.next_roi())  # refined once from its own landmarks, as when tracking
    frame, M = place(astronaut, angle=angle, scale=scale, mirror=mirror)
    faces = det.detect(frame)
    assert len(faces) == 1
    res = lm.run(frame, faces[0].roi())
    res = lm.run(frame, res.next_roi())
    assert res.presence > 0.9
    # Where the upright frame's landmarks land in this frame.
    to_photo = np.linalg.inv(np.vstack([M0, [0, 0, 1]]))
    photo = base.points @ to_photo[:2, :2].T + to_photo[:2, 2]
    if mirror:
        photo[:, 0] = astronaut.shape[1] - 1 - photo[:, 0]
    expected = photo @ M[:, :2].T + M[:, 2]
    if mirror:
        # Mirroring swaps the subject's sides, so compare as point sets: nearest counterpart.
        err = np.min(np.linalg.norm(res.points[:, None] - expected[None], axis=2), axis=1)
    else:
        err = np.linalg.norm(res.points - expected, axis=1)
    face_size = res.roi.w / 1.5
    assert np.mean(err) < 0.02 * face_size and np.max(err) < 0.08 * face_size
