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


def test_the_network_prior_pulls_each_weight_towards_its_score(synthetic):
    """The learned prior ν|a - s|² next to λ|a|²: a shape the landmarks cannot see
    (tongueOut, inside the mouth: its column of the fit is zero) settles exactly at
    ν s / (λ + ν) on a first frame; shapes without a score are fitted as without the prior;
    with ν = 0 the scores change nothing."""
    rig, truth, _ = synthetic
    k = rig.names.index("tongueOut")
    fitter = SubspaceFitter(rig, truth["K"])
    assert np.abs(fitter.basis[:, :, k]).max() < 1e-9
    l = truth["landmarks"][20]
    scores = np.full(fitter.n_weights, np.nan)
    scores[k] = 0.55
    alone = SubspaceFitter(rig, truth["K"]).fit(l)
    pulled = SubspaceFitter(rig, truth["K"], FitOptions(learned=0.1, l2=0.01)).fit(l, scores=scores)
    assert pulled.weights[k] == pytest.approx(0.1 * 0.55 / (0.01 + 0.1), abs=1e-9)
    others = np.arange(fitter.n_weights) != k
    np.testing.assert_allclose(pulled.weights[others], alone.weights[others], atol=1e-9)
    off = SubspaceFitter(rig, truth["K"], FitOptions(learned=0.0)).fit(l, scores=np.full(fitter.n_weights, 0.9))
    np.testing.assert_array_equal(off.weights, alone.weights)


def test_score_targets_rescale_by_the_measured_response():
    """A score measured from the performer's neutral is scaled by how far the shape's
    reading could rise (1 less its reading of the rig's neutral) over how far it does rise
    at weight 1, at most 1; a shape the network barely reads, or one not measured, keeps
    its score; NaN stays NaN."""
    from rig import LandmarkEmbedding

    L = 3
    response = np.array([[0.1, 0.02, 0.0, np.nan],   # the rig's neutral
                         [0.9, 0.04, 0.5, np.nan]])  # each shape alone at weight 1
    emb = LandmarkEmbedding(np.zeros(L, np.int64), np.full((L, 3), 1 / 3), np.ones(L, bool), score_response=response)
    got = emb.score_targets(np.array([0.5, 0.3, 0.9, 0.7]))
    assert got[0] == pytest.approx(0.5 * 0.9 / 0.8)
    assert got[1] == 0.3  # a rise of 0.02: not read, the score kept
    assert got[2] == 1.0  # 0.9 * 1 / 0.5, at most 1
    assert got[3] == 0.7  # no response measured (tongueOut): the score kept
    assert emb.score_targets(np.array([0.0, np.nan, 0.2, np.nan]))[[0, 2]] == pytest.approx([0.0, 0.4])
    assert np.isnan(emb.score_targets(np.full(4, np.nan))).all()
    with pytest.raises(ValueError, match="score response is damaged"):
        LandmarkEmbedding(np.zeros(L, np.int64), np.full((L, 3), 1 / 3), np.ones(L, bool), score_response=response[:1])


def test_score_targets_treat_both_sides_of_a_pair_alike():
    """Given each shape's other side, a Left/Right pair is rescaled or kept as one, by the
    mean of its two rises (each side by its own rise): the network reads the default
    head's left squint rising 0.32 and its right 0.18, and judged apart only the left was
    tripled. A pair one of whose sides hardly rises is kept on both."""
    from rig import LandmarkEmbedding, mirror_index

    names = ["eyeSquintLeft", "eyeSquintRight", "eyeBlinkLeft", "eyeBlinkRight", "browOuterUpLeft",
             "browOuterUpRight", "jawOpen"]
    mirror = mirror_index(names)
    assert mirror.tolist() == [1, 0, 3, 2, 5, 4, 6]
    response = np.array([[0.18, 0.06, 0.0, 0.0, 0.0, 0.0, 0.0],
                         [0.50, 0.24, 0.6, 0.4, 0.7, 0.1, 0.8]])
    L = 3
    emb = LandmarkEmbedding(np.zeros(L, np.int64), np.full((L, 3), 1 / 3), np.ones(L, bool), score_response=response)
    scores = np.full(len(names), 0.2)
    apart, paired = emb.score_targets(scores), emb.score_targets(scores, mirror)
    assert apart[0] == pytest.approx(0.2 * 0.82 / 0.32) and apart[1] == 0.2  # judged apart: one side rescaled
    assert paired[:2].tolist() == [0.2, 0.2]  # mean rise 0.25: both kept
    assert paired[2:4] == pytest.approx([0.2 / 0.6, 0.2 / 0.4])  # mean 0.5: both rescaled, each by its own
    assert paired[4:6].tolist() == [0.2, 0.2]  # the right brow rises 0.1: both kept
    assert paired[6] == pytest.approx(0.25)  # no other side: judged alone


def test_the_command_line_names_the_fits_default_pull():
    from pipeline._parser import _NETWORK_PRIOR_HELP

    assert f"default {FitOptions().learned:g})" in _NETWORK_PRIOR_HELP
