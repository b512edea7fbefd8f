"""The subspace fit: tracked 2-D landmarks to head pose and blendshape weights.

For frame t, with landmark j embedded at barycentric point b_j of the rig,
``p_j(a) = b_j · (M0 + Σ a_i B_i)``, a pinhole camera ``K`` and pose ``(R, t)``
(camera from rig, OpenCV axes: x right, y down, z forward):

    min_{R,t,a}  Σ_j w_j |π(K (R p_j(a) + t)) - l_tj|²  +  λ|a|²  +  μ|a - a_{t-1}|²  +  ν|a - s_t|²,
                 0 <= a <= 1

where s_t is the blendshape network's reading of the frame's landmarks (a learned prior,
less what it reads into the view alone and measured from the performer's neutral; ν = 0
without it)

(docs/design.md, "The subspace fit"), solved by Gauss-Newton steps on the pose and the
weights together, the weights' bounds kept by a box-constrained quadratic program
(:func:`bounded_qp`): one step from the last frame's result, or six from EPnP refined by
Levenberg-Marquardt on a frame that follows none. Residuals are measured in face sizes,
so λ and μ do not depend on the video's resolution.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from physrig import NoFaceError, RigFormatError
from rig._rig import LandmarkEmbedding, Rig, mirror_index


def bounded_qp(H: np.ndarray, g: np.ndarray, x0: np.ndarray, lo=0.0, hi=1.0, max_iter: int = 200) -> np.ndarray:
    """``argmin ½ xᵀHx - gᵀx`` subject to ``lo <= x <= hi`` (H symmetric positive definite;
    the bounds scalars or per-variable arrays, ±inf for none).

    The primal active-set method (Nocedal & Wright, Algorithm 16.3) for bounds: minimize
    over the free variables with the working set held at its bounds; step until a bound
    blocks (and add it), or, at the subspace minimum, drop the bound whose multiplier has
    the wrong sign. Finite for a strictly convex problem; warm-started from ``x0`` (the
    previous frame's weights), it usually ends after one or two solves.
    """
    n = len(g)
    lo = np.broadcast_to(np.asarray(lo, dtype=np.float64), (n,))
    hi = np.broadcast_to(np.asarray(hi, dtype=np.float64), (n,))
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    at_lo, at_hi = x <= lo, x >= hi
    # Block pivoting first (Portugal, Judice & Vicente 1994): move every violator at once;
    # it ends in two or three solves when the guess is close, as a warm start is.
    for _ in range(6):
        free = ~(at_lo | at_hi)
        y = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
        if free.any():
            fixed = ~free
            y[free] = np.linalg.solve(H[free][:, free], g[free] - H[free][:, fixed] @ y[fixed])
        grad = H @ y - g
        below, above = free & (y < lo), free & (y > hi)
        wrong = (at_lo & (grad < -1e-12)) | (at_hi & (grad > 1e-12))
        if not (below.any() or above.any() or wrong.any()):
            return y
        at_lo = (at_lo & ~wrong) | below
        at_hi = (at_hi & ~wrong) | above
    # Then the primal active-set method, which cannot cycle.
    x = np.clip(x, lo, hi)
    at_lo, at_hi = x <= lo, x >= hi
    for _ in range(max_iter):
        free = ~(at_lo | at_hi)
        target = x.copy()
        if free.any():
            fixed = ~free
            rhs = g[free] - H[free][:, fixed] @ x[fixed]
            target[free] = np.linalg.solve(H[free][:, free], rhs)
        p = target - x
        if np.abs(p).max() <= 1e-12:
            grad = H @ x - g  # multipliers: grad at a lower bound, -grad at an upper, must be >= 0
            mult = np.where(at_lo, grad, np.where(at_hi, -grad, np.inf))
            k = int(np.argmin(mult))
            if mult[k] >= -1e-12:
                return x
            at_lo[k] = at_hi[k] = False
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(free & (p < 0), (lo - x) / p, np.where(free & (p > 0), (hi - x) / p, np.inf))
        k = int(np.argmin(ratio))
        alpha = min(1.0, float(ratio[k]))
        x = x + alpha * p
        if alpha < 1.0:
            if p[k] < 0:
                x[k], at_lo[k] = lo[k], True
            else:
                x[k], at_hi[k] = hi[k], True
    return x


def _skew(v: np.ndarray) -> np.ndarray:
    """(n, 3) vectors to their (n, 3, 3) cross-product matrices."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def _rotation(omega: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(omega, dtype=np.float64).reshape(3, 1))[0]


@dataclass(frozen=True)
class FitOptions:
    """Parameters of the fit.

    Attributes
    ----------
    l2 : float
        λ, the pull of every weight towards 0 (residuals are in face sizes; the default
        was chosen on synthetic performances: it keeps tracker noise from switching on
        shapes that are not there, at some cost to the strongest expressions).
    temporal : float
        μ, the pull towards the previous frame's weights.
    contour_weight : float
        Weight of the face-oval landmarks (they slide along the silhouette).
    iterations : int
        Gauss-Newton steps a frame, warm-started from the previous frame.
    first_iterations : int
        Steps on a frame that follows no fitted frame.
    pose_only : bool
        Hold the weights where they start (0 on a frame that follows no fitted frame) and
        fit the head pose alone (the actor calibration, on neutral frames).
    learned : float
        The pull of each weight towards the blendshape network's score for it, where a
        frame has scores (:meth:`SubspaceFitter.fit`'s ``scores``), in the units of λ; 0
        fits the landmarks alone. The default was chosen on the real clips of
        ``../shared/footage`` and synthetic performances (docs/design.md, "The learned prior").
    """

    l2: float = 1e-2
    temporal: float = 1e-3
    contour_weight: float = 0.1
    iterations: int = 1
    first_iterations: int = 6
    pose_only: bool = False
    learned: float = 0.1


def fit_options(network_prior: float | None = None) -> FitOptions:
    """The default fit, with the blendshape network's pull ``network_prior`` (None: the default)."""
    return FitOptions() if network_prior is None else FitOptions(learned=network_prior)


@dataclass
class FrameFit:
    """One frame's result: weights (K,), rotation (3, 3) and translation (3,) camera-from-rig
    (OpenCV axes), and the RMS reprojection residual in pixels."""

    weights: np.ndarray
    R: np.ndarray
    t: np.ndarray
    residual: float


def from_rest(scores: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Blendshape scores (..., K) measured from a neutral's ``rest`` (K,): the rest becomes
    0 and 1 stays 1 (clipped to [0, 1]; NaN stays NaN). The network reads some faces at
    rest as half squinting or smiling; the fit's prior should not."""
    return np.clip((scores - rest) / np.maximum(1.0 - rest, 0.05), 0.0, 1.0)


@dataclass
class SubspaceFitter:
    """Fits frames of 2-D landmarks to a rig with a landmark embedding.

    Each step linearizes the projection at the current pose and shape and solves for a
    rotation increment, a translation increment and the new weights together (a
    Gauss-Newton step of the objective above, the weights kept in [0, 1] by
    :func:`bounded_qp`); the first frame's pose starts from EPnP on the neutral shape.

    Parameters
    ----------
    rig : Rig
    K : ndarray, (3, 3)
        Camera intrinsics, pixels.
    options : FitOptions
    offsets : ndarray, (L, 3), optional
        Actor calibration: per-landmark offsets added to the rig's neutral, rig space.
    rest_scores : ndarray, (K,), optional
        The blendshape network's score for each shape on the performer's neutral, the
        view's part removed (:func:`rig._solve.neutral_scores`): :meth:`fit` measures
        the scores it is given from it.
    """

    rig: Rig
    K: np.ndarray
    options: FitOptions = field(default_factory=FitOptions)
    offsets: np.ndarray | None = None
    rest_scores: np.ndarray | None = None

    def __post_init__(self):
        emb: LandmarkEmbedding = self.rig.embedding
        if emb is None:
            raise RigFormatError("the rig has no landmark embedding; build one with `physrig embed`")
        self.mask = emb.mask.copy()
        self.base = emb.points(self.rig.neutral, self.rig.faces)  # (L, 3)
        if self.offsets is not None:
            self.base = self.base + self.offsets
        # (L, 3, K): each landmark's motion per unit of each weight, rig space.
        self.basis = emb.basis(self.rig)
        self.embedding = emb
        self._score_views = emb.score_view_table()
        self._score_scale = emb.score_scale(mirror_index(self.rig.names))  # the same every frame
        w = np.ones(len(self.base))
        if emb.contour is not None:
            w[emb.contour] = self.options.contour_weight
        self.point_weight = w
        self.K = np.asarray(self.K, dtype=np.float64)
        self._prev: FrameFit | None = None
        k = self.basis.shape[2]
        self._lo = np.r_[np.full(6, -np.inf), np.zeros(k)]  # pose unbounded, weights in [0, 1]
        self._hi = np.r_[np.full(6, np.inf), np.ones(k)]

    @property
    def n_weights(self) -> int:
        return self.basis.shape[2]

    def reset(self) -> None:
        """Forget the previous frame (after an absent frame the next one starts cleanly)."""
        self._prev = None

    def shape(self, a: np.ndarray) -> np.ndarray:
        """Landmark positions (L, 3) for weights ``a`` (K,), rig space, seen from the front."""
        return self.base + self.basis @ a

    def model_points(self, a: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Where the model puts the landmarks (L, 3, rig space) for weights ``a`` seen from
        the camera-from-rig pose ``(R, t)``: :meth:`shape` plus the tracker's sliding with the view."""
        return self.shape(a) + self.embedding.view_offset(R, t)

    def project(self, P: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (n, 2) and camera points (n, 3) of rig points ``P`` under ``(R, t)``."""
        X = P @ R.T + t
        u = X[:, :2] / X[:, 2:] * (self.K[0, 0], self.K[1, 1]) + (self.K[0, 2], self.K[1, 2])
        return u, X

    def initial_pose(self, l: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose (R (3, 3), t (3,)) that best projects the neutral shape onto landmarks
        ``l`` (L, 2) where ``sel`` (L,) holds: EPnP, refined by Levenberg-Marquardt."""
        P = self.base[sel]
        ok, rvec, tvec = cv2.solvePnP(P, l[sel], self.K, None, flags=cv2.SOLVEPNP_EPNP)
        if ok:
            ok, rvec, tvec = cv2.solvePnP(P, l[sel], self.K, None, rvec, tvec, useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise NoFaceError("the head pose could not be found from these landmarks")
        return _rotation(rvec), tvec.ravel()

    def fit(self, landmarks: np.ndarray, start: FrameFit | None = None, steps: int | None = None,
            scores: np.ndarray | None = None) -> FrameFit:
        """Fit one frame's landmarks (L, 2) pixels; NaN rows are ignored.

        ``scores`` (K,): the blendshape network's reading of this frame in the rig's shape
        order (NaN where it has none), less what it reads into the view alone (at the
        pose the fit starts from, :meth:`rig.LandmarkEmbedding.score_view`) and measured
        from ``rest_scores`` where given; each weight is pulled, with the options'
        ``learned``, towards the weight at which the network reads this rig alike
        (:meth:`rig.LandmarkEmbedding.score_targets`).

        ``start``: begin from this pose and these weights instead of the previous frame's
        (or EPnP's), with no temporal prior; ``steps`` Gauss-Newton steps (default: the
        options' ``first_iterations``, or ``iterations`` after a fitted frame).

        Raises
        ------
        NoFaceError
            If fewer than six landmarks are usable, or no head pose projects onto them.
        """
        l = np.asarray(landmarks, dtype=np.float64)
        sel = self.mask & np.isfinite(l).all(axis=1)
        if sel.sum() < 6:
            raise NoFaceError(f"only {int(sel.sum())} usable landmarks in this frame; at least 6 are needed")
        opts = self.options
        prev = self._prev
        K_w = self.n_weights
        if start is not None:
            prev = None
            a, R, t = np.clip(start.weights, 0.0, 1.0), start.R, np.asarray(start.t, dtype=np.float64)
            steps = opts.first_iterations if steps is None else steps
        elif prev is None:
            a = np.zeros(K_w)
            R, t = self.initial_pose(l, sel)
            steps = opts.first_iterations if steps is None else steps
        else:
            a, R, t = prev.weights.copy(), prev.R, prev.t
            steps = opts.iterations if steps is None else steps
        fx, fy = self.K[0, 0], self.K[1, 1]
        n_var = 6 if opts.pose_only else 6 + K_w
        key = sel.tobytes()
        emb = self.embedding
        if getattr(self, "_sel_key", None) != key:  # the usable landmarks rarely change
            self._sel_key, self._B, self._base_sel = key, self.basis[sel], self.base[sel]
            self._views = emb.view_table(sel)
        B, base, views = self._B, self._base_sel, self._views
        lsel = l[sel]
        sw = np.repeat(self.point_weight[sel], 2)
        sw32 = sw.astype(np.float32)
        prior = np.zeros(6 + K_w)
        prior[6:] = opts.l2 + (opts.temporal if prev is not None else 0.0)
        target = np.zeros(6 + K_w)
        if prev is not None:
            target[6:] = opts.temporal * prev.weights
        if scores is not None and opts.learned > 0:
            aim = np.asarray(scores, dtype=np.float64) - emb.score_view(R, t, self._score_views)
            if self.rest_scores is not None:
                aim = from_rest(aim, self.rest_scores)
            aim = emb.score_targets(np.clip(aim, 0.0, 1.0), scale=self._score_scale)
            known = np.isfinite(aim)
            prior[6:][known] += opts.learned
            target[6:][known] += opts.learned * aim[known]
        diag = np.arange(6 + K_w)
        x0 = np.zeros(6 + K_w)
        scale = None
        for _ in range(steps):
            # The tracker's sliding with the view, at the current pose, and its derivative
            # with respect to the camera's centre in rig space.
            off, d_off, d_angles = emb.view_offset(R, t, table=views, gradient=True)
            P = base + B @ a + off
            u, X = self.project(P, R, t)
            if scale is None:  # residuals in face sizes
                scale = max(float(np.ptp(u[:, 0])), 1.0)
            # d(pixel)/d(camera point) has two non-zero entries a row: fx/z and -fx x/z²
            # (and fy/z, -fy y/z²); the columns are the rotation increment (the camera-axes
            # point's derivative is -[R p]×), the translation, and the weights (through R B).
            n = len(X)
            z = X[:, 2]
            kx, ky = fx / z, fy / z
            ex, ey = -fx * X[:, 0] / z ** 2, -fy * X[:, 1] / z ** 2
            px, py, pz = (X - t).T
            JR = np.empty((n, 2, 3))  # d(pixel)/d(rig point) = d(pixel)/d(camera point) R
            JR[:, 0] = kx[:, None] * R[0] + ex[:, None] * R[2]
            JR[:, 1] = ky[:, None] * R[1] + ey[:, None] * R[2]
            J = np.empty((n, 2, n_var))
            J[:, 0, 0], J[:, 0, 1], J[:, 0, 2] = ex * py, kx * pz - ex * px, -kx * py
            J[:, 1, 0], J[:, 1, 1], J[:, 1, 2] = -ky * pz + ey * py, -ey * px, ky * px
            J[:, 0, 3], J[:, 0, 4], J[:, 0, 5] = kx, 0.0, ex
            J[:, 1, 3], J[:, 1, 4], J[:, 1, 5] = 0.0, ky, ey
            if not opts.pose_only:
                J[:, :, 6:] = JR @ B
            if d_off is not None:  # the pose moves the camera's centre c = -Rᵀt: dc/dω = -Rᵀ[t]×, dc/dt = -Rᵀ
                d_pose = d_angles @ np.hstack([-R.T @ _skew(t), -R.T])  # (2, 6): yaw and pitch
                # JR @ d_off, (n, 2, 3) by (n, 3, 2), summed out by hand: numpy's stacked
                # matmul of tiny matrices costs more than the three products.
                JO = JR[:, :, 0, None] * d_off[:, None, 0] + JR[:, :, 1, None] * d_off[:, None, 1] \
                    + JR[:, :, 2, None] * d_off[:, None, 2]
                J[:, :, :6] += (JO.reshape(-1, 2) @ d_pose).reshape(n, 2, 6)
            J = J.reshape(-1, n_var)
            J *= 1.0 / scale
            r = ((u - lsel) / scale).reshape(-1)
            if opts.pose_only:  # Gauss-Newton on the pose: a 6 x 6 system
                Jw = J * sw[:, None]
                x = np.linalg.solve(Jw.T @ J + 1e-12 * np.eye(6), -(Jw.T @ r))
                R = _rotation(x[:3]) @ R
                t = t + x[3:6]
                continue
            # Linear residual in x = [omega, dt, a_new]: J_pose x_pose + J_a a_new + (r - J_a a).
            c = r - J[:, 6:] @ a
            # JᵀWJ, most of a step's time, in single precision (faster; its rounding, ~1e-7 of
            # H, is far below the priors it is added to).
            J32 = J.astype(np.float32)
            Jw = J32 * sw32[:, None]
            H = (Jw.T @ J32).astype(np.float64)
            H[diag, diag] += prior
            g = target - (Jw.T @ c.astype(np.float32))
            x0[6:] = a
            x = bounded_qp(H, g, x0, self._lo, self._hi)
            R = _rotation(x[:3]) @ R
            t = t + x[3:6]
            a = x[6:]
        u, _ = self.project(base + B @ a + emb.view_offset(R, t, table=views), R, t)
        residual = float(np.sqrt(np.mean(np.sum((u - lsel) ** 2, axis=1))))
        self._prev = FrameFit(a, R, t, residual)
        return self._prev
