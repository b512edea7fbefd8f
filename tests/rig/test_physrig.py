"""The physical-rigging energy: its two limits, and its minimizer."""

import json

import numpy as np
import pytest

from physrig import RigFormatError
from rig import PhysicalRigging, beta_map


@pytest.fixture(scope="module")
def simulated(default_rig):
    """A surface off the subspace: a blendshape pose plus a smooth bulge no shape makes."""
    rig = default_rig
    w = np.zeros(len(rig.names))
    w[rig.index("jawOpen")], w[rig.index("mouthSmileLeft")] = 0.6, 0.3
    V = rig.evaluate(w)
    bump = 0.004 * np.exp(-np.sum((rig.neutral - [0.05, -0.03, 0.06]) ** 2, axis=1) / (2 * 0.02 ** 2))
    return w, V + bump[:, None] * [0.0, 0.0, 1.0]


def _distance_from_subspace(rig, M):
    B = rig.deltas.reshape(len(rig.names), -1).T
    x = (M - rig.neutral).reshape(-1)
    coef, *_ = np.linalg.lstsq(B, x, rcond=None)
    return float(np.linalg.norm(B @ coef - x, np.inf))


def test_beta_zero_keeps_the_output_in_the_subspace(default_rig, simulated):
    _, M_spring = simulated
    M, a = PhysicalRigging(default_rig, 0.0).combine(M_spring)
    assert _distance_from_subspace(default_rig, M) <= 1e-9
    assert _distance_from_subspace(default_rig, M_spring) > 1e-3  # the input was not
    assert (a >= 0).all() and (a <= 1).all()


def test_large_beta_is_the_simulation(default_rig, simulated):
    _, M_spring = simulated
    M, _ = PhysicalRigging(default_rig, 1e7).combine(M_spring)
    assert np.abs(M - M_spring).max() <= 1e-8


def test_the_projection_recovers_the_weights_and_minimizes_the_energy(default_rig, simulated):
    """On a surface in the subspace, a* is its weights; off it, M is the energy's minimizer:
    moving M or a any way raises E."""
    rig = default_rig
    w, M_spring = simulated
    a = PhysicalRigging(rig, 1.0).project(rig.evaluate(w))
    np.testing.assert_allclose(a, w, atol=1e-6)
    beta = 2.5
    M, a = PhysicalRigging(rig, beta).combine(M_spring)

    def energy(M, a):
        return np.sum((M - rig.evaluate(a)) ** 2) + beta * np.sum((M - M_spring) ** 2)

    E = energy(M, a)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert energy(M + rng.normal(0, 1e-4, M.shape), a) > E
        da = np.clip(a + rng.normal(0, 1e-2, a.shape), 0, 1)
        assert energy((rig.evaluate(da) + beta * M_spring) / (1 + beta), da) >= E - 1e-15


def test_per_vertex_beta_from_regions(default_rig, simulated, tmp_path):
    rig = default_rig
    _, M_spring = simulated
    spec = tmp_path / "beta.json"
    spec.write_text(json.dumps({"default": 0.0, "regions": [{"centre": [0.05, -0.03, 0.06], "radius": 0.03, "beta": 1e7}]}))
    beta = beta_map(rig, spec)
    inside = np.linalg.norm(rig.neutral - [0.05, -0.03, 0.06], axis=1) <= 0.03
    assert (beta[inside] == 1e7).all() and (beta[~inside] == 0).all()
    M, a = PhysicalRigging(rig, beta).combine(M_spring)
    assert np.abs(M[inside] - M_spring[inside]).max() <= 1e-8  # the cheek follows the simulation
    np.testing.assert_allclose(M[~inside], rig.evaluate(a)[~inside], atol=1e-12)  # the rest, the subspace


@pytest.mark.parametrize("spec, message", [
    ({"default": -1.0}, ">= 0"),
    ({"regions": [{"part": "hair", "beta": 1}]}, "names part 'hair'"),
])
def test_bad_beta_maps(default_rig, tmp_path, spec, message):
    path = tmp_path / "beta.json"
    path.write_text(json.dumps(spec))
    with pytest.raises(RigFormatError, match=message):
        beta_map(default_rig, path)
    with pytest.raises(RigFormatError, match="4817 vertices"):
        beta_map(default_rig, np.ones(3))
