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
- ``length`` springs: local/global iterations to a tolerance (``rig._local_global``).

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
from rig._local_global import LocalGlobal
from rig._rest_curve import RestCurve, quintic, quintic_weights, rest_jet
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


class SpringIntegrator(LocalGlobal):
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
            the state's (``state_in.rest``); between the two the substeps follow a quintic
            whose velocity and acceleration at each frame are the rest's backward
            differences there (``state_in.rest_jet``).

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
            if on_rest:
                x, v, x_prev, v_prev, curve = self._on_rest_steps(state_in, h, r0, r1, accel)
                r_prev = None
            else:
                x, v, x_prev, v_prev, r_prev, curve = self._vector_steps(state_in, h, b0, b1, r0, r1, accel)
            state_out.rest, state_out.rest_prev, state_out.rest_jet, state_out.bound_on_rest = r1, r_prev, curve, on_rest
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

    def _vector_steps(self, state, h, b0, b1, r0, r1, accel):
        """The substeps of ``vector`` springs whose boundary is given: each one linear solve
        for all nodes, free ones first, so that every part is a slice. A state that stood on
        its rest (whose boundary's past is not kept) starts afresh, with an implicit Euler step."""
        rows = self._perm
        fresh = state.bound_on_rest
        x, v = state.x, state.v
        x_prev, v_prev = (None, None) if fresh else (state.x_prev, state.v_prev)
        r_prev = r0 if fresh or state.rest_prev is None else state.rest_prev
        a = accel[rows] if accel.strides[0] else accel
        X, Xp, V, Vp, R0, R1, Rp = (None if arr is None else arr[rows] for arr in (x, x_prev, v, v_prev, r0, r1, r_prev))
        curve = state.rest_jet if isinstance(state.rest_jet, RestCurve) and state.rest_jet.rows == "all" else None
        v0, a0, v1, a1 = rest_jet(r0, r1, curve)
        X, V, Xp, Vp = self._substeps(h, X, V, Xp, Vp, R0, R1, Rp, [arr[rows] for arr in (v0, a0, v1, a1)], a, b0, b1, False)
        n = self.substeps
        r_before = r0 if n == 1 else quintic(1 - 1 / n, r0, v0, a0, r1, v1, a1)  # the rest shape a substep ago
        inv = self._inverse_perm
        return X[inv], V[inv], Xp[inv], Vp[inv], r_before, RestCurve("all", r0, r1, r_before, v1, a1)

    def _on_rest_steps(self, state, h, r0, r1, accel):
        """The substeps of ``vector`` springs whose boundary stands on the rest shape (a face on
        its skull): the springs to it pull only towards the rest, and the free nodes alone are
        carried, their rest curve kept between frames in ``state.rest_jet``. The boundary's
        rows of the velocities and of the positions a substep ago are the rest's (its mean
        velocity over the frame, its place at the end): nothing on the rest reads them."""
        free = self._free
        X, V = state.x[free], state.v[free]
        Xp, Vp = (None, None) if state.x_prev is None else (state.x_prev[free], state.v_prev[free])
        curve = state.rest_jet if isinstance(state.rest_jet, RestCurve) and state.rest_jet.rows == "free" else None
        R1 = r1[free]
        if curve is None:
            R0 = r0[free]
            Rp = R0
        else:
            R0, Rp = curve.end, curve.before
        v0, a0, v1, a1 = rest_jet(R0, R1, curve)
        a = accel[free] if accel.strides[0] else accel
        X, V, Xp, Vp = self._substeps(h, X, V, Xp, Vp, R0, R1, Rp, [v0, a0, v1, a1], a, None, None, True)
        n = self.substeps
        R_before = R0 if n == 1 else quintic(1 - 1 / n, R0, v0, a0, R1, v1, a1)
        x_out, xp_out = r1.copy(), r1.copy()
        v_out = r1 - r0
        v_out /= n * h
        vp_out = v_out.copy()
        for arr, part in ((x_out, X), (xp_out, Xp), (v_out, V), (vp_out, Vp)):
            arr[free] = part
        return x_out, v_out, xp_out, vp_out, RestCurve("free", R0, R1, R_before, v1, a1)

    def _substeps(self, h, X, V, Xp, Vp, R0, R1, Rp, jet, A, b0, b1, on_rest):
        """The substeps over the nodes given (the free ones first), linear solves; returns the
        positions and velocities at the end and a substep before."""
        m = self.model
        nf, n = len(self._free), self.substeps
        mass = m.mass[self._free, None]
        k = m.stiffness
        gravity = bool(A.strides[0]) or bool(np.any(A[:1]))  # forces, or gravity broadcast to every node
        # Each substep's springs pull towards (k + ch) r - ch r̂ (r the rest at its end, r̂ the
        # scheme's past of it; ch x̂ joins below): combinations of the rest curve's end points
        # and derivatives and the rest a substep before the frame, formed in one product.
        at = np.zeros((n + 2, 7))  # the rest a substep before the frame, at its start, ..., at its end
        at[0, 6], at[1, 0] = 1.0, 1.0
        for s in range(1, n + 1):
            at[s + 1, :6] = quintic_weights(s / n)
        bdf2 = [self.scheme == "bdf2" and (Xp is not None or s > 1) for s in range(1, n + 1)]
        he = [2.0 * h / 3.0 if b else h for b in bdf2]
        ch = [m.damping / e for e in he]
        pull = np.array([(k + c) * at[s + 1] - c * ((4.0 * at[s] - at[s - 1]) / 3.0 if b else at[s])
                         for s, b, c in zip(range(1, n + 1), bdf2, ch)])
        curve = np.stack([R0, jet[0], jet[1], R1, jet[2], jet[3], Rp if Rp is not None else R0]).reshape(7, -1)
        pulls = (pull @ curve).reshape(n, -1, 3)
        for sub in range(1, n + 1):
            e, c = he[sub - 1], ch[sub - 1]
            if bdf2[sub - 1]:  # x̂, and the inertial prediction
                hat = 4.0 * X
                hat -= Xp
                hat /= 3.0
                y = 4.0 * V[:nf]
                y -= Vp[:nf]
                y *= e / 3.0
                y += hat[:nf]
            else:
                hat = X
                y = X[:nf] + h * V[:nf]
            if gravity:
                y += e ** 2 * A[:nf]
            factor, _, A_ff = self._system(e)
            # The free rows of L((k + ch) r + ch (x̂ - r̂)) - (k + ch) L_fb x_b: the springs to the
            # boundary pull towards it as it stands, those between free nodes towards the rest.
            spring = hat[:nf] * c
            spring += pulls[sub - 1, :nf]
            rhs = self._L_ff @ spring
            y *= mass / e ** 2
            rhs += y
            if not on_rest:
                alpha = sub / n
                xb = (1 - alpha) * b0 + alpha * b1
                rhs += self._L_fb @ (pulls[sub - 1, nf:] + c * hat[nf:] - (k + c) * xb)
            xf = factor.solve(rhs)
            if sub == n:  # the residual of the last solve, for the report
                scale = float(np.linalg.norm(rhs))
                self.stats.append((1, float(np.linalg.norm(A_ff @ xf - rhs)) / scale if scale > 0 else 0.0))
            X_new = xf if on_rest else np.concatenate([xf, xb])
            V_new = X_new - hat
            V_new /= e
            Xp, Vp, X, V = X, V, X_new, V_new
        self._check(X, h)
        return X, V, Xp, Vp
