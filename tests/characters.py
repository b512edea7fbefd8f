"""Second characters for the cloning tests, made from real meshes.

``remesh`` gives a surface another topology with every vertex still on the original
surface (so the exact answer at each new vertex is known): a √3-subdivision (Kobbelt
2000: a vertex at each triangle's centroid, every interior edge flipped), after which each
original vertex slides to a point inside one of its triangles, so no vertex of the new
mesh is a vertex of the old.
"""

from __future__ import annotations

import numpy as np


def remesh(V: np.ndarray, F: np.ndarray, slide: float = 0.15):
    """Another triangulation of the surface ``(V, F)``.

    Returns
    -------
    V2 : ndarray, float64, (n + m, 3)
    F2 : ndarray, int64, (m2, 3)
    triangle : ndarray, int64, (n + m,)
        The original triangle each new vertex lies in.
    bary : ndarray, float64, (n + m, 3)
        Its barycentric coordinates there.
    face_of : ndarray, int64, (m2,)
        The original triangle each new triangle came from (for parts).
    """
    n, m = len(V), len(F)
    centre = n + np.arange(m)
    # Directed edges (a, b) of triangle t; the twin (b, a) belongs to the neighbour.
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    t = np.repeat(np.arange(m), 3)
    key = a * n + b
    twin_key = b * n + a
    order = np.argsort(key)
    pos = np.searchsorted(key[order], twin_key)
    pos = np.minimum(pos, len(key) - 1)
    has_twin = key[order][pos] == twin_key
    twin_t = np.where(has_twin, t[order][pos], -1)
    faces, face_of = [], []
    # Boundary edges keep the triangle (a, b, centre).
    bnd = twin_t < 0
    faces.append(np.stack([a[bnd], b[bnd], centre[t[bnd]]], axis=1))
    face_of.append(t[bnd])
    # Each interior edge once (a < b): flipped to the two centres, triangles (a, m2, m1), (m2, b, m1).
    inner = ~bnd & (a < b)
    m1, m2 = centre[t[inner]], centre[twin_t[inner]]
    faces.append(np.stack([a[inner], m2, m1], axis=1))
    face_of.append(t[inner])
    faces.append(np.stack([m2, b[inner], m1], axis=1))
    face_of.append(twin_t[inner])
    F2 = np.concatenate(faces)
    face_of = np.concatenate(face_of)
    tri = np.concatenate([np.zeros(n, dtype=np.int64), np.arange(m)])
    bary = np.concatenate([np.zeros((n, 3)), np.full((m, 3), 1.0 / 3.0)])
    # Slide each original vertex into the first triangle that holds it.
    first = np.full(n, -1, dtype=np.int64)
    for c in (2, 1, 0):
        first[F[:, c]] = np.arange(m)
    corner = np.argmax(F[first] == np.arange(n)[:, None], axis=1)
    tri[:n] = first
    bary[:n] = slide / 2
    bary[np.arange(n), corner] = 1 - slide
    V2 = np.einsum("ij,ijk->ik", bary, V[F[tri]])
    return V2, F2, tri, bary, face_of
