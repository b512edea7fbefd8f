"""Physical secondary motion of an animated surface (Kozlov et al. 2017, as docs/design.md puts it).

Each frame's rest shape is that frame's blendshape pose carried by the head's rigid motion
in world space: the springs hold its edge vectors (or, for length springs, its edge
lengths), and the boundary nodes (the layer on the skull) stand on it. The free nodes
follow by physics. A
static target is therefore reached exactly; slow expressions with a still head are
reproduced; head shakes and fast changes give lag, overshoot and jiggle that decays.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from physrig import TetrahedralizationError, UsageError
from rig._mesh import boundary_loops
from rig._integrator import SpringIntegrator, substeps_for
from rig._modes import tune
from rig._spring import SpringModel, SpringState, build_spring_model, fem_weights
from rig._tetra import TetMesh, extrude_shell, tet_volumes


def tet_quality(X: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Each tetrahedron's shape quality (M,) float32, ``6√2 |V| / l_max³``: 1 for a regular
    one, near 0 for a sliver (flat) or a needle."""
    # Coordinate columns gathered once, in float32: it runs for every blendshape of a rig.
    x, y, z = np.ascontiguousarray(np.asarray(X).T, dtype=np.float32)
    corners = [(x[T[:, i]], y[T[:, i]], z[T[:, i]]) for i in range(4)]
    longest = np.zeros(len(T), dtype=np.float32)
    for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
        d = [p - q for p, q in zip(corners[a], corners[b])]
        longest = np.maximum(longest, d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    (ax, ay, az), (bx, by, bz), (cx, cy, cz), (dx, dy, dz) = corners
    bx, by, bz, cx, cy, cz, dx, dy, dz = bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az, dx - ax, dy - ay, dz - az
    volume = np.abs((by * cz - bz * cy) * dx + (bz * cx - bx * cz) * dy + (bx * cy - by * cx) * dz) / 6.0
    return (6.0 * np.sqrt(2.0) * volume / np.maximum(longest, 1e-30) ** 1.5).astype(np.float32)


def face_boundary(mesh: TetMesh, F: np.ndarray, thin: float = 0.5, flat: float = 0.0,
                  shapes: np.ndarray | None = None) -> np.ndarray:
    """The kinematic nodes of a face shell, (N,) bool.

    The innermost layer (it rests on the skull); the surface's open edges (the neck
    cut, which in a body goes on into the torso and must not flap); the surface vertices
    where the shell had to be thinned below ``thin`` of its thickness (lips, eyelids,
    nostrils, ears); and the nodes of tetrahedra of quality below ``flat``
    (:func:`tet_quality`) on the mesh or on any of the surfaces ``shapes`` (k, n, 3: the
    blendshape poses the rest shape takes; the chin's tetrahedra flatten as the jaw opens):
    a flat tetrahedron turns inside out under the least shear, so those follow the animation.
    """
    mask = mesh.layer == mesh.layer.max()
    loops = boundary_loops(F)
    if loops:
        mask[np.concatenate(loops)] = True
    mask[np.flatnonzero(mesh.depth < thin * mesh.depth.max())] = True
    if flat:
        T = mesh.T[~mask[mesh.T].all(axis=1)]  # those with a node still free
        worst = tet_quality(mesh.X, T)
        for surface in () if shapes is None else shapes:
            worst = np.minimum(worst, tet_quality(mesh.rest_positions(surface), T))
        mask[np.unique(T[worst < flat])] = True
    return mask


def paint_boundary(mesh: TetMesh, boundary: np.ndarray, fixed=None, free=None) -> np.ndarray:
    """``boundary`` (N,) bool edited in place by painted surface vertices (a physics file's):
    a ``fixed`` vertex's whole column of nodes is held, a ``free`` one's column but the
    innermost layer (which rests on the skull or the body) let go. Returns it."""
    column = np.arange(mesh.layer.max() + 1)[:, None] * mesh.n_surface  # a vertex's nodes, surface inward
    if free is not None and len(free):
        boundary[(column[:-1] + np.asarray(free)).ravel()] = False
    if fixed is not None and len(fixed):
        boundary[(column + np.asarray(fixed)).ravel()] = True
    return boundary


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
    omega_h : float or None
        The most a step may advance the tissue's ringing (:func:`rig._modes.natural`), in
        radians (ω h): each frame takes as many substeps as that needs
        (:func:`rig._integrator.substeps_for`). None: the integrator's own substeps.
    """

    #: The default bound on ω h.
    OMEGA_H = 0.35

    def __init__(self, mesh: TetMesh, model: SpringModel, integrator: SpringIntegrator,
                 omega_h: float | None = OMEGA_H):
        self.mesh = mesh
        self.model = model
        self.integrator = integrator
        self.state: SpringState | None = None
        self.omega_h = omega_h
        self._omega = None  # the tissue's ringing, rad/s, once needed
        self._targets = None
        self._rest = None  # rest lengths (length springs) or rest vectors (vector springs)
        #: Tetrahedra found inverted and repaired, over the run (see :meth:`advance`).
        self.repaired = 0
        # Only tetrahedra with a free node can turn inside out (the others are their rest
        # shape); their corners kept column by column (Fortran order: ``T.T`` contiguous,
        # which makes the volumes' gathers faster).
        self._checked = np.asfortranarray(mesh.T[model.free[mesh.T].any(axis=1)])
        self._volume = np.abs(tet_volumes(mesh.X, self._checked)).astype(np.float32)

    @classmethod
    def for_surface(cls, V: np.ndarray, F: np.ndarray, thickness: float = 0.01, layers: int = 1,
                    density: float = 1050.0, stiffness: float | None = None, damping: float | None = None,
                    boundary: np.ndarray | None = None, substeps: int = 1, kind: str = "vector",
                    frequency: float | None = 8.0, damping_ratio: float | None = 0.5, weights: str = "fem",
                    flat: float = 0.015, shapes: np.ndarray | None = None, fixed: np.ndarray | None = None,
                    free: np.ndarray | None = None, **integrator) -> "SecondaryMotion":
        """A shell under the surface ``V`` (n, 3), ``F`` (m, 3); boundary default :func:`face_boundary`.

        ``kind`` is the springs' (:class:`SpringModel`), ``weights`` their shares of ``k``:
        ``"equal"`` (the paper's) or ``"fem"`` (:func:`fem_weights`). The stiffness is
        ``stiffness`` or, when that is None, what rings the lowest mode at ``frequency``
        (Hz); the damping ``damping`` or, when None, what gives it ``damping_ratio``
        (:func:`rig._modes.tune`). ``flat``, ``shapes``: :func:`face_boundary`'s. ``fixed``, ``free``:
        surface vertices held to the animation through the shell, or let move where the
        boundary would hold them (all but the innermost layer). ``integrator``:
        :class:`SpringIntegrator`'s options."""
        mesh = extrude_shell(V, F, thickness, layers)
        if boundary is None:
            boundary = face_boundary(mesh, F, flat=flat, shapes=shapes)
        paint_boundary(mesh, boundary, fixed, free)
        if np.all(boundary):
            raise TetrahedralizationError(
                f"a shell {thickness:g} m thick holds every node of its {len(mesh.X)} (none is left free to move: "
                "the surface is too small or too folded for it); use a thinner --thickness")
        model = build_spring_model(mesh, density, 1.0 if stiffness is None else stiffness,
                                   0.0 if damping is None else damping, boundary, kind=kind)
        if weights == "fem":
            model = replace(model, weight=fem_weights(mesh, model.springs))
        elif weights != "equal":
            raise UsageError(f"spring weights must be 'equal' or 'fem', found {weights!r}")
        if stiffness is None or damping is None:
            model = tune(model, frequency if stiffness is None else None, damping_ratio if damping is None else None)
        return cls(mesh, model, SpringIntegrator(model, substeps, **integrator))

    def _frame(self, surface: np.ndarray, pose: np.ndarray):
        """The frame's rest shape (N, 3, rig space), the boundary's targets (world; None for
        vector springs, whose boundary stands on their rest) and the springs' rest: lengths,
        or the rest shape turned with the head into the world."""
        rest = self.mesh.rest_positions(np.asarray(surface, dtype=np.float64))
        if self.model.kind == "vector":
            return rest, None, _apply(pose, rest)
        return rest, _apply(pose, rest[self.model.boundary]), self.integrator.rest_lengths(rest)

    def _repair(self, rest: np.ndarray, pose: np.ndarray) -> None:
        """The last resort: put the free nodes of inverted tetrahedra back at the frame's rest
        shape (``rest``, rig space, placed by ``pose``), at rest, and count them. Length
        springs have no preference between a tetrahedron and its mirror image (a sudden stop
        can turn one inside out, and it would stay so); vector springs resist it, so with
        them this should find nothing."""
        # Inverted relative to the frame's own rest shape, where that is clearly not flat (the
        # blendshape pose may fold a thin tetrahedron: then that is its rest, and one passing
        # through flat is on its way, not broken). A rigid pose changes no volume, and the
        # tetrahedra are built positive: only those now flat or inverted need their rest's.
        T = self._checked
        current = tet_volumes(self.state.x, T, np.float32)
        near = np.flatnonzero(current < 0.25 * self._volume)
        if not len(near):
            return
        rest_volume = tet_volumes(rest, T[near])
        bad = (np.abs(rest_volume) > 0.25 * self._volume[near]) & (current[near] * np.sign(rest_volume) < 0)
        flipped = near[bad]
        if not len(flipped):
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
        self.repaired += len(flipped)

    def reset(self, surface: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
        """Start at rest on ``surface`` (n, 3, rig space) under ``pose`` (4, 4); returns ``surface``."""
        pose = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
        rest, self._targets, self._rest = self._frame(surface, pose)
        self.state = SpringState(_apply(pose, rest), np.zeros_like(rest))
        if self.model.kind == "vector":
            self.state.rest, self.state.bound_on_rest = self._rest, True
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
        if self.omega_h:
            if self._omega is None:
                from rig._modes import natural

                self._omega = 2 * np.pi * natural(self.model)[0]
            self.integrator.substeps = substeps_for(self._omega, dt, self.omega_h)
        rest, targets, spring_rest = self._frame(surface, pose)
        if self.model.kind == "vector":  # the boundary on the rest shape: no targets
            self.integrator.step(self.state, self.state, dt, rest=spring_rest)
        else:
            self.integrator.step(self.state, self.state, dt, targets=targets, rest_length=spring_rest,
                                 targets_from=self._targets, rest_length_from=self._rest)
        self._targets, self._rest = targets, spring_rest
        self._repair(rest, pose)
        x = self.state.x[: self.mesh.n_surface]
        inv = np.linalg.inv(pose)
        return _apply(inv, x)
