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


def test_the_least_expressive_second_is_a_whole_second():
    from rig import least_expressive

    ts = np.arange(90) / 30.0
    W = np.full((90, 3), 0.5)
    W[10:40] = 0.1  # a calm second
    W[84:] = 0.0  # calmer, but only the last 0.2 s: the end cuts its window short
    frames = least_expressive(W, ts)
    assert (frames[0], frames[-1]) == (10, 39)
    short = least_expressive(W[:12], ts[:12])  # a track shorter than a second: all of it
    assert (short[0], short[-1]) == (0, 11)
