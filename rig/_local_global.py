"""The paper's ``length`` springs' implicit steps (Liu, Bargteil, O'Brien, Kavan 2013):
local/global iterations, each spring projected onto its rest length (local), then
``A x = M y/h'² + Gᵀ(k r/|e| + (c/h')(e_n·e)/|e|²) e`` solved (global, with
:class:`rig.SpringIntegrator`'s factored ``A``), until the step's residual ``|A x - b(x)|``
falls below ``tolerance`` times where it started, accelerated by Chebyshev's
semi-iterative method (Wang 2015) with the iteration's contraction measured on its first
steps. Their energy has no preference between a tetrahedron and its mirror image.
"""

from __future__ import annotations

import numpy as np


def _rigid_fit(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation taking points ``P`` (n, 3) to ``Q`` (Kabsch)."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    U, _, Wt = np.linalg.svd((P - cp).T @ (Q - cq))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Wt.T @ U.T))])
    R = Wt.T @ D @ U.T
    return R, cq - R @ cp


class LocalGlobal:
    """The local/global iterations of ``length`` springs, a part of
    :class:`rig.SpringIntegrator` (which holds the system, the model and the options)."""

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
