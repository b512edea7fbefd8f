"""The spring mesh (Platt & Badler 1981, as Dinghuang Ji's *Physical based Rigging* builds it)
and its implicit integrator.

Every node of a tetrahedral mesh is a particle, every tetrahedron edge a spring. A
tetrahedron's mass ``ρ·V`` is shared evenly by its four nodes; all springs share one
stiffness ``k`` and damping ``c``. Boundary nodes follow prescribed positions; the rest
are free.

What is fixed is a :class:`SpringModel`; what steps is a :class:`SpringState`; the
:class:`SpringIntegrator` advances one by the video's frame time (NVIDIA Warp's
``warp.sim`` split). Integration is implicit, solved by local/global iterations (Liu,
Bargteil, O'Brien, Kavan 2013): with ``E(x) = k/2 Σ (|x_i - x_j| - r)^2``, each
iteration projects every spring onto its rest length (local) and solves

    (M/h'² + (k + c/h') L) x = M y / h'² + k Gᵀd + (c/h') L x̂ + (c/h') Σ a_s (I - u_s u_sᵀ) Δe_s

(global; ``L`` the graph Laplacian of the springs, ``Δe_s`` a spring's change since
``x̂``), whose matrix depends only on the masses, ``k``, ``c``, the step and the
connectivity: it is factored once and each iteration is a back-substitution.

Two schemes share that form. Implicit Euler: ``h' = h``, ``x̂ = x_n``,
``y = x_n + h v_n + h² a_ext``. BDF2 (the default): ``h' = 2h/3``,
``x̂ = (4 x_n - x_{n-1})/3``, ``y = x̂ + h'(4 v_n - v_{n-1})/3 + h'² a_ext``, and
``v_{n+1} = (x_{n+1} - x̂)/h'``. Both are A-stable; implicit Euler's numerical damping
grows like ``ω² h``, which at a video's frame time would smother the very jiggle this
is for, while BDF2's grows like ``ω⁴ h³``. Damping acts along the
springs only (a dashpot per spring): the isotropic part is implicit in the matrix, the
part across each spring is taken back on the right-hand side from the current iterate,
so rigid rotation is not damped.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from physrig import SimulationError, TetrahedralizationError, UsageError
from rig._tetra import TetMesh, tet_edges, tet_volumes

try:  # a sparse Cholesky factor back-substitutes faster than SuperLU's LU
    from cholespy import CholeskySolverD, MatrixType
except ImportError:  # pragma: no cover - cholespy is a dependency; SuperLU is the fallback
    CholeskySolverD = None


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
    """

    X: np.ndarray
    springs: np.ndarray
    rest_length: np.ndarray
    mass: np.ndarray
    stiffness: float
    damping: float
    boundary: np.ndarray
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))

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

    def energy(self, state: "SpringState") -> tuple[float, float]:
        """Kinetic and elastic energy of ``state``, joules (gravity's potential not included)."""
        kinetic = 0.5 * float(np.sum(self.mass[:, None] * state.v ** 2))
        stretch = self.spring_lengths(state.x) - self.rest_length
        return kinetic, 0.5 * self.stiffness * float(stretch @ stretch)


@dataclass
class SpringState:
    """Positions ``x`` (N, 3) and velocities ``v`` (N, 3) of the nodes, metres and m/s.

    ``x_prev`` and ``v_prev`` hold the previous step's, which BDF2 needs (None before
    the first step, which is then an implicit-Euler step).
    """

    x: np.ndarray
    v: np.ndarray
    x_prev: np.ndarray | None = None
    v_prev: np.ndarray | None = None

    @classmethod
    def at_rest(cls, model: SpringModel) -> "SpringState":
        return cls(model.X.copy(), np.zeros_like(model.X))

    def copy(self) -> "SpringState":
        keep = lambda a: None if a is None else a.copy()  # noqa: E731
        return SpringState(self.x.copy(), self.v.copy(), keep(self.x_prev), keep(self.v_prev))


def node_masses(X: np.ndarray, T: np.ndarray, density: float) -> np.ndarray:
    """``ρ·V`` of each tetrahedron shared evenly by its four nodes, (N,) kg."""
    vol = tet_volumes(X, T)
    mass = np.zeros(len(X))
    np.add.at(mass, T.ravel(), np.repeat(density * vol / 4.0, 4))
    return mass


def build_spring_model(mesh: TetMesh, density: float = 1050.0, stiffness: float = 10.0, damping: float = 0.02,
                       boundary: np.ndarray | None = None, gravity=(0.0, 0.0, 0.0)) -> SpringModel:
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
    """
    if not density > 0:
        raise UsageError(f"density must be positive, found {density}")
    if not stiffness > 0:
        raise UsageError(f"stiffness must be positive, found {stiffness}")
    if not damping >= 0:
        raise UsageError(f"damping must be zero or positive, found {damping}")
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
                       np.asarray(gravity, dtype=np.float64))


class _Factor:
    """A factored SPD matrix; ``solve(B)`` for (n, k) right-hand sides."""

    def __init__(self, A: sp.csr_matrix):
        self.n = A.shape[0]
        if CholeskySolverD is not None:
            coo = A.tocoo()
            self._chol = CholeskySolverD(self.n, coo.row.astype(np.int32), coo.col.astype(np.int32),
                                         coo.data.astype(np.float64), MatrixType.COO)
            self._lu = None
        else:
            from scipy.sparse.linalg import splu

            self._chol = None
            self._lu = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")

    def solve(self, B: np.ndarray) -> np.ndarray:
        B = np.ascontiguousarray(B, dtype=np.float64)
        if self._chol is None:
            return self._lu.solve(B)
        out = np.empty_like(B)
        self._chol.solve(B, out)
        return out


def _rigid_fit(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation taking points ``P`` (n, 3) to ``Q`` (Kabsch)."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    U, _, Wt = np.linalg.svd((P - cp).T @ (Q - cq))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Wt.T @ U.T))])
    R = Wt.T @ D @ U.T
    return R, cq - R @ cp


class SpringIntegrator:
    """Implicit local/global steps for a :class:`SpringModel`: BDF2 by default, implicit
    Euler as an option (the module's notes).

    The system matrix for a step ``h`` is built and factored once and kept (one per
    distinct ``h``); each iteration costs one local projection of the springs and one
    back-substitution.

    A new term of the local/global solve (a volume or strain constraint, as in Bouaziz et
    al. 2014's projective dynamics) adds its constant weight matrix to :meth:`_system` and
    its projection's right-hand side to :meth:`_local`: the global step solves the system
    with the sum of the terms' right-hand sides.

    Parameters
    ----------
    model : SpringModel
    substeps : int
        Steps per call of :meth:`step` (a fixed count per frame).
    iterations : int
        Local/global iterations per step.
    scheme : {"bdf2", "euler"}
        The implicit scheme (see the module's notes).
    """

    #: How the constant system matrix is prepared for repeated solves (a sparse Cholesky).
    factorize = _Factor

    def __init__(self, model: SpringModel, substeps: int = 1, iterations: int = 3, scheme: str = "bdf2"):
        if substeps < 1 or iterations < 1:
            raise UsageError("substeps and iterations must be at least 1")
        if scheme not in ("bdf2", "euler"):
            raise UsageError(f"scheme must be 'bdf2' or 'euler', found {scheme!r}")
        self.scheme = scheme
        self.model = model
        self.substeps = int(substeps)
        self.iterations = int(iterations)
        self._free = np.flatnonzero(model.free)
        self._bound = np.flatnonzero(model.boundary)
        # Only springs with a free end act on the unknowns: the local step skips the others.
        self._active = np.flatnonzero(model.free[model.springs].any(axis=1))
        # G: the active springs' incidence; the springs' graph Laplacian is L = Gᵀ G
        # (boundary-boundary springs add nothing to the free rows, so leaving them out
        # changes none of the equations solved).
        self._G = model.incidence[self._active]
        self._GT_free = self._G.T.tocsr()[self._free]
        self._L = (self._G.T @ self._G).tocsr()
        self._L_free = self._L[self._free]
        self._factors: dict[float, tuple[_Factor, sp.csr_matrix]] = {}

    def _system(self, h: float) -> tuple[_Factor, sp.csr_matrix]:
        """The factored free-free block of ``M/h² + (k + c/h) L`` and its free-boundary block."""
        key = round(h, 15)
        if key not in self._factors:
            m = self.model
            A = (sp.diags(m.mass / h ** 2) + (m.stiffness + m.damping / h) * self._L).tocsr()
            rows = A[self._free]
            self._factors[key] = (self.factorize(rows[:, self._free]), rows[:, self._bound].tocsr())
        return self._factors[key]

    def _spring_vectors(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The active springs' vectors ``x_i - x_j`` (S', 3) and lengths (S',)."""
        e = self._G @ x
        return e, np.sqrt(np.einsum("ij,ij->i", e, e))

    def _objective(self, x, springs, y, kr, he) -> float:
        """The implicit step's energy: inertia ``|x - y|²_M / 2h'²`` plus the springs'."""
        free = self._free
        d = x[free] - y[free]
        stretch = springs[1] - kr / self.model.stiffness
        inertia = float(np.einsum("i,ij,ij->", self.model.mass[free], d, d)) / (2 * he ** 2)
        return inertia + 0.5 * self.model.stiffness * float(stretch @ stretch)

    def _initial_guess(self, x, y, b_from, b_to, kr, he):
        """Where the local/global iterations start, with its spring vectors: the inertial
        prediction ``y``, or the nodes carried rigidly with the boundary's motion over the
        step, whichever has the lower step energy.

        Local/global iterations turn a large rotation into the springs only slowly, so a
        few of them starting from ``y`` would leave stiff tissue lagging a turning head
        by an iteration artefact, not by its inertia; the iterations converge to the
        same step either way.
        """
        guess = y.copy()
        guess[self._bound] = b_to
        springs = self._spring_vectors(guess)
        if len(self._bound) < 3 or np.abs(b_to - b_from).max() < 1e-12:
            return guess, springs
        every = max(1, len(b_from) // 256)  # a rigid motion is fixed by a few hundred points
        R, t = _rigid_fit(b_from[::every], b_to[::every])
        carried = x @ R.T + t
        carried[self._bound] = b_to
        carried_springs = self._spring_vectors(carried)
        if self._objective(carried, carried_springs, y, kr, he) < self._objective(guess, springs, y, kr, he):
            return carried, carried_springs
        return guess, springs

    def _local(self, springs: tuple[np.ndarray, np.ndarray], e_n: np.ndarray, kr: np.ndarray, ch: float) -> np.ndarray:
        """The local step's right-hand side (free nodes, 3): each spring projected onto its
        rest length, ``Gᵀ (k r/|e| + c/h' (e_n·e)/|e|²) e``, from the springs' vectors and
        lengths ``springs`` at the iterate and ``e_n`` at the step's start."""
        e, length = springs
        collapsed = length <= 1e-12
        if collapsed.any():  # a collapsed spring keeps its direction from the last step
            e = e.copy()
            e[collapsed] = e_n[collapsed]
            length = np.sqrt(np.einsum("ij,ij->i", e, e))
        inv = 1.0 / length
        if ch:
            scale = inv * (kr + ch * np.einsum("ij,ij->i", e_n, e) * inv)
        else:
            scale = kr * inv
        return self._GT_free @ (scale[:, None] * e)

    def rest_lengths(self, x: np.ndarray) -> np.ndarray:
        """Spring lengths (S,) of a rest shape ``x`` (N, 3), for :meth:`step`'s ``rest_length``.

        Only the springs that act on free nodes are measured; the others keep the
        model's rest length (they enter no equation).
        """
        r = self.model.rest_length.copy()
        r[self._active] = self._spring_vectors(x)[1]
        return r

    def step(self, state_in: SpringState, state_out: SpringState, dt: float,
             targets: np.ndarray | None = None, rest_length: np.ndarray | None = None,
             forces: np.ndarray | None = None, targets_from: np.ndarray | None = None,
             rest_length_from: np.ndarray | None = None) -> None:
        """Advance by ``dt`` in :attr:`substeps` implicit steps, writing ``state_out``.

        Parameters
        ----------
        state_in, state_out : SpringState
            May be the same object.
        dt : float
            Seconds (the video's frame time).
        targets : ndarray, (B, 3), optional
            Boundary positions at the end of the step (B = number of boundary nodes, in
            node order); default: where they are now.
        rest_length : ndarray, (S,), optional
            Spring rest lengths at the end of the step; default the model's.
        forces : ndarray, (N, 3), optional
            External forces, newtons (gravity is added from the model).
        targets_from, rest_length_from : optional
            Values at the start of the step; substeps interpolate linearly between
            these and the end values (default: the current boundary positions, and the
            end rest lengths).

        Raises
        ------
        SimulationError
            If a step produces non-finite positions.
        """
        m = self.model
        if not dt > 0:
            raise UsageError(f"dt must be positive, found {dt}")
        h = dt / self.substeps
        free, bound, G, GT = self._free, self._bound, self._G, self._GT_free
        x, v = state_in.x.copy(), state_in.v.copy()
        x_prev, v_prev = state_in.x_prev, state_in.v_prev
        b0 = x[bound] if targets_from is None else np.asarray(targets_from, dtype=np.float64)
        b1 = b0 if targets is None else np.asarray(targets, dtype=np.float64)
        r1 = m.rest_length if rest_length is None else np.asarray(rest_length, dtype=np.float64)
        r0 = r1 if rest_length_from is None else np.asarray(rest_length_from, dtype=np.float64)
        r0, r1 = r0[self._active], r1[self._active]
        accel = np.broadcast_to(m.gravity, x.shape)
        if forces is not None:
            accel = accel + forces / m.mass[:, None]
        for sub in range(1, self.substeps + 1):
            alpha = sub / self.substeps
            xb = (1 - alpha) * b0 + alpha * b1
            kr = m.stiffness * ((1 - alpha) * r0 + alpha * r1)
            if self.scheme == "bdf2" and x_prev is not None:
                he = 2.0 * h / 3.0
                base = (4.0 * x - x_prev) / 3.0
                y = base + he * (4.0 * v - v_prev) / 3.0 + he ** 2 * accel
            else:
                he, base = h, x
                y = x + h * v + h ** 2 * accel
            factor, A_fb = self._system(he)
            ch = m.damping / he
            e_n = G @ base
            # The spring term's right-hand side, k r u + c/h' (Δe - (Δe·u) u) with Δe = e - e_n
            # and u = e/|e|, is (k r/|e| + c/h' (e_n·e)/|e|²) e - c/h' e_n: its last part is the
            # same every iteration and goes in with the inertia and the boundary (the hot loop
            # is then one (S, 3) product a spring).
            fixed_rhs = (m.mass[free, None] / he ** 2) * y[free] + ch * (self._L_free @ base) - A_fb @ xb
            if ch:
                fixed_rhs -= ch * (GT @ e_n)
            xk, springs = self._initial_guess(x, y, x[bound], xb, kr, he)
            for it in range(self.iterations):
                if it:
                    springs = self._spring_vectors(xk)
                xk[free] = factor.solve(fixed_rhs + self._local(springs, e_n, kr, ch))  # global step
            if not np.isfinite(xk).all():
                raise SimulationError(
                    f"the spring mesh blew up (non-finite positions) in a step of {h:.4g} s at stiffness "
                    f"{m.stiffness:g} N/m; lower the stiffness, raise the damping or the substeps, or check the forces"
                )
            x_prev, v_prev = x, v
            v = (xk - base) / he
            x = xk
        state_out.x_prev, state_out.v_prev = x_prev, v_prev
        state_out.x = x
        state_out.v = v
