"""The spring mesh's dynamics against theory: a mass on a spring at the video frame times,
a soft block's modes against its eigenproblem, the frequency and damping ratio that
``tune`` promises, and the default head's steps against an independent solve."""

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh, splu

from rig._integrator import SpringIntegrator, substeps_for
from rig._modes import _unit_stiffness, natural, tune, unit_eigenvalues
from rig._secondary import SecondaryMotion
from rig._spring import SpringModel, SpringState, build_spring_model, fem_weights
from rig._tetra import TetMesh


def prony(signal, dt):
    """Frequency (Hz) and damping ratio of a sampled damped oscillation: the recurrence
    ``s[k+1] = a s[k] + b s[k-1]`` that a damped sinusoid obeys exactly, fitted by least
    squares; its roots are ``exp((-ζω ± iω√(1-ζ²)) dt)``."""
    s = np.asarray(signal, dtype=np.float64)
    (a, b), *_ = np.linalg.lstsq(np.stack([s[1:-1], s[:-2]], axis=1), s[2:], rcond=None)
    z = np.roots([1.0, -a, -b])
    z = z[np.argmax(z.imag)]
    assert z.imag > 0, "the signal does not oscillate"
    root = np.log(z) / dt
    return abs(root) / (2 * math.pi), -root.real / abs(root)


def mass_on_spring(kind, mass, k, c):
    """A mass hanging on one spring from a fixed node."""
    X = np.array([[0.0, 0.0, 0.0], [0.0, -0.1, 0.0]])
    return SpringModel(X, np.array([[0, 1]]), np.array([0.1]), np.array([mass, mass]), k, c,
                       np.array([True, False]), kind=kind)


@pytest.mark.parametrize("kind", ["vector", "length"])
@pytest.mark.parametrize("fps", [24.0, 30.0, 60.0])
@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.5])
def test_mass_on_a_spring_rings_and_decays_as_theory_says(kind, fps, zeta):
    """8 Hz, stepped at the video's frame time in the substeps the face takes
    (``SecondaryMotion.OMEGA_H``): frequency within 5%, damping ratio within 10%. BDF2's own
    numerical damping at those substeps (ω h ≤ 0.35) is a ratio of at most 0.0085, and it
    rings at most 3.6% slow: the undamped case checks the first, all check the second."""
    f, m = 8.0, 0.01
    omega = 2 * math.pi * f
    k = m * omega ** 2
    model = mass_on_spring(kind, m, k, 2 * zeta * math.sqrt(k * m))
    dt = 1 / fps
    sim = SpringIntegrator(model, substeps=substeps_for(omega, dt, SecondaryMotion.OMEGA_H), tolerance=1e-12)
    state = SpringState.at_rest(model)
    state.x[1, 1] -= 0.005  # released 5 mm stretched
    stretch = []
    for _ in range(int(2 * fps)):
        sim.step(state, state, dt)
        stretch.append(model.X[1, 1] - state.x[1, 1])
    stretch = np.array(stretch[3:])  # past the start (an Euler step, then BDF2's transient)
    f_measured, zeta_measured = prony(stretch, dt)
    assert abs(f_measured / f - 1) < 0.05, f_measured
    if zeta == 0:
        assert 0 <= zeta_measured < 0.0085 * 1.1, zeta_measured
    else:
        assert abs(zeta_measured / zeta - 1) < 0.10, zeta_measured


def block(nx=5, ny=3, nz=2, size=0.01):
    """A box of ``nx × ny × nz`` cubes of ``size`` metres, each cut into six tetrahedra
    around its main diagonal (they conform across faces)."""
    grid = np.stack(np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij"), -1)
    X = grid.reshape(-1, 3).astype(np.float64) * size
    node = lambda i, j, l: (i * (ny + 1) + j) * (nz + 1) + l  # noqa: E731
    paths = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
    T = []
    for i in range(nx):
        for j in range(ny):
            for l in range(nz):
                for path in paths:  # the walk from corner (0,0,0) to (1,1,1), one axis at a time
                    c = np.zeros(3, dtype=int)
                    tet = [node(i, j, l)]
                    for axis in path:
                        c[axis] += 1
                        tet.append(node(i + c[0], j + c[1], l + c[2]))
                    T.append(tet)
    T = np.array(T, dtype=np.int64)
    from rig._tetra import tet_volumes

    flip = tet_volumes(X, T) < 0
    T[flip] = T[flip][:, [0, 2, 1, 3]]
    return TetMesh(X, T, np.zeros(len(X), dtype=np.int64), len(X), np.zeros(len(X)))


@pytest.mark.parametrize("kind", ["vector", "length"])
def test_soft_block_rings_at_its_first_three_modes(kind):
    """A 5 × 3 × 2 cm block standing on its base, each of its three lowest modes set ringing
    alone (released from its shape): the frequency of the free vibration, undamped, within 5%
    of the eigenproblem's (scipy's eigsh)."""
    mesh = block()
    base = mesh.X[:, 2] == 0
    model = build_spring_model(mesh, density=1050.0, stiffness=50.0, damping=0.0, boundary=base, kind=kind)
    if kind == "vector":
        model = replace(model, weight=fem_weights(mesh, model.springs))
    K, m = _unit_stiffness(model)
    lam, vec = eigsh(K.tocsc(), k=8, M=sp.diags(m).tocsc(), sigma=0, which="LM")
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    distinct = [0]
    for i in range(1, len(lam)):
        if lam[i] > lam[distinct[-1]] * (1 + 1e-6):
            distinct.append(i)
    assert len(distinct) >= 3
    np.testing.assert_allclose(unit_eigenvalues(model, 3), lam[:3], rtol=1e-9)
    free = np.flatnonzero(model.free)
    for i in distinct[:3]:
        omega = math.sqrt(model.stiffness * lam[i])
        shape = np.zeros_like(model.X)
        if kind == "vector":  # a scalar mode: along x
            shape[free, 0] = vec[:, i]
        else:
            shape[free] = vec[:, i].reshape(-1, 3)
        shape *= 1e-4 / np.abs(shape).max()  # 0.1 mm on 1-cm cells: small, linear motion
        state = SpringState(model.X + shape, np.zeros_like(model.X))
        dt = 2 * math.pi / omega / 40  # 40 frames a period, fine substeps
        sim = SpringIntegrator(model, substeps=substeps_for(omega, dt, 0.1), tolerance=1e-8, iterations=1000)
        signal = []
        for _ in range(120):
            sim.step(state, state, dt)
            signal.append(float(np.sum((state.x - model.X) * shape)))
        f_measured, _ = prony(np.array(signal[4:]), dt)
        assert abs(f_measured / (omega / (2 * math.pi)) - 1) < 0.05, (i, f_measured, omega / (2 * math.pi))


def test_tune_sets_the_frequency_and_damping_ratio_it_is_asked_for():
    mesh = block()
    model = build_spring_model(mesh, 1050.0, 1.0, 0.0, boundary=mesh.X[:, 2] == 0, kind="vector")
    tuned = tune(model, 6.0, 0.3)
    f, zeta = natural(tuned)
    assert f == pytest.approx(6.0, rel=1e-9) and zeta == pytest.approx(0.3, rel=1e-9)
    # The stiffness scales as f², the damping as f (the ratio held); a density four times as
    # high needs four times the stiffness for the same frequency.
    assert tune(model, 12.0, 0.3).stiffness == pytest.approx(4 * tuned.stiffness, rel=1e-9)
    assert tune(model, 12.0, 0.3).damping == pytest.approx(2 * tuned.damping, rel=1e-9)
    heavy = build_spring_model(mesh, 4 * 1050.0, 1.0, 0.0, boundary=mesh.X[:, 2] == 0, kind="vector")
    assert tune(heavy, 6.0, 0.3).stiffness == pytest.approx(4 * tuned.stiffness, rel=1e-6)
    # The ringing frequency lies at or above the lowest mode: it mixes the modes a uniform
    # acceleration excites, the lowest most.
    lowest = math.sqrt(tuned.stiffness * unit_eigenvalues(tuned, 1)[0]) / (2 * math.pi)
    assert lowest <= 6.0 < 1.5 * lowest
    with pytest.raises(ValueError, match="--frequency"):
        tune(model, -1.0)
    with pytest.raises(ValueError, match="--damping-ratio"):
        tune(model, 6.0, -0.1)


def test_length_springs_converge_to_the_tolerance():
    """The paper's length springs, whose steps iterate (local/global, Chebyshev-accelerated):
    a sphere's 1-cm shell shaken 20° for 100 frames, the nodes at the default tolerance
    within 0.05 mm (p99) of the same run solved to a relative residual of 1e-9."""
    from tests.rig.test_tetra import sphere

    V, F = sphere(0.1, 3)
    runs, offsets = {}, {}
    for tolerance in (1e-3, 1e-9):
        sm = SecondaryMotion.for_surface(V, F, thickness=0.01, kind="length", weights="equal", flat=0.0,
                                         tolerance=tolerance, iterations=3000)
        sm.reset(V)
        xs, off = [], []
        for n in range(1, 100):
            yaw = min(n / 15, 1.0) * np.radians(20) * np.sin(2 * np.pi * 1.3 * n / 30)
            pose = np.eye(4)
            pose[:3, :3] = [[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]]
            off.append(np.abs(sm.advance(V, pose, 1 / 30) - V).max())
            xs.append(sm.state.x.copy())
        stats = np.array(sm.integrator.stats)
        assert stats[:, 1].max() <= tolerance * (1 + 1e-6)  # every step reached its tolerance
        runs[tolerance], offsets[tolerance] = np.array(xs), max(off)
    assert offsets[1e-9] > 1e-4  # the shell did move off its rest (over 0.1 mm)
    assert np.percentile(np.linalg.norm(runs[1e-3] - runs[1e-9], axis=2), 99) < 5e-5


def reference_frames(model, rests, dt, substeps):
    """An independent solve of the face's steps: each BDF2 substep (implicit Euler first)
    minimizes the step's energy over all free nodes, assembled here from the springs and
    factored by SuperLU, the boundary on the rest shape; between frames the rest follows the
    quintic Hermite curve whose velocity and acceleration at a frame are the rest's
    second-order backward differences there."""
    i, j = model.springs.T
    w = model.weights
    N = len(model.X)
    L = sp.coo_matrix((np.concatenate([w, w, -w, -w]), (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))),
                      shape=(N, N)).tocsr()
    free, bound = np.flatnonzero(model.free), np.flatnonzero(model.boundary)
    k, c, mass = model.stiffness, model.damping, model.mass[:, None]
    solvers = {}

    def solve(he, y, r, past):
        if he not in solvers:
            A = (sp.diags(model.mass / he ** 2) + (k + c / he) * L).tocsr()
            solvers[he] = (splu(A[free][:, free].tocsc()), A[free][:, bound])
        lu, A_fb = solvers[he]
        rhs = mass / he ** 2 * y + k * (L @ r) + (c / he) * (L @ (past + r))
        x = r.copy()
        x[free] = lu.solve(rhs[free] - A_fb @ r[bound])
        return x

    def quintic(t, p0, v0, a0, p1, v1, a1):
        return ((1 - 10 * t ** 3 + 15 * t ** 4 - 6 * t ** 5) * p0 + (10 * t ** 3 - 15 * t ** 4 + 6 * t ** 5) * p1
                + (t - 6 * t ** 3 + 8 * t ** 4 - 3 * t ** 5) * v0 + (-4 * t ** 3 + 7 * t ** 4 - 3 * t ** 5) * v1
                + (t ** 2 - 3 * t ** 3 + 3 * t ** 4 - t ** 5) / 2 * a0 + (t ** 3 - 2 * t ** 4 + t ** 5) / 2 * a1)

    x, v, x_prev, v_prev, r_prev = rests[0].copy(), np.zeros_like(rests[0]), None, None, None
    out = []
    for n in range(1, len(rests)):
        r, r_next = rests[n - 1], rests[n]
        if n == 1:  # the rest moving steadily
            v0 = v1 = r_next - r
            a0 = a1 = np.zeros_like(r)
        else:  # velocity and acceleration at each frame: second-order backward differences
            v0, a0 = v1, a1
            v1, a1 = 1.5 * r_next - 2 * r + 0.5 * rests[n - 2], r_next - 2 * r + rests[n - 2]
        for s in range(1, substeps + 1):
            r_sub = quintic(s / substeps, r, v0, a0, r_next, v1, a1)
            r_now = quintic((s - 1) / substeps, r, v0, a0, r_next, v1, a1)
            h = dt / substeps
            if x_prev is None:
                he, hat, rhat = h, x, r_now
                y = x + h * v
            else:
                he = 2 * h / 3
                hat, rhat = (4 * x - x_prev) / 3, (4 * r_now - r_prev) / 3
                y = hat + he * (4 * v - v_prev) / 3
            x_new = solve(he, y, r_sub, hat - rhat)
            x_prev, v_prev, r_prev = x, v, r_now
            x, v = x_new, (x_new - hat) / he
        out.append(x)
    return out


def test_default_head_steps_match_an_independent_solve(default_rig):
    """300 frames of a head shake with the jaw working, on the default head's shell as
    physrig animate builds it: the vector springs' step is one exact solve (no tolerance to
    stop at), and its nodes lie within 0.05 mm (p99) of an independent solve — in fact within
    round-off."""
    from rig import PhysicsLayer

    rig = default_rig
    layer = PhysicsLayer(rig)
    sm = layer.sim
    skin = layer.skin
    jaw = rig.deltas[rig.index("jawOpen")][skin]
    smile = rig.deltas[rig.index("mouthSmileLeft")][skin]
    fps, frames = 30.0, 300
    rests, ours = [], []
    for n in range(frames + 1):
        t = n / fps
        ease = min(t / 0.5, 1.0) ** 2 * (3 - 2 * min(t / 0.5, 1.0))  # from a still start, as a take begins
        surface = rig.neutral[skin] + 0.5 * (1 - np.cos(2 * np.pi * 0.7 * t)) * jaw + 0.8 * max(0.0, np.sin(3 * t)) * smile
        yaw = ease * np.radians(20) * np.sin(2 * np.pi * 1.3 * t)
        pitch = ease * np.radians(8) * np.sin(2 * np.pi * 0.9 * t)
        R = (np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
             @ np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]]))
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = R, [ease * 0.02 * np.sin(2 * np.pi * t), 0.0, 0.0]
        rests.append(sm.mesh.rest_positions(surface) @ R.T + pose[:3, 3])
        if n == 0:
            sm.reset(surface, pose)
        else:
            sm.advance(surface, pose, 1 / fps)
            ours.append(sm.state.x.copy())
    reference = reference_frames(sm.model, rests, 1 / fps, sm.integrator.substeps)
    error = np.linalg.norm(np.array(ours) - np.array(reference), axis=2)
    moved = np.linalg.norm(np.array(reference) - np.array(rests[1:]), axis=2)
    assert moved.max() > 5e-4  # the tissue did move off its rest (over 0.5 mm)
    assert np.percentile(error, 99) < 5e-5
    assert error.max() < 1e-9
    assert sm.repaired == 0
    stats = np.array(sm.integrator.stats)
    assert stats[:, 1].max() < 1e-9  # the report's residual: the solve's, at round-off
