"""The spring mesh's implicit integrator: each step of the video's frame time solved to
convergence.

Both spring kinds (``rig._spring``) share one system matrix, ``A = M/h'² + (k + c/h') L``
(``L = Gᵀ W G`` the weighted graph Laplacian of the springs with a free end, ``G`` their
incidence, ``W`` their shares of k and c):
it depends only on the masses, ``k``, ``c``, the step and the connectivity, so it is
factored once (sparse Cholesky) and every solve is a back-substitution.

- ``vector`` springs: the step's energy is quadratic, and its minimizer solves
  ``A x = M y/h'² + L((k + c/h') r + (c/h')(x̂ - r̂))`` (``r`` the rest shape at the step's
  end, ``r̂`` its scheme's past value: the springs' rest vectors are ``G r``): one solve,
  exact to round-off.
- ``length`` springs (Liu, Bargteil, O'Brien, Kavan 2013): local/global iterations, each
  spring projected onto its rest length (local) then ``A x = M y/h'² + Gᵀ(k r/|e| +
  (c/h')(e_n·e)/|e|²) e`` solved (global), until the step's residual ``|A x - b(x)|`` falls
  below ``tolerance`` times where it started, accelerated by Chebyshev's semi-iterative
  method (Wang 2015) with the iteration's contraction measured on its first steps.

Two schemes share that form. Implicit Euler: ``h' = h``, ``x̂ = x_n``,
``y = x_n + h v_n + h² a_ext``. BDF2 (the default): ``h' = 2h/3``,
``x̂ = (4 x_n - x_{n-1})/3``, ``y = x̂ + h'(4 v_n - v_{n-1})/3 + h'² a_ext``, and
``v_{n+1} = (x_{n+1} - x̂)/h'``. Both are A-stable; implicit Euler's numerical damping
grows like ``ω² h``, which at a video's frame time would smother the very jiggle this
is for, while BDF2's grows like ``ω⁴ h³``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from physrig import SimulationError, UsageError
from rig._spring import SpringModel, SpringState

try:  # a sparse Cholesky factor back-substitutes faster than SuperLU's LU
    from cholespy import CholeskySolverD, MatrixType
except ImportError:  # pragma: no cover - cholespy is a dependency; SuperLU is the fallback
    CholeskySolverD = None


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


def substeps_for(omega: float, dt: float, omega_h: float) -> int:
    """How many BDF2 steps a frame of ``dt`` seconds takes so that a mode of ``omega`` rad/s
    advances at most ``omega_h`` radians a step (at ``ω h = 0.35`` BDF2 rings 3% slow and
    adds a damping ratio of 0.01)."""
    return max(1, int(math.ceil(omega * dt / omega_h - 1e-9)))


def _hermite(alpha, p0, p1, d0, d1):
    """The cubic Hermite curve from ``p0`` to ``p1`` with tangents ``d0`` and ``d1`` at ``alpha``."""
    a2, a3 = alpha * alpha, alpha * alpha * alpha
    out = (2 * a3 - 3 * a2 + 1) * p0
    out += (-2 * a3 + 3 * a2) * p1
    if a3 - 2 * a2 + alpha:
        out += (a3 - 2 * a2 + alpha) * d0
    out += (a3 - a2) * d1
    return out


def _rigid_fit(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation taking points ``P`` (n, 3) to ``Q`` (Kabsch)."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    U, _, Wt = np.linalg.svd((P - cp).T @ (Q - cq))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Wt.T @ U.T))])
    R = Wt.T @ D @ U.T
    return R, cq - R @ cp


class SpringIntegrator:
    """Implicit steps of a :class:`SpringModel`: BDF2 by default, implicit Euler as an option,
    each step converged (the module's notes).

    A new term of the solve (a volume or strain constraint, as in Bouaziz et al. 2014's
    projective dynamics) adds its constant weight matrix to :meth:`_system` and its
    projection's right-hand side to the local step (:meth:`_local`).

    Parameters
    ----------
    model : SpringModel
    substeps : int
        Steps per call of :meth:`step` (a fixed count per frame).
    iterations : int
        At most this many local/global iterations a step (``length`` springs).
    scheme : {"bdf2", "euler"}
    tolerance : float
        ``length`` springs: the iterations stop once the step's residual is this fraction
        of the initial guess's; 0 runs exactly ``iterations``.
    acceleration : bool
        Chebyshev's semi-iterative acceleration of the ``length`` iterations.

    Attributes
    ----------
    stats : list of (int, float)
        For every step: the iterations taken and the relative residual left.
    """

    #: How the constant system matrix is prepared for repeated solves (a sparse Cholesky).
    factorize = _Factor
    #: Plain iterations before Chebyshev's acceleration starts (they measure the contraction).
    DELAY = 3

    def __init__(self, model: SpringModel, substeps: int = 1, iterations: int = 100, scheme: str = "bdf2",
                 tolerance: float = 1e-3, acceleration: bool = True):
        if substeps < 1 or iterations < 1:
            raise UsageError("substeps and iterations must be at least 1")
        if scheme not in ("bdf2", "euler"):
            raise UsageError(f"scheme must be 'bdf2' or 'euler', found {scheme!r}")
        if not 0 <= tolerance < 1:
            raise UsageError(f"the tolerance must lie in [0, 1), found {tolerance}")
        self.scheme = scheme
        self.model = model
        self.substeps = int(substeps)
        self.iterations = int(iterations)
        self.tolerance = float(tolerance)
        self.acceleration = bool(acceleration)
        self.stats: list[tuple[int, float]] = []
        self._free = np.flatnonzero(model.free)
        self._bound = np.flatnonzero(model.boundary)
        # Only springs with a free end act on the unknowns: the local step skips the others
        # (boundary-boundary springs add nothing to the free rows).
        self._active = np.flatnonzero(model.free[model.springs].any(axis=1))
        self._G = model.incidence[self._active]
        # The springs' shares of k and c weight their rows: L = Gᵀ W G, and every right-hand
        # side's spring term is Gᵀ W (...).
        GTW = self._G.T @ sp.diags(model.weights[self._active])
        self._GT_free = GTW.tocsr()[self._free]
        self._L = (GTW @ self._G).tocsr()
        L_free = self._L[self._free]
        self._L_ff, self._L_fb = L_free[:, self._free].tocsr(), L_free[:, self._bound].tocsr()
        self._perm = np.concatenate([self._free, self._bound])  # free nodes first
        self._inverse_perm = np.argsort(self._perm)
        self._factors: dict[float, tuple[_Factor, sp.csr_matrix, sp.csr_matrix]] = {}

    def _system(self, h: float) -> tuple[_Factor, sp.csr_matrix, sp.csr_matrix]:
        """``M/h² + (k + c/h) L``: its free-free block factored, its free-boundary block, and
        the free-free block itself (for residuals)."""
        key = round(h, 15)
        if key not in self._factors:
            m = self.model
            A = (sp.diags(m.mass / h ** 2) + (m.stiffness + m.damping / h) * self._L).tocsr()
            rows = A[self._free]
            A_ff = rows[:, self._free].tocsr()
            self._factors[key] = (self.factorize(A_ff), rows[:, self._bound].tocsr(), A_ff)
        return self._factors[key]

    def _spring_vectors(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The active springs' vectors ``x_i - x_j`` (S', 3) and lengths (S',)."""
        e = self._G @ x
        return e, np.sqrt(np.einsum("ij,ij->i", e, e))

    def rest_lengths(self, x: np.ndarray) -> np.ndarray:
        """Spring lengths (S,) of a rest shape ``x`` (N, 3), for :meth:`step`'s ``rest_length``.

        Only the springs that act on free nodes are measured; the others keep the
        model's rest length (they enter no equation).
        """
        r = self.model.rest_length.copy()
        r[self._active] = self._spring_vectors(x)[1]
        return r

    def _objective(self, x, springs, y, kr, he) -> float:
        """The implicit step's energy (``length`` springs): inertia ``|x - y|²_M / 2h'²`` plus the springs'."""
        free = self._free
        d = x[free] - y[free]
        stretch = springs[1] - kr / self.model.stiffness
        inertia = float(np.einsum("i,ij,ij->", self.model.mass[free], d, d)) / (2 * he ** 2)
        return inertia + 0.5 * self.model.stiffness * float(self.model.weights[self._active] @ (stretch * stretch))

    def _initial_guess(self, x, y, b_from, b_to, kr, he):
        """Where the local/global iterations start, with its spring vectors: the inertial
        prediction ``y``, or the nodes carried rigidly with the boundary's motion over the
        step, whichever has the lower step energy (iterations turn a large rotation into the
        springs only slowly; they converge to the same step either way)."""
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
        """The local step's right-hand side (free nodes, 3) of ``length`` springs: each
        projected onto its rest length, ``Gᵀ (k r/|e| + c/h' (e_n·e)/|e|²) e``, from the
        springs' vectors and lengths ``springs`` at the iterate and ``e_n`` at the step's start."""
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

    def _iterate(self, factor, A_ff, fixed_rhs, xk, springs, e_n, kr, ch) -> tuple[int, float]:
        """Local/global iterations of one ``length`` step, ``xk`` (N, 3) updated in place from
        its initial guess; returns the iterations taken and the relative residual left."""
        free = self._free
        xf = xk[free]
        rhs = fixed_rhs + self._local(springs, e_n, kr, ch)
        res0 = res = float(np.linalg.norm(A_ff @ xf - rhs)) if self.tolerance else 1.0
        prev, omega, rho, it = xf, 1.0, 0.0, 0
        steps: list[float] = []
        while it < self.iterations and res > self.tolerance * res0 and res > 0:
            plain = factor.solve(rhs)  # the global step
            it += 1
            if self.acceleration and it <= self.DELAY:
                steps.append(float(np.linalg.norm(plain - xf)))
                if it == self.DELAY and steps[0] > 0:  # the plain iteration's contraction, measured
                    rho = min(max((steps[-1] / steps[0]) ** (1 / (self.DELAY - 1)), 0.0), 0.995)
            if rho and it > self.DELAY:
                omega = 2 / (2 - rho ** 2) if it == self.DELAY + 1 else 4 / (4 - rho ** 2 * omega)
                new = omega * (plain - prev) + prev
            else:
                new = plain
            prev, xf = xf, new
            xk[free] = xf
            if it < self.iterations or self.tolerance:
                rhs = fixed_rhs + self._local(self._spring_vectors(xk), e_n, kr, ch)
                if self.tolerance:
                    last, res = res, float(np.linalg.norm(A_ff @ xf - rhs))
                    if rho and res > 2 * last:  # the acceleration overshoots here: go on plainly
                        rho, omega = 0.0, 1.0
        return it, res / res0 if res0 > 0 else 0.0

    def step(self, state_in: SpringState, state_out: SpringState, dt: float,
             targets: np.ndarray | None = None, rest_length: np.ndarray | None = None,
             forces: np.ndarray | None = None, targets_from: np.ndarray | None = None,
             rest_length_from: np.ndarray | None = None, rest: np.ndarray | None = None) -> None:
        """Advance by ``dt`` in :attr:`substeps` implicit steps, writing ``state_out``.

        Parameters
        ----------
        state_in, state_out : SpringState
            May be the same object.
        dt : float
            Seconds (the video's frame time).
        targets : ndarray, (B, 3), optional
            Boundary positions at the end of the step (B = number of boundary nodes, in
            node order); default: where they are now, or on the rest shape for ``vector``
            springs whose state has them there (``SpringState.bound_on_rest``).
        rest_length : ndarray, (S,), optional
            ``length`` springs' rest lengths at the end of the step; default the model's.
        forces : ndarray, (N, 3), optional
            External forces, newtons (gravity is added from the model).
        targets_from, rest_length_from : optional
            Values at the start of the step; substeps interpolate linearly between
            these and the end values (default: the current boundary positions, and the
            end rest lengths).
        rest : ndarray, (N, 3), optional
            ``vector`` springs' rest shape at the end of the step, turned with the body
            (only its edge vectors matter); default the model's ``X``. That at its start is
            the state's (``state_in.rest``); between the two the substeps follow a cubic whose
            tangents are the last two frames' changes (``state_in.rest_step``).

        Raises
        ------
        SimulationError
            If a step produces non-finite positions.
        """
        m = self.model
        if not dt > 0:
            raise UsageError(f"dt must be positive, found {dt}")
        h = dt / self.substeps
        x, v = state_in.x, state_in.v
        on_rest = m.kind == "vector" and targets is None and targets_from is None and state_in.bound_on_rest
        b0 = b1 = None  # the boundary's targets; none when it stays on the rest shape
        if not on_rest:
            b0 = x[self._bound] if targets_from is None else np.asarray(targets_from, dtype=np.float64)
            b1 = b0 if targets is None else np.asarray(targets, dtype=np.float64)
        accel = np.broadcast_to(m.gravity, x.shape)
        if forces is not None:
            accel = accel + forces / m.mass[:, None]
        if m.kind == "vector":
            r1 = m.X if rest is None else np.asarray(rest, dtype=np.float64)
            r0 = r1 if state_in.rest is None else state_in.rest
            r_prev = r0 if state_in.rest_prev is None else state_in.rest_prev
            x, v, x_prev, v_prev, r, r_prev, d = self._vector_steps(state_in, h, b0, b1, r0, r1, r_prev, accel, on_rest)
            state_out.rest, state_out.rest_prev, state_out.rest_step, state_out.bound_on_rest = r, r_prev, d, on_rest
        else:
            r1 = m.rest_length if rest_length is None else np.asarray(rest_length, dtype=np.float64)
            r0 = r1 if rest_length_from is None else np.asarray(rest_length_from, dtype=np.float64)
            x, v, x_prev, v_prev = self._length_steps(state_in, h, b0, b1, r0[self._active], r1[self._active], accel)
        state_out.x_prev, state_out.v_prev = x_prev, v_prev
        state_out.x = x
        state_out.v = v

    def _check(self, x: np.ndarray, h: float) -> None:
        if not np.isfinite(x).all():
            raise SimulationError(
                f"the spring mesh blew up (non-finite positions) in a step of {h:.4g} s at stiffness "
                f"{self.model.stiffness:g} N/m; lower the stiffness, raise the damping or the substeps, or check the forces"
            )

    def _vector_steps(self, state, h, b0, b1, r0, r1, r_prev, accel, on_rest):
        """The substeps of ``vector`` springs: each one linear solve for the free nodes.

        ``on_rest``: the boundary stands on the rest shape throughout (a face on its skull);
        then the springs to it pull only towards the rest, and the substeps carry the free
        nodes alone. Otherwise all nodes, free ones first, so that every part is a slice."""
        free = self._free
        x, v, x_prev, v_prev = state.x, state.v, state.x_prev, state.v_prev
        rows = free if on_rest else self._perm
        a = accel[rows] if accel.strides[0] else accel
        X, Xp, V, Vp, R0, R1, Rp = (None if arr is None else arr[rows] for arr in (x, x_prev, v, v_prev, r0, r1, r_prev))
        # The rest shape between frames: a cubic through both with the frames' backward
        # differences as tangents, so that its velocity does not jump at each frame (a jump is
        # an impulse that sets stiff tissue ringing at the frame rate).
        d1 = r1 - r0
        d0 = d1 if state.rest_step is None else state.rest_step
        D0, D1 = d0[rows], d1[rows]
        X, V, Xp, Vp = self._substeps(h, X, V, Xp, Vp, R0, R1, Rp, D0, D1, a, b0, b1, on_rest)
        n = self.substeps
        r_before = r0 if n == 1 else _hermite(1 - 1 / n, r0, r1, d0, d1)  # the rest shape a substep ago
        if not on_rest:
            inv = self._inverse_perm
            return X[inv], V[inv], Xp[inv], Vp[inv], r1, r_before, d1
        # The boundary moves with the rest shape: its parts are the rest's, the free rows the solve's.
        x_out, xp_out = r1.copy(), r_before.copy()
        v_out = (r1 - r_before) / h
        vp_out = v_out.copy() if n > 1 else v.copy()
        for arr, part in ((x_out, X), (xp_out, Xp), (v_out, V), (vp_out, Vp)):
            arr[free] = part
        return x_out, v_out, xp_out, vp_out, r1, r_before, d1

    def _substeps(self, h, X, V, Xp, Vp, R0, R1, Rp, D0, D1, A, b0, b1, on_rest):
        """The substeps over the nodes given (the free ones first), linear solves; returns the
        positions and velocities at the end and a substep before."""
        m = self.model
        nf = len(self._free)
        mass = m.mass[self._free, None]
        k = m.stiffness
        R = R0
        gravity = bool(A.strides[0]) or bool(np.any(A[:1]))  # forces, or gravity broadcast to every node
        for sub in range(1, self.substeps + 1):
            alpha = sub / self.substeps
            R_sub = _hermite(alpha, R0, R1, D0, D1) if sub < self.substeps else R1
            if self.scheme == "bdf2" and Xp is not None:  # x̂, and the scheme's past deviation from the rest, x̂ - r̂
                he = 2.0 * h / 3.0
                hat = 4.0 * X
                hat -= Xp
                hat /= 3.0
                y = 4.0 * V[:nf]
                y -= Vp[:nf]
                y *= he / 3.0
                y += hat[:nf]
                past = 4.0 * R
                past -= Rp
                past /= -3.0
                past += hat
            else:
                he, hat = h, X
                y = X[:nf] + h * V[:nf]
                past = X - R
            if gravity:
                y += he ** 2 * A[:nf]
            factor, _, A_ff = self._system(he)
            ch = m.damping / he
            # The free rows of L((k + ch) r + ch (x̂ - r̂)) - (k + ch) L_fb x_b: the springs to the
            # boundary pull towards it as it stands, those between free nodes towards the rest.
            spring = past[:nf] * ch
            spring += (k + ch) * R_sub[:nf]
            rhs = self._L_ff @ spring
            y *= mass / he ** 2
            rhs += y
            if not on_rest:
                xb = (1 - alpha) * b0 + alpha * b1
                rhs += self._L_fb @ ((k + ch) * (R_sub[nf:] - xb) + ch * past[nf:])
            xf = factor.solve(rhs)
            if sub == self.substeps:  # the residual of the last solve, for the report
                scale = float(np.linalg.norm(rhs))
                self.stats.append((1, float(np.linalg.norm(A_ff @ xf - rhs)) / scale if scale > 0 else 0.0))
            X_new = xf if on_rest else np.concatenate([xf, xb])
            V_new = X_new - hat
            V_new /= he
            Xp, Vp, X, V = X, V, X_new, V_new
            Rp, R = R, R_sub
        self._check(X, h)
        return X, V, Xp, Vp

    def _length_steps(self, state, h, b0, b1, r0, r1, accel):
        """The substeps of ``length`` springs: local/global iterations each (:meth:`_iterate`)."""
        m = self.model
        free, bound, G = self._free, self._bound, self._G
        x, v, x_prev, v_prev = state.x.copy(), state.v.copy(), state.x_prev, state.v_prev
        for sub in range(1, self.substeps + 1):
            alpha = sub / self.substeps
            xb = (1 - alpha) * b0 + alpha * b1
            if self.scheme == "bdf2" and x_prev is not None:
                he = 2.0 * h / 3.0
                base = (4.0 * x - x_prev) / 3.0
                y = base + he * (4.0 * v - v_prev) / 3.0 + he ** 2 * accel
            else:
                he, base = h, x
                y = x + h * v + h ** 2 * accel
            factor, A_fb, A_ff = self._system(he)
            ch = m.damping / he
            kr = m.stiffness * ((1 - alpha) * r0 + alpha * r1)
            e_n = G @ base
            # The dashpots' isotropic part, ch L x̂, and the constant part of their local term,
            # -ch Gᵀ e_n, cancel (e_n = G x̂): what is left of them is in _local.
            fixed_rhs = (m.mass[free, None] / he ** 2) * y[free] - A_fb @ xb
            xk, springs = self._initial_guess(x, y, x[bound], xb, kr, he)
            self.stats.append(self._iterate(factor, A_ff, fixed_rhs, xk, springs, e_n, kr, ch))
            self._check(xk, h)
            x_prev, v_prev = x, v
            v = (xk - base) / he
            x = xk
        return x, v, x_prev, v_prev
