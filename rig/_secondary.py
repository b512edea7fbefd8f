"""Physical secondary motion of an animated surface (Kozlov et al. 2017, as docs/design.md puts it).

Each frame's rest shape is that frame's blendshape pose: the spring rest lengths are
measured on it, and the boundary nodes (the layer on the skull) are placed on it and
carried by the head's rigid motion in world space. The free nodes follow by physics. A
static target is therefore reached exactly; slow expressions with a still head are
reproduced; head shakes and fast changes give lag, overshoot and jiggle that decays.
"""

from __future__ import annotations

import numpy as np

from rig._mesh import boundary_loops
from rig._spring import SpringIntegrator, SpringModel, SpringState, build_spring_model
from rig._tetra import TetMesh, extrude_shell, tet_volumes


def face_boundary(mesh: TetMesh, F: np.ndarray, thin: float = 0.5) -> np.ndarray:
    """The kinematic nodes of a face shell, (N,) bool.

    The innermost layer (it rests on the skull); the surface's open edges (the neck
    cut, which in a body goes on into the torso and must not flap); and the surface
    vertices where the shell had to be thinned below ``thin`` of its thickness (lips,
    eyelids, nostrils, ears): there the tetrahedra are nearly flat, and edge springs
    alone cannot keep flat tetrahedra from flipping, so those follow the animation.
    """
    mask = mesh.layer == mesh.layer.max()
    loops = boundary_loops(F)
    if loops:
        mask[np.concatenate(loops)] = True
    mask[np.flatnonzero(mesh.depth < thin * mesh.depth.max())] = True
    return mask


def _apply(pose: np.ndarray, X: np.ndarray) -> np.ndarray:
    return X @ pose[:3, :3].T + pose[:3, 3]


class SecondaryMotion:
    """Drives a spring mesh with an animation: rest shapes per frame plus a rigid head pose.

    Parameters
    ----------
    mesh : TetMesh
        Built on the animated surface (its first ``n`` nodes are the surface vertices).
    model : SpringModel
    integrator : SpringIntegrator
    """

    def __init__(self, mesh: TetMesh, model: SpringModel, integrator: SpringIntegrator):
        self.mesh = mesh
        self.model = model
        self.integrator = integrator
        self.state: SpringState | None = None
        self._targets = None
        self._rest_length = None
        #: Tetrahedra found inverted and repaired, over the run (see :meth:`advance`).
        self.repaired = 0
        # Only tetrahedra with a free node can turn inside out (the others are their rest
        # shape); their corners kept column by column (Fortran order: ``T.T`` contiguous,
        # which makes the volumes' gathers faster).
        self._checked = np.asfortranarray(mesh.T[model.free[mesh.T].any(axis=1)])
        self._volume = np.abs(tet_volumes(mesh.X, self._checked))

    @classmethod
    def for_surface(cls, V: np.ndarray, F: np.ndarray, thickness: float = 0.01, layers: int = 1,
                    density: float = 1050.0, stiffness: float = 10.0, damping: float = 0.02,
                    boundary: np.ndarray | None = None, substeps: int = 1, iterations: int = 2) -> "SecondaryMotion":
        """A shell under the surface ``V`` (n, 3), ``F`` (m, 3); boundary default :func:`face_boundary`."""
        mesh = extrude_shell(V, F, thickness, layers)
        model = build_spring_model(mesh, density, stiffness, damping,
                                   face_boundary(mesh, F) if boundary is None else boundary)
        return cls(mesh, model, SpringIntegrator(model, substeps, iterations))

    def _frame(self, surface: np.ndarray, pose: np.ndarray):
        rest = self.mesh.rest_positions(np.asarray(surface, dtype=np.float64))
        targets = _apply(pose, rest[self.model.boundary])
        return rest, targets, self.integrator.rest_lengths(rest)

    def _repair(self, rest: np.ndarray, pose: np.ndarray) -> None:
        """Edge springs alone have no preference between a tetrahedron and its mirror image:
        one turned inside out (a sudden stop can do it) would stay so. Put the free nodes of
        inverted tetrahedra back at the frame's rest shape (``rest``, rig space, placed by
        ``pose``), at rest."""
        # Inverted relative to the frame's own rest shape, where that is clearly not flat (the
        # blendshape pose may fold a thin tetrahedron: then that is its rest, and one passing
        # through flat is on its way, not broken). A rigid pose changes no volume: the rest
        # shape's are taken in rig space.
        T = self._checked
        rest_volume = tet_volumes(rest, T)
        clear = np.abs(rest_volume) > 0.25 * self._volume
        flipped = clear & (tet_volumes(self.state.x, T) * np.sign(rest_volume) < 0)
        if not flipped.any():
            return
        nodes = np.unique(T[flipped])
        nodes = nodes[~self.model.boundary[nodes]]
        placed = _apply(pose, rest[nodes])
        st = self.state
        st.x[nodes] = placed
        st.v[nodes] = 0.0
        if st.x_prev is not None:
            st.x_prev[nodes] = placed
            st.v_prev[nodes] = 0.0
        self.repaired += int(flipped.sum())

    def reset(self, surface: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
        """Start at rest on ``surface`` (n, 3, rig space) under ``pose`` (4, 4); returns ``surface``."""
        pose = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
        rest, self._targets, self._rest_length = self._frame(surface, pose)
        self.state = SpringState(_apply(pose, rest), np.zeros_like(rest))
        return np.asarray(surface, dtype=np.float64).copy()

    def advance(self, surface: np.ndarray, pose: np.ndarray | None, dt: float) -> np.ndarray:
        """Simulate one frame of ``dt`` seconds towards the frame's rest shape and pose.

        Parameters
        ----------
        surface : ndarray, (n, 3)
            This frame's blendshape pose, rig space, metres.
        pose : ndarray, (4, 4) or None
            Rig space to world space (the head's rigid motion).
        dt : float
            The frame's duration, seconds (from the video's timestamps).

        Returns
        -------
        ndarray, float64, (n, 3)
            The simulated surface, ``M_spring``, in rig space.

        Tetrahedra that a step turns inside out are repaired (their free nodes put back
        at rest on this frame's shape; counted in :attr:`repaired`).
        """
        pose = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
        if self.state is None:
            return self.reset(surface, pose)
        rest, targets, rest_length = self._frame(surface, pose)
        self.integrator.step(self.state, self.state, dt, targets=targets, rest_length=rest_length,
                             targets_from=self._targets, rest_length_from=self._rest_length)
        self._targets, self._rest_length = targets, rest_length
        self._repair(rest, pose)
        x = self.state.x[: self.mesh.n_surface]
        inv = np.linalg.inv(pose)
        return _apply(inv, x)
