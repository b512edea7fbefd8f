"""The default head's shape corrections (rig/_corrections.py): the field's form, and that the
corrected shapes read as what they are named."""

import numpy as np
import pytest

from rig._corrections import correct_shapes, correction_field, shape_corrections, uncorrected_deltas
from rig._falloff import edge_graph


def two_strips(h=0.002, columns=41, gap=0.001):
    """Two flat strips of triangles along x, one row of quads each, ``gap`` apart in y and
    joined nowhere: the upper and lower lip, close in space and far along the skin."""
    x = np.arange(columns) * h
    rows = [np.c_[x, np.full(columns, y), np.zeros(columns)] for y in (0.0, h, h + gap, 2 * h + gap)]
    V = np.concatenate(rows)
    F = []
    for s in (0, 2):  # strip s: rows s and s + 1
        a, b = s * columns, (s + 1) * columns
        for i in range(columns - 1):
            F += [[a + i, a + i + 1, b + i], [a + i + 1, b + i + 1, b + i]]
    return V, np.array(F)


def test_the_field_is_a_gaussian_in_the_distance_along_the_skin():
    V, F = two_strips()
    sigma, centre = 0.006, 20  # the middle of the first row
    entry = {"vertices": [centre], "offsets_mm": [[1.5, -0.5]], "sigma_m": sigma}
    field = correction_field(edge_graph(V, F), len(V), entry)
    row = np.arange(41)
    g = np.abs(row - centre) * 0.002  # along the row the path is the row itself
    expected = np.exp(-g ** 2 / (2 * sigma ** 2))
    expected[g > 4 * sigma] = 0.0
    np.testing.assert_allclose(field[row, 0], 1.5e-3 * expected, atol=1e-12)
    np.testing.assert_allclose(field[row, 1], -0.5e-3 * expected, atol=1e-12)
    assert np.all(field[:, 2] == 0)  # in the image plane only
    # The other strip is 1 mm away in space but not joined: nothing reaches it.
    assert np.all(field[82:] == 0)


def test_correcting_and_uncorrecting_give_the_shapes_back():
    V, F = two_strips()
    rng = np.random.default_rng(0)
    deltas = rng.normal(size=(2, len(V), 3)) * 1e-3
    table = {"b": {"vertices": [5, 60], "offsets_mm": [[1.0, 2.0], [-1.0, 0.5]], "sigma_m": 0.004}}
    corrected = correct_shapes(V, F, deltas, ["a", "b"], table)
    np.testing.assert_array_equal(corrected[0], deltas[0])
    assert np.abs(corrected[1] - deltas[1]).max() > 1e-3
    np.testing.assert_allclose(correct_shapes(V, F, corrected, ["a", "b"], table, sign=-1.0), deltas, atol=1e-15)


def test_corrections_turn_no_triangle_over(default_rig):
    # A correction moves the skin further than its face unit alone: it may not fold it.
    from rig._unfold import turned_over

    r = default_rig
    plain = uncorrected_deltas(r)
    for name in shape_corrections():
        k = r.index(name)
        assert turned_over(r.neutral, r.faces, r.deltas[k]).sum() <= turned_over(r.neutral, r.faces, plain[k]).sum(), name


@pytest.fixture(scope="module")
def embedded(default_rig):
    from pipeline import ensure_embedding

    return ensure_embedding(default_rig)


def read_shapes(rig, shapes):
    """MediaPipe's blendshape network (physrig's copy) on physrig's tracker's landmarks of
    the head rendered as animate renders it, each given shape (n, 3) in turn."""
    from pathlib import Path

    from physrig.paths import face_model_dir
    from pipeline._look import render_options
    from render import FaceRenderer
    from rig import face_paint
    from tracking import BlendshapeModel, FaceTracker, FaceTrackerOptions, scores_for

    net = BlendshapeModel(Path(face_model_dir()) / "face_blendshapes.onnx")
    scores = []
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, list(rig.part_names), render_options(640, 480),
                      depth=False, paint=face_paint(rig)) as renderer:
        for V in shapes:
            image = renderer.render(V).color
            with FaceTracker(FaceTrackerOptions(smoothing=None)) as tracker:
                for i in range(3):  # the first crop from the detector, the next from the landmarks
                    result = tracker.detect_for_video(image, 40.0 * i)
            scores.append(scores_for(rig.names, net.run(result.landmarks)))
    return np.array(scores)


@pytest.mark.slow
def test_corrected_shapes_read_as_what_they_are_named(embedded):
    # Each corrected shape alone at weight 1 is read as itself: at least 0.3 (the network
    # reads performers' full expressions at 0.5-0.9), and at least 0.15 more than the face
    # unit without its correction (which reads 0.04-0.44).
    table = shape_corrections()
    assert len(table) >= 4
    r = embedded
    plain = uncorrected_deltas(r)
    names = sorted(table)
    k = [r.index(n) for n in names]
    read = read_shapes(r, [r.neutral + r.deltas[i] for i in k] + [r.neutral + plain[i] for i in k])
    corrected, before = read[:len(k)], read[len(k):]
    for j, (name, i) in enumerate(zip(names, k)):
        assert corrected[j, i] >= 0.3, f"{name} reads {corrected[j, i]:.2f}"
        assert corrected[j, i] >= before[j, i] + 0.15, f"{name}: {before[j, i]:.2f} -> {corrected[j, i]:.2f}"


@pytest.mark.slow
def test_the_upper_lip_raise_reads_as_itself_and_not_as_a_smile(embedded):
    # Both sides' mouthUpperUp at weight 1: the network reads the raise (at least 0.6; the
    # face unit read 0.68-0.77), and the mouth's corners, which the raise leaves still
    # (rig._makehuman.still_corners), no smile (at most 0.15; lifting them with the lip read
    # 0.36-0.39).
    r = embedded
    both = r.neutral + r.deltas[r.index("mouthUpperUpLeft")] + r.deltas[r.index("mouthUpperUpRight")]
    s = read_shapes(r, [both])[0]
    for side in ("Left", "Right"):
        assert s[r.index(f"mouthUpperUp{side}")] >= 0.6, f"mouthUpperUp{side} reads {s[r.index(f'mouthUpperUp{side}')]:.2f}"
        assert s[r.index(f"mouthSmile{side}")] <= 0.15, f"mouthSmile{side} reads {s[r.index(f'mouthSmile{side}')]:.2f}"
