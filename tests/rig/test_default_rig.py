"""The default head rig built from MakeHuman's base mesh and the ARKit face units."""

import numpy as np
import pytest

from rig import boundary_loops

# Apple's ARFaceAnchor.BlendShapeLocation names (developer documentation), written out
# here independently of the project's data file.
ARKIT_52 = {
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight",
    "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight",
    "eyeWideLeft", "eyeWideRight",
    "jawForward", "jawLeft", "jawOpen", "jawRight",
    "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight", "mouthFunnel",
    "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight", "mouthPucker",
    "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft",
    "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
}


def test_rig_has_the_52_arkit_names(default_rig):
    assert len(default_rig.names) == 52
    assert set(default_rig.names) == ARKIT_52


def test_every_shape_moves_something(default_rig):
    # No dead channel: each shape moves some vertex by at least 1 mm.
    largest = np.linalg.norm(default_rig.deltas, axis=2).max(axis=1)
    dead = [n for n, m in zip(default_rig.names, largest) if m < 1e-3]
    assert not dead


def test_head_is_in_metres_up_y_facing_z(default_rig):
    skin = default_rig.neutral[default_rig.vertices_of_part("skin")]
    extent = skin.max(axis=0) - skin.min(axis=0)
    # An adult head with some neck: 15-20 cm wide, 20-35 cm tall, 18-25 cm deep.
    assert 0.15 < extent[0] < 0.20 and 0.20 < extent[1] < 0.35 and 0.18 < extent[2] < 0.25
    nose = skin[np.argmax(skin[:, 2])]
    assert abs(nose[0]) < 2e-3  # the front-most point lies on the midline ...
    eyes = default_rig.neutral[default_rig.vertices_of_part("eye_left")].mean(axis=0)
    assert eyes[1] > nose[1]  # ... below the eyes: the face looks to +Z with +Y up
    assert eyes[0] > 0  # the character's left is +X


def test_head_cut_is_one_surface_with_one_hole(default_rig):
    faces = default_rig.faces[default_rig.face_part == default_rig.part_names.index("skin")]
    assert 4000 <= len(np.unique(faces)) <= 4600
    loops = boundary_loops(faces)
    assert len(loops) == 1  # the neck
    neck = default_rig.neutral[loops[0]]
    assert neck[:, 1].max() < default_rig.neutral[:, 1].min() + 0.05


def test_jaw_open_moves_chin_3_to_5_cm_and_not_the_skull(default_rig):
    skin = default_rig.vertices_of_part("skin")
    V = default_rig.neutral
    d = default_rig.deltas[default_rig.index("jawOpen")]
    # The chin: the lowest midline skin vertex of the face's front (within 3 cm of the
    # nose tip's depth, which leaves out the underside of the jaw and the neck).
    front = skin[(np.abs(V[skin, 0]) < 0.003) & (V[skin, 2] > V[skin, 2].max() - 0.03)]
    chin = front[np.argmin(V[front, 1])]
    assert 0.03 <= np.linalg.norm(d[chin]) <= 0.05
    assert d[chin, 1] < 0  # downwards
    top = skin[V[skin, 1] > V[skin, 1].max() - 0.03]
    assert np.abs(d[top]).max() < 1e-4


def test_smile_left_lifts_the_left_mouth_corner(default_rig):
    V = default_rig.neutral
    d = default_rig.deltas[default_rig.index("mouthSmileLeft")]
    moved = np.linalg.norm(d, axis=1)
    corner = np.argmax(moved)
    assert V[corner, 0] > 0.01 and d[corner, 1] > 0
    assert moved[V[:, 0] < -0.01].max() < 0.25 * moved.max()


@pytest.mark.parametrize("name, axis, sign", [("eyeLookUpLeft", 1, +1), ("eyeLookDownRight", 1, -1),
                                             ("eyeLookInRight", 0, +1), ("eyeLookOutLeft", 0, +1)])
def test_eye_look_turns_the_front_of_the_eyeball(default_rig, name, axis, sign):
    # In looks toward the nose (+X for the right eye at -X); out away from it.
    part = "eye_left" if name.endswith("Left") else "eye_right"
    ids = default_rig.vertices_of_part(part)
    P0 = default_rig.neutral[ids]
    front = ids[np.argmax(P0[:, 2])]  # the pupil's centre
    d = default_rig.deltas[default_rig.index(name)][front]
    assert sign * d[axis] > 1e-3


def test_no_shape_stops_dead_beside_a_still_vertex(default_rig):
    """Each shape's motion fades into the skin it leaves still: no edge joins a vertex at
    rest to one moving more than 1 mm (the face units alone have 3.1 mm at the brow raise's
    edge, a ridge across the forehead)."""
    r = default_rig
    F = r.faces[r.face_part == r.part_names.index("skin")]
    e = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    n = np.linalg.norm(r.deltas, axis=2)
    still = n == 0
    step = np.where(still[:, e[:, 0]] ^ still[:, e[:, 1]], np.maximum(n[:, e[:, 0]], n[:, e[:, 1]]), 0.0).max(axis=1)
    assert step.max() <= 1e-3, f"{r.names[int(step.argmax())]}: {1000 * step.max():.2f} mm"


def test_tuned_shapes_open_the_eyes_and_keep_the_blinks_closing_where_they_did():
    """The default head's tuning, on made-up shapes: the neutral gains half of each
    eyeWide, each eyeBlink ends where the face units' blink ended, the gains scale their
    shapes, and nothing else changes."""
    from rig._makehuman import EYE_TURN_GAINS, OPEN_EYES, SHAPE_GAINS, tune_shapes
    from rig._rig import arkit_names

    names = arkit_names()
    rng = np.random.default_rng(0)
    V, D = rng.normal(size=(40, 3)), rng.normal(size=(len(names), 40, 3))
    V2, D2 = tune_shapes(V, D, names)
    i = names.index
    np.testing.assert_allclose(V2, V + OPEN_EYES * (D[i("eyeWideLeft")] + D[i("eyeWideRight")]))
    for side in ("Left", "Right"):
        other = D[i("eyeWideRight" if side == "Left" else "eyeWideLeft")]
        # Closed from the new neutral = closed from the old one (the other eye's opening aside).
        np.testing.assert_allclose(V2 + D2[i(f"eyeBlink{side}")], V + D[i(f"eyeBlink{side}")] + OPEN_EYES * other)
    for name, gain in {**SHAPE_GAINS, **EYE_TURN_GAINS}.items():  # no eyeballs given: the turns scale too
        np.testing.assert_allclose(D2[i(name)], gain * D[i(name)])
    untouched = [k for k, n in enumerate(names)
                 if n not in SHAPE_GAINS and n not in EYE_TURN_GAINS and not n.startswith("eyeBlink")]
    np.testing.assert_array_equal(D2[untouched], D[untouched])


def test_looking_up_lifts_the_upper_lids_further_than_the_lower_ones(default_rig):
    """In an upward gaze the upper lid follows the eye and the lower lid rises little
    (a lower lid lifted over the iris reads as a squint): on the default head, each side's
    eyeLookUp lifts the skin above its eyeball's centre (the upper lid, at least 2 mm)
    further than the skin below it: less than three quarters as far (the face units lift
    the lower lid twice as far)."""
    r = default_rig
    skin = r.vertices_of_part("skin")
    for side, part in (("Left", "eye_left"), ("Right", "eye_right")):
        k = r.names.index(f"eyeLookUp{side}")
        eye = r.vertices_of_part(part)
        centre = r.neutral[eye].mean(axis=0)
        rise = r.deltas[k, skin, 1]
        near = np.abs(r.neutral[skin, 0] - centre[0]) < 0.02  # within 2 cm of the eye's middle, across
        lower = rise[near & (r.neutral[skin, 1] < centre[1] - 0.002)].max()
        upper = rise[near & (r.neutral[skin, 1] > centre[1] + 0.002)].max()
        assert upper >= 0.002, f"{side}: the upper lid rises {1000 * upper:.1f} mm"
        assert lower < 0.75 * upper, f"{side}: lower lid {1000 * lower:.1f} mm, upper {1000 * upper:.1f} mm"


def test_still_lower_lids_scales_only_the_look_up_below_each_eye():
    """On made-up shapes: below the split, each side's eyeLookUp keeps the given share of
    its motion, above it all of it, between a share from one to the other rising with the
    height; the eyeballs and every other shape are unchanged."""
    from rig._makehuman import still_lower_lids
    from rig._rig import arkit_names

    names = arkit_names()
    rng = np.random.default_rng(2)
    skin = rng.uniform(-0.01, 0.01, size=(300, 3))
    balls = [np.array([0.03, 0.0, 0.0]) + 0.001 * rng.normal(size=(20, 3)),
             np.array([-0.03, 0.0, 0.0]) + 0.001 * rng.normal(size=(20, 3))]
    V = np.vstack([skin, *balls])
    eyes = [np.arange(300, 320), np.arange(320, 340)]
    D = rng.normal(size=(len(names), len(V), 3))
    for side, eye, other in (("Left", eyes[0], eyes[1]), ("Right", eyes[1], eyes[0])):
        D[names.index(f"eyeLookUp{side}"), other] = 0.0  # each side's shape turns its own eyeball only
    D2 = still_lower_lids(V, D, names, eyes, share=0.3, split=0.002)
    for side, eye in (("Left", eyes[0]), ("Right", eyes[1])):
        k = names.index(f"eyeLookUp{side}")
        y = skin[:, 1] - V[eye, 1].mean()
        np.testing.assert_allclose(D2[k, :300][y <= -0.002], 0.3 * D[k, :300][y <= -0.002])
        np.testing.assert_array_equal(D2[k, :300][y >= 0.002], D[k, :300][y >= 0.002])
        between = np.abs(y) < 0.002
        scale = D2[k, :300][between, 0] / D[k, :300][between, 0]
        order = np.argsort(y[between])
        assert between.sum() > 50 and np.all(np.diff(scale[order]) >= -1e-12) and np.all((scale > 0.3) & (scale < 1))
        np.testing.assert_array_equal(D2[k, 300:], D[k, 300:])
    untouched = [k for k, n in enumerate(names) if not n.startswith("eyeLookUp")]
    np.testing.assert_array_equal(D2[untouched], D[untouched])


def test_the_upper_lip_raise_leaves_the_corners_that_the_smile_moves_most():
    """On made-up shapes: each side's mouthUpperUp keeps its motion where that side's smile
    moves the skin less than the fade's first fraction of its largest motion, has none past
    the second, is scaled between (never turned or grown), and no other shape changes."""
    from rig._makehuman import CORNER_FADE, still_corners
    from rig._rig import arkit_names

    names = arkit_names()
    rng = np.random.default_rng(1)
    D = rng.normal(size=(len(names), 200, 3))
    D2 = still_corners(D, names)
    i = names.index
    lo, hi = CORNER_FADE
    for side in ("Left", "Right"):
        pull = np.linalg.norm(D[i(f"mouthSmile{side}")], axis=1)
        pull /= pull.max()
        before, after = D[i(f"mouthUpperUp{side}")], D2[i(f"mouthUpperUp{side}")]
        np.testing.assert_array_equal(after[pull <= lo], before[pull <= lo])
        assert np.abs(after[pull >= hi]).max() == 0.0
        between = (pull > lo) & (pull < hi)
        assert between.sum() > 20
        scale = np.linalg.norm(after[between], axis=1) / np.linalg.norm(before[between], axis=1)
        assert np.all((scale > 0) & (scale < 1))
        np.testing.assert_allclose(after[between], scale[:, None] * before[between])
    untouched = [k for k, n in enumerate(names) if not n.startswith("mouthUpperUp")]
    np.testing.assert_array_equal(D2[untouched], D[untouched])


@pytest.mark.parametrize("degrees", [10.0, 15.0])
def test_an_eye_turn_gain_turns_the_eyeball_further_about_its_pivot_without_swelling_it(degrees):
    """On a made-up eyeball (a sphere of radius 12 mm) that a shape turns by ``degrees``
    about a pivot 3 mm behind its centre, as the face units do: the tuned shape turns it by
    the gain times that angle, rigidly (the sphere's radius kept within 1 µm) and about the
    same pivot (its centre lands where that turn takes it, within 1 µm), while the shape's
    skin motion scales by the gain."""
    from rig._makehuman import EYE_TURN_GAINS, tune_shapes
    from rig._rig import arkit_names

    def turn_y(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])  # as eyeLookIn/Out

    names = arkit_names()
    rng = np.random.default_rng(1)
    u = rng.normal(size=(100, 3))
    u = np.vstack([u, -u])  # pairs about the centre, which is then the vertices' mean as on a meshed eyeball
    centre = np.array([0.03, 0.02, 0.05])
    pivot = centre - [0.0, 0.0, 0.003]
    ball = centre + 0.012 * u / np.linalg.norm(u, axis=1, keepdims=True)
    skin = rng.normal(size=(30, 3)) * 0.05
    V = np.vstack([skin, ball])
    eye = np.arange(len(skin), len(V))
    D = np.zeros((len(names), len(V), 3))
    k = names.index("eyeLookInLeft")
    D[k, eye] = (ball - pivot) @ turn_y(np.radians(degrees)).T + pivot - ball
    D[k, :len(skin)] = rng.normal(size=(len(skin), 3)) * 1e-3
    _, D2 = tune_shapes(V, D, names, [eye])
    gain = EYE_TURN_GAINS["eyeLookInLeft"]
    moved = V[eye] + D2[k, eye]
    expected_centre = (centre - pivot) @ turn_y(np.radians(gain * degrees)).T + pivot
    np.testing.assert_allclose(moved.mean(axis=0), expected_centre, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(moved - moved.mean(axis=0), axis=1), 0.012, atol=1e-6)
    np.testing.assert_allclose(moved, (ball - pivot) @ turn_y(np.radians(gain * degrees)).T + pivot, atol=1e-6)
    np.testing.assert_allclose(D2[k, :len(skin)], gain * D[k, :len(skin)])
