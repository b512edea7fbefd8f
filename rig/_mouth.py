"""A fused mouth cut open along its lip line, so that ``jawOpen`` opens a hole.

Many character meshes close the mouth with triangles from the upper lip's inner rim to the
lower one's (MediaPipe's canonical face does). Cloned, ``jawOpen`` pulls the lower rim
down and those triangles stretch into a lit curtain across the opening. They are found on
the cloned rig by what they do: near the mouth (within 0.6 mouth widths of its centre, at
the lips' depth, facing forward as a closed mouth's front does, where the inner lips and
the mouth bag face up, down and back), stretched more than threefold in area by ``jawOpen``, and joining
vertices that the jaw moves apart (seeds: corners whose motions differ by more than half
the jaw's largest; grown across shared edges while they differ by more than a quarter).
They are cut only where that opens one clean hole (no vertex left off the mesh); a mouth
that is already open (an inner lip rim and a mouth bag) has none and is left as is.
"""

from __future__ import annotations

import numpy as np

#: FaceMesh landmarks: the upper and lower inner lip midpoints and the outer mouth corners.
UPPER_MID, LOWER_MID, CORNERS = 13, 14, (61, 291)

#: The curtain's thresholds: area growth, corner-motion differences as fractions of the
#: jaw's largest motion, and the least cosine of a triangle's normal with the face's +Z.
STRETCH, SEED, GROW, FACING = 3.0, 0.5, 0.25, 0.5


def _edge_neighbours(F: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (a, b) of triangles that share an edge."""
    e = np.sort(np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=2).reshape(-1, 2)
    face = np.repeat(np.arange(len(F)), 3)
    key = e[:, 0] * n + e[:, 1]
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    return face[order][same], face[order][same + 1]


def mouth_curtain(V: np.ndarray, F: np.ndarray, skin: np.ndarray, jaw: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Indices into ``F`` of the triangles that close a fused mouth (see the module's text).

    Parameters
    ----------
    V : ndarray, (n, 3)
        The neutral.
    F : ndarray, (m, 3)
    skin : ndarray, int64
        The skin triangles (indices into ``F``), the only ones considered.
    jaw : ndarray, (n, 3)
        The ``jawOpen`` deltas.
    landmarks : ndarray, (478, 3)
        The face's landmarks on the neutral (the embedding's points).
    """
    T = F[skin]
    centre = (landmarks[UPPER_MID] + landmarks[LOWER_MID]) / 2
    width = float(np.linalg.norm(landmarks[CORNERS[0]] - landmarks[CORNERS[1]]))
    largest = float(np.linalg.norm(jaw, axis=1).max())
    if width <= 0 or largest <= 0:
        return np.zeros(0, dtype=np.int64)
    c = V[T].mean(axis=1)
    normal = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    facing = normal[:, 2] > FACING * np.linalg.norm(normal, axis=1)
    near = facing & (np.linalg.norm((c - centre)[:, :2], axis=1) < 0.6 * width) & (np.abs(c[:, 2] - centre[2]) < 0.15 * width)

    def area(X):
        return np.linalg.norm(np.cross(X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]]), axis=1)

    stretched = near & (area(V + jaw) > STRETCH * np.maximum(area(V), 1e-30))
    m = jaw[T]
    spread = np.max([np.linalg.norm(m[:, i] - m[:, j], axis=1) for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
    chosen = stretched & (spread > SEED * largest)
    grow = stretched & (spread > GROW * largest)
    a, b = _edge_neighbours(T, len(V))
    while True:
        more = chosen.copy()
        more[b[chosen[a]]] = True
        more[a[chosen[b]]] = True
        more &= grow
        more |= chosen
        if (more == chosen).all():
            break
        chosen = more
    cut = skin[np.flatnonzero(chosen)]
    return cut if len(cut) and _one_clean_hole(F, skin, cut, len(V)) else np.zeros(0, dtype=np.int64)


def _one_clean_hole(F: np.ndarray, skin: np.ndarray, cut: np.ndarray, n: int) -> bool:
    """Whether removing ``cut`` from the skin opens exactly one new hole and leaves every
    vertex on a triangle (else the triangles are the lips' own surface, torn by a poor
    correspondence, not a curtain, and cutting would leave ragged holes)."""
    from rig._mesh import boundary_loops

    kept = np.setdiff1d(skin, cut)
    if np.setdiff1d(np.unique(F[cut]), np.unique(F[kept])).size:
        return False
    return len(boundary_loops(F[kept])) == len(boundary_loops(F[skin])) + 1
