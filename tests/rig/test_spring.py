"""The spring mesh and its implicit integrator, against analytic mechanics."""

import warnings

import numpy as np
import pytest

from physrig import SimulationError
from rig._secondary import SecondaryMotion
from rig._integrator import SpringIntegrator
from rig._spring import SpringModel, SpringState, build_spring_model
from rig._tetra import fill_closed
from tests.rig.test_tetra import sphere


def chain(n_masses, mass, k, c, length, boundary=(), gravity=(0.0, 0.0, 0.0)):
    """Point masses in a vertical line joined by springs, node 0 on top."""
    X = np.zeros((n_masses, 3))
    X[:, 1] = -length * np.arange(n_masses)
    springs = np.stack([np.arange(n_masses - 1), np.arange(1, n_masses)], axis=1)
    b = np.zeros(n_masses, dtype=bool)
    b[list(boundary)] = True
    return SpringModel(X, springs, np.full(n_masses - 1, length), np.full(n_masses, mass), k, c, b, np.asarray(gravity))


def simulate_pair(k, c, h, steps, m=0.5, stretch=0.01, iterations=10, scheme="bdf2"):
    """Extension over time of two free masses on a spring, released stretched."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = chain(2, m, k, c, 0.1)
    state = SpringState(model.X.copy(), np.zeros((2, 3)))
    state.x[1, 1] -= stretch
    sim = SpringIntegrator(model, iterations=iterations, scheme=scheme)
    ext = []
    for _ in range(steps):
        sim.step(state, state, h)
        ext.append(np.linalg.norm(state.x[1] - state.x[0]) - 0.1)
    return np.array(ext), model, state


def crossings(signal, h):
    s = np.sign(signal)
    idx = np.flatnonzero(s[1:] != s[:-1])
    # Linear interpolation of the zero crossing inside the step.
    return (idx + signal[idx] / (signal[idx] - signal[idx + 1])) * h


@pytest.mark.parametrize("scheme", ["bdf2", "euler"])
def test_two_masses_oscillate_at_sqrt_k_over_mu(scheme):
    k, m = 20.0, 0.5
    omega = np.sqrt(k / (m / 2))  # reduced mass m1 m2 / (m1 + m2)
    h = 2 * np.pi / omega / 400
    ext, _, _ = simulate_pair(k, 0.0, h, 4 * 400, scheme=scheme)
    period = 2 * np.mean(np.diff(crossings(ext, h)))
    assert abs(period * omega / (2 * np.pi) - 1) < 0.02


def decay_rate(ext, h):
    """Exponential decay rate of an oscillation's peaks, 1/s (least squares on log |peaks|)."""
    t = (np.arange(len(ext)) + 1) * h
    a = np.abs(ext)
    tops = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:])) + 1
    return -np.polyfit(t[tops], np.log(a[tops]), 1)[0]


@pytest.mark.parametrize("scheme", ["bdf2", "euler"])
def test_damping_decays_monotonically_at_the_rate_c_sets(scheme):
    k, m, c = 20.0, 0.5, 0.05
    omega = np.sqrt(k / (m / 2))
    h = 2 * np.pi / omega / 400
    ext, _, _ = simulate_pair(k, c, h, 10 * 400, scheme=scheme)
    peaks = np.array([np.abs(seg).max() for seg in np.array_split(ext, 20)])
    assert np.all(np.diff(peaks) < 0)
    # Along the spring: mu x'' = -k x - c x' (the dashpot acts on the relative velocity),
    # so amplitudes fall as exp(-gamma t), gamma = c / (2 mu), on top of the scheme's own
    # numerical damping, measured on the same run with c = 0.
    numerical = decay_rate(simulate_pair(k, 0.0, h, 10 * 400, scheme=scheme)[0], h)
    gamma = c / (2 * (m / 2))
    assert abs((decay_rate(ext, h) - numerical) / gamma - 1) < 0.05


def test_bdf2_keeps_jiggle_at_the_video_frame_time():
    # An undamped 6 Hz tissue mode stepped at 30 fps, one step a frame: implicit Euler's
    # numerical damping e-folds it within three frames; BDF2 damps it four times less.
    omega = 2 * np.pi * 6
    m = 0.5
    k = omega ** 2 * m / 2
    rates = {s: decay_rate(simulate_pair(k, 0.0, 1 / 30, 60, scheme=s)[0], 1 / 30) for s in ("bdf2", "euler")}
    assert rates["euler"] > 10.0
    assert rates["bdf2"] < 0.3 * rates["euler"]


def test_undamped_energy_does_not_grow():
    V, F = sphere(0.1, 2)
    mesh = fill_closed(V, F, layers=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = build_spring_model(mesh, density=1000.0, stiffness=50.0, damping=0.0, boundary=[])
    rng = np.random.default_rng(0)
    state = SpringState(model.X + rng.normal(scale=0.002, size=model.X.shape), np.zeros_like(model.X))
    sim = SpringIntegrator(model, iterations=10)
    energies = []
    for _ in range(300):
        sim.step(state, state, 1 / 60)
        energies.append(sum(model.energy(state)))
    assert energies[0] > 0
    assert max(energies) <= energies[0] * (1 + 1e-9)


def test_hanging_chain_stretches_by_weight_over_k():
    n, m, k, g = 6, 0.2, 50.0, 9.81
    model = chain(n, m, k, 2.0, 0.1, boundary=[0], gravity=(0.0, -g, 0.0))
    state = SpringState.at_rest(model)
    sim = SpringIntegrator(model, iterations=30)
    for _ in range(5000):
        sim.step(state, state, 0.01)
    stretch = model.spring_lengths(state.x) - 0.1
    below = m * g * np.arange(n - 1, 0, -1)  # spring i carries the n-1-i masses under it
    np.testing.assert_allclose(stretch, below / k, rtol=1e-6)


def test_static_target_is_reached_and_held_without_drift():
    V, F = sphere(0.1, 2)
    mesh = fill_closed(V, F, layers=2)
    back = mesh.X[:, 2] < -0.05
    model = build_spring_model(mesh, 1000.0, 30.0, 0.5, boundary=back)
    # The target: the body bulged forward (a smooth deformation), the boundary on it.
    target = mesh.X + np.outer(np.exp(-((mesh.X[:, 2] - 0.1) ** 2) / 0.01), [0.0, 0.0, 0.02])
    state = SpringState.at_rest(model)
    sim = SpringIntegrator(model, iterations=5)
    rest = model.spring_lengths(target)
    for _ in range(1000):
        sim.step(state, state, 1 / 30, targets=target[back], rest_length=rest)
    assert np.abs(state.x - target).max() < 1e-6
    held = state.x.copy()
    for _ in range(1000):
        sim.step(state, state, 1 / 30, targets=target[back], rest_length=rest)
    assert np.abs(state.x - held).max() < 1e-9


def explicit_euler_peak(model, state, h, steps):
    """Symplectic (semi-implicit) Euler, the explicit baseline: v += h f/m; x += h v."""
    i, j = model.springs.T
    x, v = state.x.copy(), state.v.copy()
    peak = 0.0
    for _ in range(steps):
        e = x[i] - x[j]
        length = np.linalg.norm(e, axis=1)
        f_s = (model.stiffness * (length - model.rest_length) / length)[:, None] * e
        f = np.zeros_like(x)
        np.add.at(f, i, -f_s)
        np.add.at(f, j, f_s)
        v[model.free] += h * f[model.free] / model.mass[model.free, None]
        x[model.free] += h * v[model.free]
        peak = max(peak, float(np.abs(x - model.X).max()))
        if not np.isfinite(peak) or peak > 1e3:
            return np.inf
    return peak


def test_implicit_is_stable_where_explicit_diverges():
    m, k, h = 0.01, 400.0, 1 / 24
    model = chain(4, m, k, 0.0, 0.1, boundary=[0])
    # omega_max ~ 2 sqrt(k/m) = 400 rad/s, so h = 1/24 s is far beyond explicit's 2/omega.
    assert h > 2 / (2 * np.sqrt(k / m))
    start = SpringState(model.X.copy(), np.zeros_like(model.X))
    start.x[1:, 0] += 0.01
    assert explicit_euler_peak(model, start, h, 100) == np.inf
    sim = SpringIntegrator(model, iterations=10)
    state = start.copy()
    peak = 0.0
    for _ in range(100):
        sim.step(state, state, h)
        peak = max(peak, float(np.abs(state.x - model.X).max()))
    assert peak < 0.05


def test_rigid_rotation_is_not_damped():
    # A dashpot along each spring leaves a spinning body's rotation alone.
    V, F = sphere(0.1, 1)
    mesh = fill_closed(V, F, layers=1)
    spins = {}
    for c in (0.0, 5.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = build_spring_model(mesh, 1000.0, 200.0, c, boundary=[])
        omega = np.array([0.0, 3.0, 0.0])
        state = SpringState(model.X.copy(), np.cross(omega, model.X))
        sim = SpringIntegrator(model, substeps=4, iterations=10)
        for _ in range(30):
            sim.step(state, state, 1 / 30)
        L = np.sum(model.mass[:, None] * np.cross(state.x, state.v), axis=0)
        I_yy = np.sum(model.mass * (state.x[:, 0] ** 2 + state.x[:, 2] ** 2))
        spins[c] = L[1] / I_yy
    assert abs(spins[5.0] / spins[0.0] - 1) < 0.01


def test_bad_parameters_are_named():
    V, F = sphere(0.1, 1)
    mesh = fill_closed(V, F, layers=1)
    with pytest.raises(ValueError, match="density must be positive"):
        build_spring_model(mesh, density=0.0)
    with pytest.raises(ValueError, match="stiffness must be positive"):
        build_spring_model(mesh, stiffness=-1.0)
    with pytest.raises(ValueError, match=r"boundary node indices must lie in \[0, \d+\)"):
        build_spring_model(mesh, boundary=[0, 10 ** 6])
    with pytest.warns(UserWarning, match="no boundary nodes.*will fall"):
        build_spring_model(mesh, boundary=[], gravity=(0, -9.81, 0))


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_blow_up_is_an_error_naming_step_and_stiffness():
    model = chain(3, 0.1, 50.0, 0.0, 0.1, boundary=[0])
    state = SpringState.at_rest(model)
    forces = np.zeros((3, 3))
    forces[2, 0] = np.inf  # e.g. an external force computed from a division by zero upstream
    with pytest.raises(SimulationError, match=r"step of 0\.04167 s at stiffness 50 N/m"):
        SpringIntegrator(model).step(state, state, 1 / 24, forces=forces)


def test_still_head_on_its_rest_shape_stays_exactly_there(default_rig):
    skin = default_rig.vertices_of_part("skin")
    F = np.searchsorted(skin, default_rig.faces[default_rig.face_part == 0])
    V = default_rig.neutral[skin]
    sm = SecondaryMotion.for_surface(V, F, thickness=0.01, layers=1)
    sm.reset(V)
    for _ in range(30):
        out = sm.advance(V, np.eye(4), 1 / 30)
    assert np.abs(out - V).max() < 1e-9


def test_tet_quality_is_one_for_a_regular_tetrahedron_and_falls_to_zero_when_flat():
    from rig._secondary import tet_quality

    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    T = np.array([[0, 1, 2, 3]])
    assert tet_quality(regular, T)[0] == pytest.approx(1.0, rel=1e-6)
    squashed = regular * [1.0, 1.0, 0.01]  # a hundredth as thick: a hundredth of the volume
    assert tet_quality(squashed, T)[0] == pytest.approx(0.01, rel=1e-3)
