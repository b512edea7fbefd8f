"""The physics layer ``physrig animate`` runs (rig.PhysicsLayer), driven directly with
exact head poses and weights: what a user relies on is that a head shake makes the cheeks
trail and settle, that β = 0 keeps the face in its blendshape subspace, and that a still
head with slow expressions gives back the animation.
"""

import numpy as np
import pytest

from rig import PhysicsLayer

FPS = 30.0


@pytest.fixture(scope="module")
def layer_rig(default_rig):
    return default_rig


def _yaw(angle):
    c, s = np.cos(angle), np.sin(angle)
    P = np.eye(4)
    P[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return P


def test_head_turn_makes_the_cheeks_trail_then_settle(layer_rig):
    """A quick head turn (25° in 0.4 s, minimum jerk), then stillness: while the head
    speeds up, the cheeks' free nodes trail behind it (their motion in head space points
    against the turn); after it stops, their motion decays."""
    rig = layer_rig
    layer = PhysicsLayer(rig, beta=1e6)  # the simulation itself, through the energy
    surface = np.arange(rig.n_vertices)[np.isin(np.arange(rig.n_vertices), layer.skin)]
    free = layer.skin[~layer.sim.model.boundary[: len(layer.skin)]]
    X = rig.neutral
    cheeks = free[(np.abs(X[free, 0]) > 0.03) & (X[free, 2] > 0.03) & (X[free, 1] < 0.0) & (X[free, 1] > -0.07)]
    assert len(cheeks) > 20 and len(surface) == len(layer.skin)
    tangent = np.stack([X[cheeks, 2], np.zeros(len(cheeks)), -X[cheeks, 0]], axis=1)  # d(R(yaw) x)/d yaw
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    T, turn = 60, 12
    s = np.clip(np.arange(T) / turn, 0, 1)
    yaw = np.radians(25) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    w = np.zeros(len(rig.names))
    trail, size = [], []
    for k in range(T):
        M, _ = layer.step(w, _yaw(yaw[k]), 1 / FPS)
        d = M[cheeks] - X[cheeks]
        trail.append(np.mean(np.einsum("ij,ij->i", d, tangent)))
        size.append(np.mean(np.linalg.norm(d, axis=1)))
    trail, size = np.array(trail), np.array(size)
    speeding_up = slice(1, turn // 2)
    assert (trail[speeding_up] < 0).all(), trail[speeding_up]  # behind the head
    assert size[:turn + 6].max() > 5e-5  # a visible trail: > 0.05 mm on average
    assert size[-10:].max() < 0.3 * size[:turn + 6].max()  # settles
    from rig import tet_volumes

    assert (tet_volumes(layer.sim.state.x, layer.sim.mesh.T) > 0).all()


def turn_response(rig, fps=30.0, seconds=1.5, **physics):
    """The cheeks' motion over a 20° head turn stopped in 0.3 s (minimum jerk), then
    stillness: times (s), their mean offset from the head along the turn (mm, signed:
    negative behind it) and its mean magnitude (mm) each frame."""
    layer = PhysicsLayer(rig, beta=1e6, **physics)
    X = rig.neutral
    free = layer.skin[~layer.sim.model.boundary[: len(layer.skin)]]
    cheeks = free[(np.abs(X[free, 0]) > 0.03) & (X[free, 2] > 0.03) & (X[free, 1] < 0.0) & (X[free, 1] > -0.07)]
    tangent = np.stack([X[cheeks, 2], np.zeros(len(cheeks)), -X[cheeks, 0]], axis=1)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    t = np.arange(int(seconds * fps)) / fps
    s = np.clip(t / 0.3, 0, 1)
    yaw = np.radians(20) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    w = np.zeros(len(rig.names))
    trail, size = [], []
    for a in yaw:
        M, _ = layer.step(w, _yaw(a), 1 / fps)
        d = M[cheeks] - X[cheeks]
        trail.append(1e3 * np.mean(np.einsum("ij,ij->i", d, tangent)))
        size.append(1e3 * np.mean(np.linalg.norm(d, axis=1)))
    assert layer.repaired == 0
    return t, np.array(trail), np.array(size)


def ringing_hz(t, trail, after=0.3):
    """The frequency of the cheeks' ringing after the head stops: from the spacing of its
    first six zero crossings (interpolated between frames)."""
    keep = t > after
    t, x = t[keep], trail[keep]
    i = np.flatnonzero(np.sign(x[1:]) != np.sign(x[:-1]))
    crossings = t[i] + (t[i + 1] - t[i]) * x[i] / (x[i] - x[i + 1])
    assert len(crossings) >= 4, "no ringing to measure"
    return 1 / (2 * np.mean(np.diff(crossings[:6])))


@pytest.mark.parametrize("frequency", [5.0, 8.0])
def test_the_face_rings_at_the_frequency_asked_for(layer_rig, frequency):
    """--frequency, lightly damped (--damping-ratio 0.05) to leave ringing to time, measured
    at 120 fps from the cheeks' motion: within 10% (measured 4.97 Hz for 5, 8.27 for 8)."""
    t, trail, _ = turn_response(layer_rig, fps=120.0, frequency=frequency, damping_ratio=0.05)
    assert abs(ringing_hz(t, trail) / frequency - 1) < 0.10


def test_ringing_scales_as_the_square_root_of_stiffness_over_density(layer_rig):
    """The springs' k four times as high doubles the ringing frequency; the tissue's ρ four
    times as high halves it (within 15%), k and c given, not tuned."""
    base = dict(fps=120.0, damping=2e-4)
    k = 0.25
    f = ringing_hz(*turn_response(layer_rig, stiffness=k, **base)[:2])
    f_stiff = ringing_hz(*turn_response(layer_rig, stiffness=4 * k, **base)[:2])
    f_heavy = ringing_hz(*turn_response(layer_rig, stiffness=4 * k, density=4 * 1050.0, **base)[:2])
    assert abs(f_stiff / f / 2 - 1) < 0.15
    assert abs(f_heavy / f - 1) < 0.15


def test_quasi_static_offset_falls_as_one_over_k(layer_rig):
    """Stiff enough to follow the turn quasi-statically (ringing at 30 and 60 Hz, far above
    the turn's), the cheeks' peak offset is the head's acceleration times m/k: k four times as
    high, the offset a quarter (within 15%), at a video's 30 fps as at 240 (the rest shape
    between frames is smooth to its acceleration: measured 4.03 and 4.01)."""
    for fps in (30.0, 240.0):
        peaks = [turn_response(layer_rig, fps=fps, seconds=0.6, frequency=f)[2].max() for f in (30.0, 60.0)]
        assert abs(peaks[0] / peaks[1] / 4 - 1) < 0.15, fps


def test_beta_zero_keeps_the_physics_in_the_subspace(layer_rig):
    rig = layer_rig
    layer = PhysicsLayer(rig, beta=0.0)
    B = rig.deltas.reshape(len(rig.names), -1).T
    w = np.zeros(len(rig.names))
    w[rig.index("jawOpen")] = 0.4
    worst = 0.0
    for k in range(20):
        M, simulated = layer.step(w, _yaw(np.radians(20) * np.sin(k / 3)), 1 / FPS)
        x = (M - rig.neutral).reshape(-1)
        coef, *_ = np.linalg.lstsq(B, x, rcond=None)
        worst = max(worst, float(np.abs(B @ coef - x).max()))
    assert worst <= 1e-9
    assert np.abs(simulated - rig.evaluate(w)).max() > 1e-5  # the simulation itself was off the subspace


def test_still_head_and_slow_expression_give_the_animation(layer_rig):
    """The jaw opening fully over 6 s (eased), the head still: the output is the
    animation within 0.1 mm (measured 0.05 mm; over 3 s it is 0.3 mm)."""
    rig = layer_rig
    layer = PhysicsLayer(rig, beta=1.0)
    T = int(6 * FPS)
    worst = 0.0
    for k in range(T):
        w = np.zeros(len(rig.names))
        x = k / (T - 1)
        w[rig.index("jawOpen")] = x * x * (3 - 2 * x)
        M, _ = layer.step(w, np.eye(4), 1 / FPS)
        worst = max(worst, float(np.abs(M - rig.evaluate(w)).max()))
    assert worst <= 1e-4


def _turned(layer, rig, frames=12):
    """The simulated surfaces (the animation with the spring mesh's offsets) of a quick turn."""
    out = []
    for k in range(frames):
        out.append(layer.step(np.zeros(len(rig.names)), _yaw(np.radians(20) * min(1.0, k / 9)), 1 / FPS)[1])
    return np.array(out)


def test_painted_fixed_vertices_follow_the_animation_and_free_ones_move(layer_rig):
    """A physics file's boundary paint: a fixed cheek is held to the animation through the
    shell (its offset exactly 0), where unpainted it trails the turn; a freed stretch of the
    neck's edge, held by default, moves."""
    rig = layer_rig
    plain = PhysicsLayer(rig)
    X = rig.neutral
    held = plain.skin[plain.sim.model.boundary[: len(plain.skin)]]
    free = plain.skin[~plain.sim.model.boundary[: len(plain.skin)]]
    cheek = free[(X[free, 0] > 0.03) & (X[free, 2] > 0.03) & (X[free, 1] < 0.0) & (X[free, 1] > -0.07)]
    edge = held[X[held, 1] < X[held, 1].min() + 0.01]  # the neck's cut
    assert len(cheek) > 20 and len(edge) > 10
    base = _turned(plain, rig)
    painted = _turned(PhysicsLayer(rig, fixed=cheek, free=edge), rig)
    still = np.array([rig.evaluate(np.zeros(len(rig.names)))] * len(base))
    assert np.abs(base[:, cheek] - still[:, cheek]).max() > 1e-5  # unpainted, the cheek trails the turn
    assert np.abs(painted[:, cheek] - still[:, cheek]).max() < 1e-12  # fixed: the animation exactly
    assert np.abs(base[:, edge] - still[:, edge]).max() < 1e-12  # held by default
    assert np.abs(painted[:, edge] - still[:, edge]).max() > 1e-6  # freed: it moves


def test_the_drive_low_passes_a_turn_as_two_first_order_stages():
    """The spring mesh's drive smooths the head's rotation: about one fixed axis, a turn
    composed stage by stage must be the scalar two-stage low-pass of the angle (each stage
    φ ← φ + a (target − φ), a = 1 − exp(−2π f dt)), whatever the axis and however far the
    head turns; and it must stay a rotation."""
    from rig._physics import _Drive

    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])

    def turn(angle):
        P = np.eye(4)
        P[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        return P

    cutoff, dt = 2.0, 1 / FPS
    drive = _Drive(cutoff)
    a = 1 - np.exp(-2 * np.pi * cutoff * dt)
    start, target = 0.3, 2.2  # radians: a turn of over 100 degrees, held
    drive(np.zeros(3), turn(start), dt)
    phi = [start, start]
    for _ in range(60):
        _, smooth = drive(np.zeros(3), turn(target), dt)
        phi[0] += a * (target - phi[0])
        phi[1] += a * (phi[0] - phi[1])
        R = smooth[:3, :3]
        assert np.abs(R - turn(phi[1])[:3, :3]).max() < 1e-9
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-9


def test_the_drive_steps_each_stage_along_the_geodesic_to_its_target():
    """Turning about axes that change, each stage of the drive moves a share ``a`` of the
    way along the shortest rotation to its target: scipy's spherical interpolation (Slerp)
    of the two, at ``a``."""
    from scipy.spatial.transform import Rotation, Slerp

    from rig._physics import _Drive

    rng = np.random.default_rng(4)
    cutoff, dt = 2.0, 1 / FPS
    a = 1 - np.exp(-2 * np.pi * cutoff * dt)
    drive = _Drive(cutoff)
    poses = [np.eye(4) for _ in range(40)]
    for P in poses:
        P[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.7).as_matrix()
    drive(np.zeros(3), poses[0], dt)
    stages = [Rotation.from_matrix(poses[0][:3, :3])] * 2
    for P in poses[1:]:
        _, smooth = drive(np.zeros(3), P, dt)
        for k, target in enumerate((Rotation.from_matrix(P[:3, :3]), None)):
            target = target if target is not None else stages[0]
            stages[k] = Slerp([0, 1], Rotation.concatenate([stages[k], target]))(a)
        assert np.abs(smooth[:3, :3] - stages[1].as_matrix()).max() < 1e-9
