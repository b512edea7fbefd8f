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


class PhysicsLayer:
    """The spring mesh under a character's skin and the physical-rigging energy.

    Parameters
    ----------
    rig : Rig
        The character.
    beta : float, str or ndarray
        The energy's β (:func:`rig.beta_map`).
    stiffness, damping, density : float
        The springs' k (N/m) and c (N·s/m), the tissue's ρ (kg/m³).
    thickness : float or None
        The shell's thickness, metres; None tries :attr:`THICKNESSES` in turn.
    physics : bool
        False: the output is the blendshape animation itself.
    """

    #: Shell thicknesses tried in turn when none is given: a coarse or folded mesh (a face
    #: with fused lips) cannot take the thickest without inverting.
    THICKNESSES = (0.01, 0.005, 0.0025)

    def __init__(self, rig: Rig, beta=1.0, stiffness: float = 10.0, damping: float = 0.02, density: float = 1050.0,
                 thickness: float | None = None, physics: bool = True):
        self.rig = rig
        self.skin = rig.vertices_of_part(rig.skin_part)
        self.energy = PhysicalRigging(rig, beta)
        self.sim = None
        self.thickness = None
        self.left_out = 0
        if physics:
            F = rig.faces[rig.face_part == rig.part_names.index(rig.skin_part)]
            tries = (thickness,) if thickness is not None else self.THICKNESSES
            self.sim, self.thickness, self.left_out = self._build(rig, F, tries, density, stiffness, damping)

    def _build(self, rig, F, tries, density, stiffness, damping):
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
                try:
                    sim = SecondaryMotion.for_surface(rig.neutral[skin], remap[F], thickness=h, density=density,
                                                      stiffness=stiffness, damping=damping)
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

    @property
    def repaired(self) -> int:
        """Tetrahedra found inverted and repaired so far (0 without physics)."""
        return self.sim.repaired if self.sim is not None else 0

    def reset(self) -> None:
        """Forget the motion: the next :meth:`step` starts at rest (after a frame with no face)."""
        if self.sim is not None:
            self.sim.state = None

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
            The spring mesh's surface alone.
        """
        animated = self.rig.evaluate(weights)
        if self.sim is None:
            return animated, animated
        simulated = animated.copy()
        simulated[self.skin] = self.sim.advance(animated[self.skin], world_pose, dt)
        M, _ = self.energy.combine(simulated)
        return M, simulated
