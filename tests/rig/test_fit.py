"""The subspace fit: its box-constrained solver, and weights and pose from exact landmarks."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from rig import FitOptions, Rig, SubspaceFitter, bounded_qp


@pytest.mark.parametrize("seed", range(6))
def test_bounded_qp_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    A, b = rng.normal(size=(120, 30)), rng.normal(size=120) * 3
    x = bounded_qp(A.T @ A + 1e-3 * np.eye(30), A.T @ b, np.zeros(30))
    ref = lsq_linear(np.vstack([A, np.sqrt(1e-3) * np.eye(30)]), np.r_[b, np.zeros(30)], bounds=(0, 1), tol=1e-12).x
    np.testing.assert_allclose(x, ref, atol=1e-8)
    assert ((x > 0) & (x < 1)).any() and ((x == 0) | (x == 1)).any()  # both free and bound variables


def test_bounded_qp_leaves_unbounded_variables_free():
    H = np.diag([1.0, 1.0])
    x = bounded_qp(H, np.array([-5.0, 5.0]), np.zeros(2), lo=np.array([-np.inf, 0.0]), hi=np.array([np.inf, 1.0]))
    np.testing.assert_allclose(x, [-5.0, 1.0])


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    from pipeline import ensure_embedding
    from pipeline._synth import SynthConfig, run_synth
    from pipeline import default_rig_path
    from rig import load_rig

    out = run_synth(SynthConfig(output=tmp_path_factory.mktemp("synth"), seconds=2.0, seed=1))
    full = ensure_embedding(load_rig(default_rig_path()))
    # The truth's landmarks are surface points: the surface model explains them exactly.
    return replace(full, embedding=full.embedding.surface_only()), dict(np.load(out / "truth.npz")), full


def rotation_error_deg(R, R_true):
    return float(np.degrees(np.arccos(np.clip((np.trace(R @ R_true.T) - 1) / 2, -1, 1))))


def test_exact_landmarks_with_half_pixel_noise_give_weights_and_pose(synthetic):
    from rig import observable_shapes

    rig, truth, _ = synthetic
    fitter = SubspaceFitter(rig, truth["K"])
    rng = np.random.default_rng(0)
    W, rot = [], []
    for k, l in enumerate(truth["landmarks"]):
        r = fitter.fit(l + rng.normal(0, 0.5, l.shape))
        W.append(r.weights)
        rot.append(rotation_error_deg(r.R, truth["pose_camera"][k][:3, :3]))
    err = np.abs(np.array(W) - truth["weights"])
    obs = observable_shapes(rig)
    assert err[:, obs].mean() <= 0.02
    assert max(rot) <= 0.5


def test_the_tracker_model_is_fitted_consistently(synthetic):
    """With the tracker's measured sliding and motion in the model, landmarks the model
    predicts exactly (no noise) give back the weights and the pose (a faint prior: the
    default's pull towards 0 is a bias by design)."""
    from rig import observable_shapes

    _, truth, rig = synthetic
    assert rig.embedding.view_offsets is not None and rig.embedding.motion is not None
    K = truth["K"]
    fitter = SubspaceFitter(rig, K, FitOptions(l2=1e-6, temporal=1e-6))
    W, rot = [], []
    for k, a in enumerate(truth["weights"]):
        M = truth["pose_camera"][k]
        X = fitter.model_points(a, M[:3, :3], M[:3, 3]) @ M[:3, :3].T + M[:3, 3]
        r = fitter.fit(X[:, :2] / X[:, 2:] * K[0, 0] + K[:2, 2])
        W.append(r.weights)
        rot.append(rotation_error_deg(r.R, M[:3, :3]))
    err = np.abs(np.array(W) - truth["weights"])
    assert err[:, observable_shapes(rig)].mean() <= 0.01
    assert max(rot) <= 0.2


def test_fit_needs_an_embedding_and_enough_landmarks(synthetic):
    rig, truth, _ = synthetic
    bare = Rig(rig.neutral, rig.deltas, rig.names, rig.faces, rig.face_part, rig.part_names)
    with pytest.raises(ValueError, match="no landmark embedding.*physrig embed"):
        SubspaceFitter(bare, truth["K"])
    l = np.full((478, 2), np.nan)
    l[:4] = 100.0
    with pytest.raises(ValueError, match="only 4 usable landmarks"):
        SubspaceFitter(rig, truth["K"]).fit(l)


def test_options_are_honoured(synthetic):
    rig, truth, _ = synthetic
    strong = SubspaceFitter(rig, truth["K"], FitOptions(l2=10.0)).fit(truth["landmarks"][20])
    weak = SubspaceFitter(rig, truth["K"], FitOptions(l2=1e-4)).fit(truth["landmarks"][20])
    assert strong.weights.sum() < 0.5 * weak.weights.sum()  # a strong prior holds the weights down


def test_pose_only_fits_the_pose_and_holds_the_weights(synthetic):
    """The actor calibration's fit: on exact landmarks of the tracker model's neutral, seen
    from the performance's head poses, each frame from a cold start (EPnP), the pose is
    found (exact data: well under a tenth of a degree, under a millimetre) and the weights
    stay exactly 0."""
    _, truth, rig = synthetic
    K = truth["K"]
    fitter = SubspaceFitter(rig, K, FitOptions(pose_only=True, first_iterations=10))
    zero = np.zeros(fitter.n_weights)
    for k in range(0, len(truth["weights"]), 5):
        M = truth["pose_camera"][k]
        X = fitter.model_points(zero, M[:3, :3], M[:3, 3]) @ M[:3, :3].T + M[:3, 3]
        fitter.reset()
        r = fitter.fit(X[:, :2] / X[:, 2:] * K[0, 0] + K[:2, 2])
        assert np.array_equal(r.weights, zero)
        assert rotation_error_deg(r.R, M[:3, :3]) <= 0.05
        assert np.linalg.norm(r.t - M[:3, 3]) <= 1e-3
        assert r.residual <= 0.05
