"""A character's physics, frame by frame: the spring mesh under its skin
(:class:`rig.SecondaryMotion`), then the physical-rigging energy (:class:`rig.PhysicalRigging`)
that keeps the simulated face within reach of the blendshapes (Dinghuang Ji,
*Physical based Rigging*)."""

from __future__ import annotations

import numpy as np

from physrig import TetrahedralizationError
from rig._physrig import PhysicalRigging
from rig._rig import Rig
from rig._secondary import SecondaryMotion


class _Drive:
    """The motion that drives the spring mesh: the fit's head pose and weights low-passed
    (two first-order stages: critically damped, no overshoot), for its frame-to-frame noise
    is no motion of the head, and the tissue would ring with it. The head's translation,
    whose depth a single camera sees least well, at ``translation_cutoff``; its rotation and
    the weights at ``cutoff`` (Hz)."""

    def __init__(self, cutoff: float, translation_cutoff: float | None = None):
        self.cutoff = float(cutoff)
        self.translation_cutoff = self.cutoff if translation_cutoff is None else float(translation_cutoff)
        self.reset()

    def reset(self) -> None:
        self._w = self._R = self._t = None

    def __call__(self, weights: np.ndarray, pose: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        if self._w is None or not self.cutoff:
            self._w = [np.array(weights, dtype=np.float64)] * 2
            self._R = [np.array(pose[:3, :3], dtype=np.float64)] * 2
            self._t = [np.array(pose[:3, 3], dtype=np.float64)] * 2
        else:
            a = 1.0 - np.exp(-2.0 * np.pi * self.cutoff * dt)
            b = 1.0 - np.exp(-2.0 * np.pi * self.translation_cutoff * dt)
            targets = (weights, np.asarray(pose[:3, :3], dtype=np.float64), pose[:3, 3])
            for stage in range(2):
                wt, Rt, tt = targets if stage == 0 else (self._w[0], self._R[0], self._t[0])
                self._w[stage] = self._w[stage] + a * (wt - self._w[stage])
                # A share a of the shortest turn to the target (along the geodesic).
                self._R[stage] = self._R[stage] @ _exp(a * _log(self._R[stage].T @ Rt))
                self._t[stage] = self._t[stage] + b * (tt - self._t[stage])
        smooth = np.eye(4)
        smooth[:3, :3], smooth[:3, 3] = self._R[1], self._t[1]
        return self._w[1], smooth


# The drive's rotations, here rather than scipy's Rotation, which takes a tenth of a second
# to import (at the first frame of a run) and costs more a frame; OpenCV's Rodrigues loses
# turns under a microradian, where a converging low-pass lives.
def _log(R: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) of a rotation matrix, through its unit quaternion (Shepperd's
    choice of the largest component: accurate at every angle, small ones and π included)."""
    d = np.array([R[0, 0] + R[1, 1] + R[2, 2], R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(d))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + d[0])
        v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (4.0 * w)
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        v = np.empty(3)
        v[i] = 0.5 * np.sqrt(max(1.0 + 2.0 * R[i, i] - d[0], 0.0))
        v[j] = (R[j, i] + R[i, j]) / (4.0 * v[i])
        v[m] = (R[m, i] + R[i, m]) / (4.0 * v[i])
        w = (R[m, j] - R[j, m]) / (4.0 * v[i])
    if w < 0:  # the shorter way round
        w, v = -w, -v
    n = float(np.linalg.norm(v))
    return v * (2.0 / w if n < 1e-12 else 2.0 * np.arctan2(n, w) / n)


def _exp(r: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (Rodrigues' formula, its series near 0)."""
    theta2 = float(r @ r)
    K = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if theta2 < 1e-12:
        s, c = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = np.sqrt(theta2)
        s, c = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2
    return np.eye(3) + s * K + c * (K @ K)


class PhysicsLayer:
    """The spring mesh under a character's skin and the physical-rigging energy.

    The spring mesh is driven by the low-passed motion (:class:`_Drive`): its rest shape is
    the animation of the low-passed weights, carried by the low-passed head pose, and its
    offsets from that rest shape are added to the animation itself.

    Parameters
    ----------
    rig : Rig
        The character.
    beta : float, str or ndarray
        The energy's β (:func:`rig.beta_map`).
    stiffness, damping : float or None
        The springs' k (N/m) and c (N·s/m); None: what ``frequency`` and
        ``damping_ratio`` give (:func:`rig._modes.tune`).
    density : float
        The tissue's ρ (kg/m³).
    thickness : float or None
        The shell's thickness, metres; None tries :attr:`THICKNESSES` in turn.
    physics : bool
        False: the output is the blendshape animation itself.
    frequency, damping_ratio : float
        The tissue's natural frequency (Hz: what it rings at after a head motion,
        :func:`rig._modes.tune`) and its damping ratio.
    cutoff, translation_cutoff : float
        The drive's low-pass cutoffs, Hz, for the rotation and weights and for the head's
        translation (0: the raw motion).
    fixed, free : ndarray of int, optional
        Character vertices held to the animation through the shell, or let move where the
        default boundary holds them (a physics file's, :mod:`rig._physics_file`).
    cache : bool
        Read the built shell from ``$PHYSRIG_HOME/shells`` where it is there, and keep it
        there once built (:mod:`rig._shell_cache`).
    """

    #: Shell thicknesses tried in turn when none is given: a coarse or folded mesh (a face
    #: with fused lips) cannot take the thickest without inverting.
    THICKNESSES = (0.01, 0.005, 0.0025)
    #: The tissue's defaults: ringing at 8 Hz, half critically damped (softer, and the
    #: fit's noise on real footage turns tetrahedra inside out).
    FREQUENCY = 8.0
    DAMPING_RATIO = 0.5
    CUTOFF = 2.0
    TRANSLATION_CUTOFF = 0.5
    #: Tetrahedra flatter than this (:func:`rig._secondary.tet_quality`) in the neutral or in
    #: any blendshape hold their nodes to the animation: a sliver turns inside out under the
    #: least shear.
    FLAT = 0.015

    def __init__(self, rig: Rig, beta=1.0, stiffness: float | None = None, damping: float | None = None,
                 density: float = 1050.0, thickness: float | None = None, physics: bool = True,
                 frequency: float = FREQUENCY, damping_ratio: float = DAMPING_RATIO, cutoff: float = CUTOFF,
                 translation_cutoff: float = TRANSLATION_CUTOFF, fixed=None, free=None, cache: bool = True):
        self.rig = rig
        self.skin = rig.vertices_of_part(rig.skin_part)
        self.energy = PhysicalRigging(rig, beta)
        self.sim = None
        self.thickness = None
        self.left_out = 0
        self.drive = _Drive(cutoff, translation_cutoff)
        if physics:
            F = rig.faces_of_part(rig.skin_part)
            tries = (thickness,) if thickness is not None else self.THICKNESSES
            springs = {"density": density, "stiffness": stiffness, "damping": damping, "frequency": frequency,
                       "damping_ratio": damping_ratio, "kind": "vector", "weights": "fem", "flat": self.FLAT}
            self.painted = (np.zeros(0, np.int64) if fixed is None else np.asarray(fixed, np.int64),
                            np.zeros(0, np.int64) if free is None else np.asarray(free, np.int64))
            self.sim, self.thickness, self.left_out = (self._cached_build if cache else self._build)(rig, F, tries,
                                                                                                  springs)

    def _cached_build(self, rig, F, tries, springs):
        """:meth:`_build`'s result, from the shell cache (:mod:`rig._shell_cache`) where it holds it."""
        from rig import _shell_cache

        key = _shell_cache.shell_key(rig.neutral, rig.deltas, F, tries, sorted(springs.items()), *self.painted)
        found = _shell_cache.load(key)
        if isinstance(found, tuple) and len(found) == 4 and isinstance(found[0], SecondaryMotion):
            sim, thickness, left_out, self.skin = found
            return sim, thickness, left_out
        built = self._build(rig, F, tries, springs)
        _shell_cache.store(key, built + (self.skin,))
        return built

    def _build(self, rig, F, tries, springs):
        """The shell under the skin triangles ``F``, at the first thickness of ``tries`` that
        works. Triangles that fold too sharply to extrude at any thickness (fused lips, the
        seam of a closed eye: at most a tenth of them) are left out, their vertices then
        following the animation. Returns the simulation, its thickness, the count left out."""
        left_out, error = 0, None
        for h in tries:
            for _ in range(3):
                skin = np.unique(F)
                remap = np.full(rig.n_vertices, -1, dtype=np.int64)
                remap[skin] = np.arange(len(skin))
                fixed, free = (remap[v][remap[v] >= 0] for v in self.painted)  # painted skin vertices, local
                try:
                    sim = SecondaryMotion.for_surface(rig.neutral[skin], remap[F], thickness=h,
                                                      shapes=rig.neutral[skin] + rig.deltas[:, skin], fixed=fixed,
                                                      free=free, **springs)
                except TetrahedralizationError as exc:
                    error, bad = exc, getattr(exc, "faces", None)
                    if bad is None or left_out + len(bad) > 0.1 * len(rig.faces):
                        break
                    F = np.delete(F, bad, axis=0)
                    left_out += len(bad)
                    continue
                self.skin = skin
                return sim, h, left_out
        raise TetrahedralizationError(f"{error}; or run without physics (--no-physics)")

    def summary(self) -> dict:
        """The spring mesh as it ran: its k and c, the frequency and damping ratio it rings
        with, its lowest mode's frequency, the nodes it moves, and each step's iterations and
        relative residual (median and max); empty without physics."""
        if self.sim is None:
            return {}
        from rig._modes import natural, unit_eigenvalues

        m = self.sim.model
        f, zeta = natural(m)
        lowest = float(np.sqrt(m.stiffness * unit_eigenvalues(m)[0]) / (2 * np.pi))
        stats = np.array(self.sim.integrator.stats or [(0, 0.0)], dtype=np.float64)
        return {"stiffness": m.stiffness, "damping": m.damping, "frequency_hz": f, "damping_ratio": zeta,
                "lowest_mode_hz": lowest, "springs": m.kind, "free_nodes": int(m.free.sum()),
                "iterations": {"median": float(np.median(stats[:, 0])), "max": int(stats[:, 0].max())},
                "residual": {"median": float(np.median(stats[:, 1])), "max": float(stats[:, 1].max())}}

    @property
    def repaired(self) -> int:
        """Tetrahedra found inverted and repaired so far (0 without physics)."""
        return self.sim.repaired if self.sim is not None else 0

    def reset(self) -> None:
        """Forget the motion: the next :meth:`step` starts at rest (after a frame with no face)."""
        if self.sim is not None:
            self.sim.state = None
        self.drive.reset()

    def step(self, weights: np.ndarray, world_pose: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One frame.

        Parameters
        ----------
        weights : ndarray, float, (K,)
            The character's blendshape weights.
        world_pose : ndarray, float, (4, 4)
            Rig to an inertial world, metres (the head's rigid motion).
        dt : float
            Seconds since the last frame.

        Returns
        -------
        M : ndarray, float64, (n, 3)
            The output surface, rig space, metres: the energy's minimizer.
        simulated : ndarray, float64, (n, 3)
            The animation with the spring mesh's offsets.
        """
        animated = self.rig.evaluate(weights)
        if self.sim is None:
            return animated, animated
        w, pose = self.drive(weights, world_pose, dt)
        rest = self.rig.evaluate(w)[self.skin]
        simulated = animated.copy()
        simulated[self.skin] += self.sim.advance(rest, pose, dt) - rest
        M, _ = self.energy.combine(simulated)
        return M, simulated
