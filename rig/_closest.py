"""Closest points on a triangle mesh, as triangle indices and barycentric coordinates."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def closest_point_on_triangles(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point ``P[i]`` and its triangle ``(A[i], B[i], C[i])``, the closest point's
    barycentric coordinates (n, 3) and squared distance (n,) (Ericson, Real-Time Collision
    Detection, §5.1.5: the seven Voronoi regions, vectorized)."""
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    n = len(P)
    bary = np.zeros((n, 3))
    done = np.zeros(n, dtype=bool)

    def take(mask, u, v, w):
        m = mask & ~done
        bary[m] = np.stack([u, v, w], axis=1)[m] if np.ndim(u) else np.array([u, v, w])
        done[m] = True

    one, zero = np.ones(n), np.zeros(n)
    take((d1 <= 0) & (d2 <= 0), one, zero, zero)  # vertex A
    take((d3 >= 0) & (d4 <= d3), zero, one, zero)  # vertex B
    take((d6 >= 0) & (d5 <= d6), zero, zero, one)  # vertex C
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d1 / (d1 - d3)
        take((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, zero)  # edge AB
        t = d2 / (d2 - d6)
        take((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, zero, t)  # edge AC
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        take((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), zero, 1 - t, t)  # edge BC
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        take(np.ones(n, dtype=bool), 1 - v - w, v, w)  # inside the face
    Q = bary[:, :1] * A + bary[:, 1:2] * B + bary[:, 2:] * C
    return bary, np.einsum("ij,ij->i", P - Q, P - Q)


def closest_points(V: np.ndarray, F: np.ndarray, P: np.ndarray, candidates: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """The closest surface point to each of ``P`` (n, 3).

    Candidate triangles are the ``candidates`` nearest by centroid (exact when the mesh
    is reasonably uniform, as a rig's face is).

    Returns
    -------
    triangle : ndarray, int64, (n,)
    bary : ndarray, float64, (n, 3)
    """
    P = np.asarray(P, dtype=np.float64)
    centroids = V[F].mean(axis=1)
    k = min(candidates, len(F))
    _, idx = cKDTree(centroids).query(P, k=k)
    idx = idx.reshape(len(P), k)
    tri = F[idx.ravel()]
    bary, d2 = closest_point_on_triangles(np.repeat(P, k, axis=0), V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
    best = np.argmin(d2.reshape(len(P), k), axis=1)
    rows = np.arange(len(P)) * k + best
    return idx[np.arange(len(P)), best].astype(np.int64), bary[rows]
