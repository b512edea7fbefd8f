"""Built-in shapes for demonstrations and tests."""

from __future__ import annotations

import numpy as np


def icosphere(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere: ``V`` (n, 3) float64 on the unit sphere, ``F`` (m, 3) int64 outward."""
    t = (1.0 + 5 ** 0.5) / 2.0
    V = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mid = V[unique].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = len(F)
        a, b, c = (len(V) + inverse.ravel()[k * m:(k + 1) * m] for k in range(3))
        F = np.concatenate([np.stack([F[:, 0], a, c], 1), np.stack([F[:, 1], b, a], 1),
                            np.stack([F[:, 2], c, b], 1), np.stack([a, b, c], 1)])
        V = np.vstack([V, mid])
    return V, F


def belly(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A belly-like closed body (the shaking belly of Dinghuang Ji's *Physical based Rigging*): a bulge facing +Z on a flat back.

    Returns
    -------
    V : ndarray, float64, (n, 3)
        Metres: 30 cm wide, 34 cm tall, 16 cm deep; the back at z < 0.
    F : ndarray, int64, (m, 3)
        Outward, counter-clockwise.
    """
    V, F = icosphere(subdivisions)
    V = V * np.array([0.15, 0.17, 0.12])
    back = V[:, 2] < 0
    V[back, 2] *= 0.35  # flattened where it rests on the body
    return V, F
