"""Steps 1-2 of expression cloning (Noh & Neumann 2001): the correspondences checked, and
the RBF warp (thin plate + affine) of the source neutral onto the target — the *deformed
source*, the source's topology in the target's shape."""

from __future__ import annotations

import numpy as np

from physrig import CorrespondenceError


def fit_affine(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least-squares affine map ``[A | b]`` (3, 4) with ``target ≈ source @ A.T + b``."""
    X = np.hstack([source, np.ones((len(source), 1))])
    coef, *_ = np.linalg.lstsq(X, target, rcond=None)
    return coef.T


def check_correspondences(source: np.ndarray, target: np.ndarray) -> None:
    """Refuse correspondences a warp cannot be fitted to.

    Raises
    ------
    CorrespondenceError
        Fewer than 4 pairs, non-finite points, two pairs at the same point, or all the
        points of one side on a plane (the warp's affine part would be undetermined).
    """
    source, target = np.asarray(source, float), np.asarray(target, float)
    if source.ndim != 2 or source.shape[1:] != (3,) or source.shape != target.shape:
        raise CorrespondenceError(
            f"correspondences must be two (m, 3) point arrays of the same shape, found {source.shape} and {target.shape}"
        )
    m = len(source)
    if m < 4:
        raise CorrespondenceError(
            f"expression cloning needs at least 4 correspondences (about 20 is right), found {m}"
        )
    if not (np.isfinite(source).all() and np.isfinite(target).all()):
        raise CorrespondenceError("correspondences contain NaN or infinite coordinates")
    for side, P in (("source", source), ("target", target)):
        extent = np.ptp(P, axis=0).max()
        d = np.linalg.norm(P[:, None] - P[None], axis=2)
        np.fill_diagonal(d, np.inf)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[i, j] <= 1e-6 * max(extent, 1e-12):
            raise CorrespondenceError(
                f"correspondences {i} and {j} are at the same {side} point; each pair must mark a distinct place"
            )
        s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
        if s[2] <= 1e-3 * s[0]:
            raise CorrespondenceError(
                f"the {m} {side} correspondences lie on a plane (or a line); spread them over the face in depth too "
                "(nose tip, eye corners, mouth corners, chin, brows)"
            )


def rbf_warp(source: np.ndarray, target: np.ndarray, kernel: str = "thin_plate_spline", epsilon: float = 1.0):
    """The RBF warp (with an affine part) taking the ``source`` points (m, 3) to ``target`` (m, 3).

    ``kernel`` and ``epsilon``: scipy's ``RBFInterpolator``'s. Returns a callable mapping
    points (n, 3) in source space to target space.
    """
    check_correspondences(source, target)
    try:
        from scipy.interpolate import RBFInterpolator  # here: slow to import (scipy.optimize), and few commands need it

        rbf = RBFInterpolator(np.asarray(source, float), np.asarray(target, float) - source,
                              kernel=kernel, epsilon=epsilon, degree=1)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise CorrespondenceError(f"cannot fit the RBF warp to the correspondences: {exc}") from None
    return lambda P: np.asarray(P, float) + rbf(np.asarray(P, float))
