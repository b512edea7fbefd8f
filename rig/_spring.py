"""The spring mesh (Platt & Badler 1981, as Dinghuang Ji's *Physical based Rigging* builds
it): what is fixed (:class:`SpringModel`) and what steps (:class:`SpringState`), in NVIDIA
Warp's ``warp.sim`` split; ``rig._integrator`` advances one by the video's frame time.

Every node of a tetrahedral mesh is a particle, every tetrahedron edge a spring. A
tetrahedron's mass ``ρ·V`` is shared evenly by its four nodes; all springs share one
stiffness ``k`` and damping ``c``. Boundary nodes follow prescribed positions; the rest
are free. A spring is one of two kinds (``SpringModel.kind``):

- ``"length"``, the paper's: it holds its rest length, ``E = k/2 (|x_i - x_j| - r)²``, and
  lets its direction turn freely (rotation-invariant, non-linear);
- ``"vector"``: it holds its rest edge vector ``p = r_i - r_j`` of a rest shape ``r`` that
  the caller turns with the body (the head's pose, for a face),
  ``E = k/2 |x_i - x_j - p|²``: for the small
  offsets of secondary motion from an animated rest shape, a linear spring network
  co-rotated with the head. Its energy is quadratic, so each implicit step is one linear
  solve, exact; and an edge resists turning as much as stretching, so a tetrahedron
  cannot pass through flat without its edges reversing against their springs.

Damping is a dashpot along each spring (``length``: rigid rotation is not damped) or on
each edge vector's departure from its moving rest vector (``vector``: the same, as the
rest vectors turn with the body).
"""

from __future__ import annotations

import copy
import functools
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from physrig import TetrahedralizationError, UsageError
from rig._tetra import TetMesh, tet_edges, tet_volumes


@dataclass(frozen=True)
class SpringModel:
    """What does not change while simulating.

    Attributes
    ----------
    X : ndarray, float64, (N, 3)
        Rest positions of the nodes, metres.
    springs : ndarray, int64, (S, 2)
        Node pairs ``(i, j)``, ``i < j``: the tetrahedron edges.
    rest_length : ndarray, float64, (S,)
        Spring lengths at ``X``, metres.
    mass : ndarray, float64, (N,)
        Node masses, kg: a quarter of ``ρ·V`` of each incident tetrahedron.
    stiffness : float
        ``k``, N/m, every spring.
    damping : float
        ``c``, N·s/m, every spring's dashpot (along the spring).
    boundary : ndarray, bool, (N,)
        Nodes that follow prescribed positions.
    gravity : ndarray, float64, (3,)
        m/s².
    kind : {"length", "vector"}
        The springs' kind (see the module's notes).
    weight : ndarray, float64, (S,) or None
        Each spring's share of the stiffness and damping: spring s has ``k w_s`` and
        ``c w_s`` (None: 1, the paper's common coefficients).
    """

    X: np.ndarray
    springs: np.ndarray
    rest_length: np.ndarray
    mass: np.ndarray
    stiffness: float
    damping: float
    boundary: np.ndarray
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: str = "length"
    weight: np.ndarray | None = None

    @property
    def weights(self) -> np.ndarray:
        """(S,) each spring's share of ``k`` and ``c``."""
        return np.ones(len(self.springs)) if self.weight is None else self.weight

    @property
    def free(self) -> np.ndarray:
        return ~self.boundary

    @functools.cached_property
    def incidence(self) -> sp.csr_matrix:
        """(S, N) sparse: row s is ``e_i - e_j`` for spring ``(i, j)``, so ``incidence @ x`` gives the spring vectors."""
        S = len(self.springs)
        rows = np.r_[np.arange(S), np.arange(S)]
        return sp.csr_matrix((np.r_[np.ones(S), -np.ones(S)], (rows, self.springs.T.ravel())), shape=(S, len(self.X)))

    def spring_lengths(self, x: np.ndarray) -> np.ndarray:
        """Lengths ``|x_i - x_j|`` of every spring, (S,)."""
        e = self.incidence @ x
        return np.sqrt(np.einsum("ij,ij->i", e, e))

    def energy(self, state: "SpringState", rest: np.ndarray | None = None) -> tuple[float, float]:
        """Kinetic and elastic energy of ``state``, joules (gravity's potential not included);
        ``vector`` springs against the rest shape ``rest`` (N, 3), default ``X``."""
        kinetic = 0.5 * float(np.sum(self.mass[:, None] * state.v ** 2))
        if self.kind == "vector":
            d = self.incidence @ (state.x - (self.X if rest is None else rest))
            return kinetic, 0.5 * self.stiffness * float(self.weights @ np.sum(d * d, axis=1))
        stretch = self.spring_lengths(state.x) - self.rest_length
        return kinetic, 0.5 * self.stiffness * float(self.weights @ (stretch * stretch))


@dataclass
class SpringState:
    """Positions ``x`` (N, 3) and velocities ``v`` (N, 3) of the nodes, metres and m/s.

    ``x_prev`` and ``v_prev`` hold the previous step's, which BDF2 needs (None before
    the first step, which is then an implicit-Euler step); ``rest`` and ``rest_prev`` the
    ``vector`` springs' rest shape (N, 3) at this step and a substep before (None while the
    boundary stands on the rest); ``rest_jet`` where the next frame's rest curve starts
    (:class:`rig._integrator.RestCurve`).
    ``bound_on_rest`` says that the boundary nodes stand on ``rest`` (and stood on
    ``rest_prev``): then a step given no targets keeps them on the rest shape, and moves
    the free nodes alone.
    """

    x: np.ndarray
    v: np.ndarray
    x_prev: np.ndarray | None = None
    v_prev: np.ndarray | None = None
    rest: np.ndarray | None = None
    rest_prev: np.ndarray | None = None
    bound_on_rest: bool = False
    rest_jet: object | None = None

    @classmethod
    def at_rest(cls, model: SpringModel) -> "SpringState":
        return cls(model.X.copy(), np.zeros_like(model.X))

    def copy(self) -> "SpringState":
        keep = lambda a: None if a is None else a.copy()  # noqa: E731
        return SpringState(self.x.copy(), self.v.copy(), keep(self.x_prev), keep(self.v_prev), keep(self.rest),
                           keep(self.rest_prev), self.bound_on_rest,
                           copy.deepcopy(self.rest_jet))


def node_masses(X: np.ndarray, T: np.ndarray, density: float) -> np.ndarray:
    """``ρ·V`` of each tetrahedron shared evenly by its four nodes, (N,) kg."""
    vol = tet_volumes(X, T)
    mass = np.zeros(len(X))
    np.add.at(mass, T.ravel(), np.repeat(density * vol / 4.0, 4))
    return mass


def build_spring_model(mesh: TetMesh, density: float = 1050.0, stiffness: float = 10.0, damping: float = 0.02,
                       boundary: np.ndarray | None = None, gravity=(0.0, 0.0, 0.0), kind: str = "length") -> SpringModel:
    """The spring mesh of a tetrahedral mesh.

    Parameters
    ----------
    mesh : TetMesh
    density : float
        ρ, kg/m³ (soft tissue: about 1050).
    stiffness : float
        k of every spring, N/m.
    damping : float
        c of every spring, N·s/m (0: undamped).
    boundary : array of int or bool, optional
        Boundary nodes (indices, or a mask over the N nodes). Default: the innermost
        shell layer, where the face rests on the skull.
    gravity : 3 floats
        m/s²; zero by default (the face's rest shape is the animation's).
    kind : {"length", "vector"}
        The springs' kind (see the module's notes).
    """
    if not density > 0:
        raise UsageError(f"density must be positive, found {density}")
    if not stiffness > 0:
        raise UsageError(f"stiffness must be positive, found {stiffness}")
    if not damping >= 0:
        raise UsageError(f"damping must be zero or positive, found {damping}")
    if kind not in ("length", "vector"):
        raise UsageError(f"springs must be 'length' or 'vector', found {kind!r}")
    N = len(mesh.X)
    if boundary is None:
        mask = mesh.layer == mesh.layer.max()
    else:
        b = np.asarray(boundary)
        if b.dtype == bool:
            if b.shape != (N,):
                raise UsageError(f"a boundary mask must have one entry per node ({N}), found {b.shape}")
            mask = b.copy()
        else:
            b = b.astype(np.int64).ravel()
            if len(b) and (b.min() < 0 or b.max() >= N):
                raise UsageError(f"boundary node indices must lie in [0, {N}), found [{b.min()}, {b.max()}]")
            mask = np.zeros(N, dtype=bool)
            mask[b] = True
    if not mask.any():
        warnings.warn("the spring mesh has no boundary nodes: the body is free"
                      + (" and will fall under gravity" if np.any(gravity) else ""), stacklevel=2)
    springs = tet_edges(mesh.T)
    X = mesh.X.copy()
    rest = np.linalg.norm(X[springs[:, 0]] - X[springs[:, 1]], axis=1)
    if (rest <= 1e-12).any():
        raise TetrahedralizationError("the tetrahedral mesh has coincident nodes (zero-length springs)")
    return SpringModel(X, springs, rest, node_masses(X, mesh.T, density), float(stiffness), float(damping), mask,
                       np.asarray(gravity, dtype=np.float64), kind)


def fem_weights(mesh: TetMesh, springs: np.ndarray) -> np.ndarray:
    """Spring shares (S,), mean 1, that make the ``vector`` springs' energy the linear finite
    elements' of a uniform material, ``Σ_t V_t |∇u|²`` over the tetrahedra (``u`` the nodes'
    offsets, piecewise linear): edge (i, j) weighs ``-Σ_t V_t ∇φ_i·∇φ_j`` over its
    tetrahedra (the 3-D cotangent weights). Unlike equal springs, the mesh's coarse regions
    are then no heavier or softer than its fine ones, and a flat tetrahedron is stiff
    against flattening further (its gradients are large), so it does not turn inside out."""
    X, T = mesh.X, mesh.T
    D = np.stack([X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]], X[T[:, 3]] - X[T[:, 0]]], axis=1)  # (M, 3, 3) rows
    volume = np.abs(np.linalg.det(D)) / 6.0
    ok = volume > 0
    grads = np.zeros((len(T), 4, 3))
    grads[ok, 1:] = np.linalg.inv(D[ok]).transpose(0, 2, 1)  # ∇φ_1..3: the rows of D⁻ᵀ
    grads[:, 0] = -grads[:, 1:].sum(axis=1)
    N = len(X)
    spring_key = springs[:, 0] * N + springs[:, 1]
    order = np.argsort(spring_key)
    w = np.zeros(len(springs))
    for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
        i, j = np.minimum(T[:, a], T[:, b]), np.maximum(T[:, a], T[:, b])
        index = order[np.searchsorted(spring_key[order], i * N + j)]
        np.add.at(w, index, -volume * np.einsum("ij,ij->i", grads[:, a], grads[:, b]))
    return w / w.mean()
