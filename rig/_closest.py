"""Closest points on a triangle mesh, as triangle indices and barycentric coordinates."""

from __future__ import annotations

import numpy as np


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


class SurfaceIndex:
    """Exact closest-point queries on a triangle mesh, any mesh (non-uniform, non-manifold).

    The surface is sampled: every corner, and a barycentric grid on each triangle as fine
    as the median edge (a triangle's grid points are within ``h`` = its grid step/√3 of any
    of its points, since every point of a triangle is within (longest edge)/√3 of a
    corner). Samples at the same place (a corner shared by triangles) are one sample that
    lists all its triangles. A query takes the triangles of its ``k`` nearest samples,
    giving a distance ``d``; any triangle that could be closer has a sample within
    ``d + h``, so where the ``k`` samples did not reach that far, every triangle with a
    sample within it is tested too.

    Parameters
    ----------
    V : ndarray, float64, (n, 3)
    F : ndarray, int64, (m, 3)
    """

    def __init__(self, V: np.ndarray, F: np.ndarray) -> None:
        self.V = np.asarray(V, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.int64)
        corners = self.V[self.F]
        edge = np.linalg.norm(corners - corners[:, [1, 2, 0]], axis=2).max(axis=1)
        spacing = max(float(np.median(edge)), 1e-12) if len(edge) else 1.0
        steps = np.clip(np.ceil(edge / spacing), 1, 64).astype(np.int64)
        points, owner = [], []
        for m in np.unique(steps):
            tris = np.flatnonzero(steps == m)
            i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
            keep = i + j <= m
            b = np.stack([m - i[keep] - j[keep], i[keep], j[keep]], axis=1) / m
            points.append(np.einsum("sc,tcd->tsd", b, corners[tris]).reshape(-1, 3))
            owner.append(np.repeat(tris, len(b)))
        points, owner = np.concatenate(points), np.concatenate(owner)
        scale = max(float(np.abs(points).max()), 1e-12)
        _, first, inverse = np.unique(np.round(points / (scale * 1e-12)), axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        order = np.argsort(inverse, kind="stable")
        self._owners = owner[order]
        self._start = np.searchsorted(inverse[order], np.arange(len(first) + 1))
        from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import, and few commands need it

        self._tree = cKDTree(points[first])
        self.h = float((edge / steps).max()) / np.sqrt(3.0) if len(edge) else 0.0

    def _triangles_of(self, point: np.ndarray, sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unique (query, triangle) pairs of the samples ``sample`` found for queries ``point``."""
        count = self._start[sample + 1] - self._start[sample]
        rows = np.repeat(point, count)
        at = np.repeat(self._start[sample], count) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        pair = np.sort(rows * len(self.F) + self._owners[at])
        pair = pair[np.r_[True, pair[1:] != pair[:-1]]]  # unique (sorting beats hashing here)
        return pair // len(self.F), pair % len(self.F)

    def _best(self, P: np.ndarray, rows: np.ndarray, tris: np.ndarray, n: int):
        t = self.F[tris]
        bary, d2 = closest_point_on_triangles(P[rows], self.V[t[:, 0]], self.V[t[:, 1]], self.V[t[:, 2]])
        order = np.lexsort((d2, rows))
        first = order[np.searchsorted(rows[order], np.arange(n))]
        return tris[first], bary[first], d2[first]

    def closest(self, P: np.ndarray, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """The closest surface point to each of ``P`` (n, 3).

        Returns
        -------
        triangle : ndarray, int64, (n,)
        bary : ndarray, float64, (n, 3)
        """
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        n = len(P)
        k = min(k, self._tree.n)
        dist, idx = self._tree.query(P, k=k)
        dist, idx = dist.reshape(n, k), idx.reshape(n, k)
        rows, tris = self._triangles_of(np.repeat(np.arange(n), k), idx.reshape(-1))
        tri, bary, d2 = self._best(P, rows, tris, n)
        if k < self._tree.n:
            doubt = np.flatnonzero(dist[:, -1] <= np.sqrt(d2) + self.h)
            if len(doubt):
                balls = self._tree.query_ball_point(P[doubt], np.sqrt(d2[doubt]) + self.h * (1 + 1e-9) + 1e-15)
                counts = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(doubt))
                found = np.concatenate([np.asarray(b, dtype=np.int64) for b in balls])
                rows, tris = self._triangles_of(np.repeat(np.arange(len(doubt)), counts), found)
                t2, b2, e2 = self._best(P[doubt], rows, tris, len(doubt))
                better = e2 < d2[doubt]
                tri[doubt[better]], bary[doubt[better]] = t2[better], b2[better]
        return tri.astype(np.int64), bary


def closest_points(V: np.ndarray, F: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closest surface point to each of ``P`` (n, 3), exactly (see :class:`SurfaceIndex`).

    Returns
    -------
    triangle : ndarray, int64, (n,)
        Index into ``F``.
    bary : ndarray, float64, (n, 3)
    """
    return SurfaceIndex(V, F).closest(P)
