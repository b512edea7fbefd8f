"""Actor calibration: a performer whose neutral face is not the rig's."""

from dataclasses import replace

import numpy as np

from rig import calibrate, observable_shapes
from pipeline._synth import camera_from_world, head_motion
from render import RenderOptions, frame_camera
from rig import SubspaceFitter


def test_calibration_removes_the_identity_difference(default_rig):
    from pipeline import ensure_embedding

    # The surface model (landmarks on the surface): exact landmarks for it are known.
    full = ensure_embedding(default_rig)
    rig = replace(full, embedding=full.embedding.surface_only())
    V = rig.neutral.copy()
    # A smooth identity change: the lower face up to 8% wider, the nose 5 mm longer.
    low = np.clip((-V[:, 1] - 0.02) / 0.08, 0, 1)
    V[:, 0] *= 1 + 0.08 * low
    nose = np.exp(-(V[:, 0] ** 2 + (V[:, 1] + 0.02) ** 2) / (2 * 0.015 ** 2)) * (V[:, 2] > 0.07)
    V[:, 2] += 0.005 * nose
    V[:, 1] -= 0.004 * nose
    actor = replace(rig, neutral=V)
    # The actor holds a neutral face while the head moves; exact landmarks plus 0.5 px noise.
    rng = np.random.default_rng(0)
    T = 60
    poses = head_motion(T, 30.0, rng, 20.0, 10.0, 0.01)
    camera = frame_camera(rig.neutral, RenderOptions())
    C, K = camera_from_world(camera), camera.intrinsics()
    P = actor.embedding.points(actor.neutral, actor.faces)
    L = []
    for pose in poses:
        M = C @ pose
        X = P @ M[:3, :3].T + M[:3, 3]
        L.append(X[:, :2] / X[:, 2:] * K[0, 0] + K[:2, 2] + rng.normal(0, 0.5, (len(P), 2)))
    L = np.asarray(L)
    obs = observable_shapes(rig)

    def weights(offsets):
        fitter = SubspaceFitter(rig, K, offsets=offsets)
        return np.array([fitter.fit(l).weights for l in L[30:]])[:, obs]  # frames the calibration did not see

    raw = weights(None)
    calibrated = weights(calibrate(rig, K, L, np.arange(30)))
    assert calibrated.mean() <= 0.05
    assert raw.mean() > 2 * calibrated.mean()


def test_the_least_expressive_second_is_gathered_from_the_calmest_frames():
    """A second's worth of frames (30 at 30 fps), the calmest wherever they fall: two calm
    moments, a third and two thirds of a second long, make it together; a frame with no
    face is never taken; a track shorter than a second gives all of it."""
    from rig import least_expressive

    ts = np.arange(90) / 30.0
    W = np.full((90, 3), 0.5)
    W[5:15] = 0.1
    W[50:70] = 0.05
    W[40] = np.nan  # no face
    frames = least_expressive(W, ts)
    assert frames.tolist() == list(range(5, 15)) + list(range(50, 70))
    W[6] = np.nan  # one calm frame lost: the next calmest (all 0.5, the earliest) fills in
    assert least_expressive(W, ts).tolist() == [0] + [5] + list(range(7, 15)) + list(range(50, 70))
    short = least_expressive(W[:12], ts[:12])
    assert short.tolist() == list(range(12))


def test_the_networks_reading_of_an_expression_keeps_its_frames_out_of_the_calibration():
    """The uncalibrated fit can read a performer's held expression as little weight (their
    own face differs from the rig's anyway); the blendshape network's scores, given, count
    too: of the frames the weights find calmest, those the network reads as a raised brow
    are passed over for the next calmest."""
    from rig import least_expressive

    ts = np.arange(90) / 30.0
    W = np.full((90, 3), 0.5)
    W[0:40] = 0.1  # 40 calm frames by the fit's weights, more than the second's 30
    S = np.zeros((90, 2))
    S[10:20, 1] = 0.9  # ... ten of which hold a brow raise the network reads
    S[25, :] = np.nan  # a frame the network did not score: its weights alone count
    assert least_expressive(W, ts).tolist() == list(range(30))
    assert least_expressive(W, ts, scores=S).tolist() == list(range(10)) + list(range(20, 40))
