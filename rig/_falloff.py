"""Where the source head does not reach: the motion fades out smoothly.

A target vertex the dense correspondence cannot place (the front of a longer neck, the
back of a larger skull) has no source motion of its own. Leaving it at rest puts a step
between it and a moving neighbour: a crease under the chin in ``jawOpen``. Instead the
covered vertices' motion is carried into the uncovered region by a harmonic extension
(each uncovered vertex the mean of its neighbours, the covered ones fixed) and multiplied
by a weight that falls from 1 at the covered region's edge to 0 at ``radius`` along the
surface, with zero slope at both ends (Perlin's smootherstep), so no edge steps.

The same fade softens where a shape's own motion ends (:func:`soften_supports`): a face
unit that moves a patch and leaves its neighbours exactly still makes a ridge there (the
brow raise's across the forehead), so each shape's still vertices near its support take
the faded extension of the support's edge motion.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def smootherstep(t: np.ndarray) -> np.ndarray:
    """``6t⁵ − 15t⁴ + 10t³`` on [0, 1], clamped outside: 0 → 0, 1 → 1, zero first and
    second derivatives at both ends."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def _edges(F: np.ndarray) -> np.ndarray:
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def edge_graph(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """The edge graph of the triangles ``F`` (symmetric CSR, edge lengths in metres)."""
    n = len(V)
    e = _edges(F)
    length = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    # A zero-length edge would vanish from the sparse graph; the smallest positive float keeps it.
    G = sp.csr_matrix((np.maximum(length, 1e-300), (e[:, 0], e[:, 1])), shape=(n, n))
    return G.maximum(G.T).tocsr()


def surface_distance(V: np.ndarray, F: np.ndarray, sources: np.ndarray, limit: float = np.inf) -> np.ndarray:
    """Shortest path along the mesh's edges (metres) from the nearest of ``sources``
    (vertex indices); ``inf`` where no path reaches, or none shorter than ``limit``."""
    from scipy.sparse import csgraph

    if len(sources) == 0:
        return np.full(len(V), np.inf)
    return csgraph.dijkstra(edge_graph(V, F), directed=False, indices=np.asarray(sources), min_only=True,
                            limit=limit)


def fade_uncovered(V: np.ndarray, F: np.ndarray, deltas: np.ndarray, covered: np.ndarray,
                   radius: float) -> np.ndarray:
    """``deltas`` (K, n, 3) with the uncovered vertices' rows filled by the faded harmonic
    extension of the covered ones' motion (see the module's text).

    Vertices farther than ``radius`` (metres, along the surface) from every covered vertex,
    and those on no path to one, keep zero motion. Covered rows are returned unchanged.
    """
    from scipy.sparse.linalg import splu

    out = np.array(deltas, dtype=np.float64, copy=True)
    covered = np.asarray(covered, dtype=bool)
    if covered.all() or not covered.any() or radius <= 0 or len(out) == 0:
        return out
    distance = surface_distance(V, F, np.flatnonzero(covered), radius)
    region = np.flatnonzero(~covered & (distance < radius))
    out[:, ~covered] = 0.0
    if len(region) == 0:
        return out
    n = len(V)
    e = _edges(F)
    A = sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    A.data[:] = 1.0
    # Only the region and its covered rim take part: the far vertices are left out, so the
    # extension meets them with zero flux (a Neumann edge), not with a pull towards rest.
    A_rr = A[region][:, region]
    A_rc = A[region][:, covered]
    degree = np.asarray(A_rr.sum(axis=1)).ravel() + np.asarray(A_rc.sum(axis=1)).ravel()
    L = (sp.diags(degree) - A_rr).tocsc()
    K = len(out)
    rhs = (A_rc @ out[:, covered].transpose(1, 0, 2).reshape(int(covered.sum()), 3 * K))
    x = splu(L).solve(np.asarray(rhs))
    weight = smootherstep(1.0 - distance[region] / radius)
    out[:, region] = (x.reshape(len(region), K, 3) * weight[:, None, None]).transpose(1, 0, 2)
    return out


def soften_supports(V: np.ndarray, F: np.ndarray, deltas: np.ndarray, radius: float,
                    fixed: np.ndarray | None = None) -> np.ndarray:
    """``deltas`` (K, n, 3) with each shape's still vertices within ``radius`` (metres, along
    the surface of ``F``) of its moving ones given the faded harmonic extension of their
    motion (:func:`fade_uncovered`, per shape), so that each shape's motion falls smoothly to
    zero instead of stopping at an edge. Moving rows, ``fixed`` rows (n,) and vertices on no
    triangle of ``F`` are returned unchanged.
    """
    out = np.array(deltas, dtype=np.float64, copy=True)
    keep = np.ones(len(V), dtype=bool)
    keep[np.unique(F)] = False
    if fixed is not None:
        keep |= np.asarray(fixed, dtype=bool)
    for k in range(len(out)):
        moving = np.linalg.norm(out[k], axis=1) > 0
        if moving[~keep].any():
            out[k:k + 1] = fade_uncovered(V, F, out[k:k + 1], moving | keep, radius)
    return out
