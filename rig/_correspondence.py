"""Step 3 of expression cloning (Noh & Neumann 2001): dense correspondence. Every target
vertex is located on the deformed source by cylindrical projection,
``P = t1 A1 + t2 A2 + t3 A3``; where the cylinder parametrizes badly, at the nearest
surface point instead."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig._closest import closest_points
from rig._rig import Rig

#: How each target vertex found its place on the deformed source (``SurfaceMap.method``).
CYLINDER, NEAREST, UNCOVERED = 0, 1, -1


@dataclass(frozen=True)
class SurfaceMap:
    """Where each target vertex lies on the deformed source.

    Attributes
    ----------
    triangle : ndarray, int64, (n,)
        Index into the source's faces.
    bary : ndarray, float64, (n, 3)
        Barycentric coordinates in that triangle.
    distance : ndarray, float64, (n,)
        Distance from the target vertex to its point on the deformed source, metres.
    method : ndarray, int8, (n,)
        ``CYLINDER``, ``NEAREST`` or ``UNCOVERED``.
    """

    triangle: np.ndarray
    bary: np.ndarray
    distance: np.ndarray
    method: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        return self.method != UNCOVERED


def _ray_triangle(origin: np.ndarray, direction: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """Möller–Trumbore for rows of rays and triangles: distance ``t`` along the ray and the
    barycentric coordinates (k, 3); ``t`` is NaN where the ray misses or is parallel."""
    e1, e2 = B - A, C - A
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - A
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", direction, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    tol = 1e-9
    hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (t > 0)
    bary = np.stack([1 - u - v, u, v], axis=1)
    return np.where(hit, t, np.nan), np.clip(bary, 0.0, 1.0) / np.clip(bary, 0.0, 1.0).sum(axis=1, keepdims=True)


def cylindrical_projection(V: np.ndarray, F: np.ndarray, P: np.ndarray, centre: np.ndarray):
    """Locate points on a mesh by the cylinder around the vertical axis through ``centre``.

    Each point ``P[k]`` is cast along the horizontal ray from the axis through it; of the
    triangles the ray crosses, the one nearest the point is kept. Triangles are binned in
    (angle, height); those spanning the seam at the back (angle ±π) are binned on both sides.

    Returns
    -------
    triangle : ndarray, int64, (k,) (-1 where the ray meets nothing)
    bary : ndarray, float64, (k, 3)
    distance : ndarray, float64, (k,) (inf where nothing)
    """
    rel = V - centre
    theta_v = np.arctan2(rel[:, 0], rel[:, 2])  # 0 in front (+Z), seam at the back
    th = theta_v[F]
    span = th.max(axis=1) - th.min(axis=1)
    wrap = span > np.pi
    th[wrap] = np.where(th[wrap] < 0, th[wrap] + 2 * np.pi, th[wrap])
    ys = V[F][:, :, 1]
    t_lo, t_hi = th.min(axis=1), th.max(axis=1)
    # Triangles that wrap far around the axis (at the crown, under the chin) are where the
    # cylinder parametrizes badly; the nearest-point fallback handles what lands there.
    keep = (t_hi - t_lo) < np.pi / 4
    y_lo, y_hi = ys.min(axis=1), ys.max(axis=1)
    # Seam-spanning triangles again, shifted by -2π.
    tri = np.concatenate([np.flatnonzero(keep), np.flatnonzero(keep & (t_hi > np.pi))])
    shift = np.concatenate([np.zeros(keep.sum()), np.full(len(tri) - keep.sum(), -2 * np.pi)])
    t_lo, t_hi = t_lo[tri] + shift, t_hi[tri] + shift
    y_lo, y_hi = y_lo[tri], y_hi[tri]
    d_theta = max(float(np.median(t_hi - t_lo)) * 2, 1e-4)
    d_y = max(float(np.median(y_hi - y_lo)) * 2, 1e-6)
    y0 = min(y_lo.min(), P[:, 1].min())
    n_y = int((max(y_hi.max(), P[:, 1].max()) - y0) / d_y) + 2
    i0 = np.floor((t_lo + np.pi) / d_theta).astype(np.int64)
    i1 = np.floor((t_hi + np.pi) / d_theta).astype(np.int64)
    j0 = np.floor((y_lo - y0) / d_y).astype(np.int64)
    j1 = np.floor((y_hi - y0) / d_y).astype(np.int64)
    # Expand each triangle's cell rectangle into (cell, triangle) pairs.
    ni, nj = i1 - i0 + 1, j1 - j0 + 1
    count = ni * nj
    owner = np.repeat(np.arange(len(tri)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    ci = i0[owner] + local // nj[owner]
    cj = j0[owner] + local % nj[owner]
    key = ci * n_y + cj
    order = np.argsort(key, kind="stable")
    key, cand = key[order], tri[owner[order]]
    # Each point's cell and its candidate triangles.
    rp = P - centre
    theta_p = np.arctan2(rp[:, 0], rp[:, 2])
    radius = np.hypot(rp[:, 0], rp[:, 2])
    pkey = np.floor((theta_p + np.pi) / d_theta).astype(np.int64) * n_y + np.floor((P[:, 1] - y0) / d_y).astype(np.int64)
    start, stop = np.searchsorted(key, pkey, "left"), np.searchsorted(key, pkey, "right")
    m = stop - start
    q = np.repeat(np.arange(len(P)), m)
    c = cand[np.repeat(start, m) + np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m)]
    origin = np.stack([np.full(len(q), centre[0]), P[q, 1], np.full(len(q), centre[2])], axis=1)
    direction = np.stack([np.sin(theta_p[q]), np.zeros(len(q)), np.cos(theta_p[q])], axis=1)
    t, bary = _ray_triangle(origin, direction, V[F[c, 0]], V[F[c, 1]], V[F[c, 2]])
    gap = np.abs(t - radius[q])
    gap = np.where(np.isfinite(gap), gap, np.inf)
    best_gap = np.full(len(P), np.inf)
    np.minimum.at(best_gap, q, gap)
    winner = np.isfinite(gap) & (gap == best_gap[q])
    triangle = np.full(len(P), -1, dtype=np.int64)
    out_bary = np.zeros((len(P), 3))
    triangle[q[winner]] = c[winner]
    out_bary[q[winner]] = bary[winner]
    return triangle, out_bary, best_gap


def surface_map(D: np.ndarray, F: np.ndarray, T: np.ndarray, T_normals: np.ndarray, allowed: list,
                centre: np.ndarray, max_angle_deg: float = 60.0, max_distance: float = 0.015) -> SurfaceMap:
    """Dense correspondence of the target vertices ``T`` (n, 3) on the deformed source ``D``.

    Cylindrical projection first (step 3 of the paper's expression cloning); the nearest surface point where the
    target's normal ``T_normals`` (n, 3) is more than ``max_angle_deg`` from the cylinder's
    radial direction, where the ray meets no triangle, or where the ray's point is much
    farther than the nearest one (a fold of the surface in between).

    Parameters
    ----------
    allowed : list of (ndarray, ndarray)
        Pairs ``(source face indices, rows of T)``: the rows land only on those faces
        (a target part on the source part of its name).
    max_angle_deg, max_distance : float
        See :class:`rig.CloneOptions`.
    """
    n = len(T)
    triangle = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    distance = np.full(n, np.inf)
    method = np.full(n, UNCOVERED, dtype=np.int8)
    for part_faces, rows in allowed:
        if len(rows) == 0 or len(part_faces) == 0:
            continue
        sub = F[part_faces]
        P = T[rows]
        near_tri, near_bary = closest_points(D, sub, P)
        near_pt = np.einsum("ij,ijk->ik", near_bary, D[sub[near_tri]])
        near_d = np.linalg.norm(near_pt - P, axis=1)
        cyl_tri, cyl_bary, cyl_gap = cylindrical_projection(D, sub, P, centre)
        radial = P - centre
        radial[:, 1] = 0.0
        rn = np.linalg.norm(radial, axis=1)
        cos = np.einsum("ij,ij->i", radial, T_normals[rows]) / np.where(rn > 0, rn, 1.0)
        use_cyl = (cyl_tri >= 0) & (cos >= np.cos(np.radians(max_angle_deg)))
        use_cyl &= cyl_gap <= 2.0 * near_d + 1e-6
        tri = np.where(use_cyl, cyl_tri, near_tri)
        b = np.where(use_cyl[:, None], cyl_bary, near_bary)
        pt = np.einsum("ij,ijk->ik", b, D[sub[tri]])
        dist = np.linalg.norm(pt - P, axis=1)
        covered = dist <= max_distance
        triangle[rows] = part_faces[tri]
        bary[rows] = b
        distance[rows] = dist
        method[rows] = np.where(covered, np.where(use_cyl, CYLINDER, NEAREST), UNCOVERED)
    return SurfaceMap(triangle, bary, distance, method)


def part_groups(source: Rig, target_faces: np.ndarray, target_face_part: np.ndarray, source_part: list[int],
                 n_target: int):
    """Pairs (source face indices, target vertex rows): the vertices of target part ``k``
    land on source part ``source_part[k]`` (``rig._parts.plan_parts``), or on the source's
    skin where that part has no triangles."""
    vertex_part = np.full(n_target, -1, dtype=np.int64)
    for k in range(len(source_part)):
        vertex_part[np.unique(target_faces[target_face_part == k])] = k
    skin = source.part_names.index(source.skin_part)
    groups = {}
    for k, s in enumerate(source_part):
        if not (source.face_part == s).any():
            s = skin
        groups.setdefault(s, []).append(np.flatnonzero(vertex_part == k))
    loose = np.flatnonzero(vertex_part < 0)
    if len(loose):
        groups.setdefault(skin, []).append(loose)
    return [(np.flatnonzero(source.face_part == s), np.concatenate(rows)) for s, rows in groups.items()]
