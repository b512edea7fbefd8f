"""Meshes as plain arrays, and the geometry every later stage needs of them.

A mesh is ``V`` float64 ``(n, 3)`` (metres, +Y up, facing +Z) and ``F`` int64
``(m, 3)``, as trimesh and libigl take them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physrig import MeshFormatError


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    V : ndarray, float64, shape (n, 3)
        Vertex positions in metres.
    F : ndarray, int64, shape (m, 3)
        Triangles as vertex indices, counter-clockwise seen from outside.
    """

    V: np.ndarray
    F: np.ndarray

    def __post_init__(self) -> None:
        V = np.asarray(self.V, dtype=np.float64)
        F = np.asarray(self.F, dtype=np.int64)
        check_mesh(V, F)
        object.__setattr__(self, "V", V)
        object.__setattr__(self, "F", F)


def check_mesh(V: np.ndarray, F: np.ndarray, what: str = "mesh") -> None:
    """Raise :class:`MeshFormatError` unless ``V`` (n, 3) and ``F`` (m, 3) form a mesh."""
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise MeshFormatError(f"{what}: expected vertices of shape (n, 3) with n > 0, found {V.shape}")
    if not np.isfinite(V).all():
        raise MeshFormatError(f"{what}: vertex positions contain NaN or infinity")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MeshFormatError(
            f"{what}: expected triangles of shape (m, 3) with m > 0, found {F.shape}; "
            "a point cloud cannot be rigged or rendered"
        )
    if F.min() < 0 or F.max() >= len(V):
        raise MeshFormatError(
            f"{what}: triangle indices must lie in [0, {len(V)}), found [{F.min()}, {F.max()}]"
        )


def face_normals(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals of the triangles, with a mask of the non-degenerate ones.

    Parameters
    ----------
    V : ndarray, float64, (n, 3)
    F : ndarray, int64, (m, 3)

    Returns
    -------
    N : ndarray, float64, (m, 3)
        Unit normals (right-hand rule on the vertex order); zero where degenerate.
    valid : ndarray, bool, (m,)
        False for triangles of (numerically) zero area.
    """
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    length = np.linalg.norm(cross, axis=1)
    valid = length > 1e-12 * max(1.0, float(np.abs(V).max()) ** 2)
    N = np.zeros_like(cross)
    N[valid] = cross[valid] / length[valid, None]
    return N, valid


def vertex_normals(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smooth vertex normals: the area-weighted sum of the incident face normals.

    Parameters
    ----------
    V : ndarray, float64, (n, 3)
    F : ndarray, int64, (m, 3)

    Returns
    -------
    N : ndarray, float64, (n, 3)
        Unit normals; zero where a vertex touches no triangle of non-zero area.
    valid : ndarray, bool, (n,)
        False for those vertices.

    For many frames of one mesh, :class:`VertexNormals` keeps what depends on ``F`` alone.
    """
    return VertexNormals(F, len(V))(V)


class VertexNormals:
    """:func:`vertex_normals` of one triangulation, for many vertex positions (a deforming
    mesh, normals every rendered frame): the sum over each vertex's triangles is a sparse
    (n, m) matrix built once, and the cross products are taken coordinate by coordinate
    on contiguous columns (faster than ``np.cross`` and ``np.bincount``).

    Parameters
    ----------
    F : ndarray, int64, (m, 3)
    n : int
        Number of vertices.
    """

    def __init__(self, F: np.ndarray, n: int):
        import scipy.sparse as sp

        F = np.asarray(F, dtype=np.int64)
        self._a, self._b, self._c = np.ascontiguousarray(F.T)
        m = len(F)
        self._sum = sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))), shape=(n, m))

    def __call__(self, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit normals (n, 3) of vertices ``V`` (n, 3) and the mask of those that have one."""
        x, y, z = np.ascontiguousarray(np.asarray(V, dtype=np.float64).T)
        a, b, c = self._a, self._b, self._c
        ux, uy, uz = x[b] - x[a], y[b] - y[a], z[b] - z[a]
        vx, vy, vz = x[c] - x[a], y[c] - y[a], z[c] - z[a]
        # The unnormalized cross product is twice the area times the normal: area weighting.
        cross = np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=1)
        acc = self._sum @ cross
        length = np.sqrt((acc * acc).sum(axis=1))
        valid = length > 0
        N = np.zeros_like(acc)
        N[valid] = acc[valid] / length[valid, None]
        return N, valid


def unique_rows(a: np.ndarray, return_inverse: bool = False, return_counts: bool = False):
    """``np.unique(a, axis=0, ...)`` for rows of non-negative integers (edges, faces), faster:
    each row becomes one int64 key (its entries as digits in base ``max + 1``),
    whose order is the rows' lexicographic order, so the result is the same.

    Returns the unique rows, then the inverse (1-D) and the counts when asked for.
    """
    a = np.asarray(a, dtype=np.int64)
    base = int(a.max()) + 1 if a.size else 1
    if a.ndim != 2 or (a.size and a.min() < 0) or base ** a.shape[1] >= 2 ** 62:
        out = np.unique(a, axis=0, return_inverse=return_inverse, return_counts=return_counts)
        if return_inverse:
            out = (out[0], out[1].ravel(), *out[2:])
        return out
    key = np.zeros(len(a), dtype=np.int64)
    for column in a.T:
        key = key * base + column
    out = np.unique(key, return_inverse=return_inverse, return_counts=return_counts)
    keys = out[0] if isinstance(out, tuple) else out
    rows = np.empty((len(keys), a.shape[1]), dtype=np.int64)
    for j in range(a.shape[1] - 1, -1, -1):
        keys, rows[:, j] = np.divmod(keys, base)
    return (rows, *out[1:]) if isinstance(out, tuple) else rows


def triangulate(polygons: list[list[int]]) -> np.ndarray:
    """Fan-triangulate polygons of three or more corners.

    Parameters
    ----------
    polygons : list of lists of int
        Vertex indices of each polygon, in order.

    Returns
    -------
    F : ndarray, int64, (m, 3)
    """
    tris = [(p[0], p[i], p[i + 1]) for p in polygons for i in range(1, len(p) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def pieces(F: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """The mesh's connected pieces (triangles joined by shared vertices): their count and each
    vertex's piece label (n,); a vertex on no triangle is a piece of its own."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    m = len(F)
    incidence = sp.csr_matrix((np.ones(3 * m), (np.repeat(np.arange(m), 3), F.ravel())), shape=(m, n))
    return connected_components(incidence.T @ incidence, directed=False)


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    """The mesh's boundary loops (edges used by exactly one triangle), as vertex index arrays."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.sort(E, axis=1)
    _, inverse, counts = unique_rows(key, return_inverse=True, return_counts=True)
    boundary = E[counts[inverse.ravel()] == 1]
    nxt = {int(a): int(b) for a, b in boundary}
    loops = []
    while nxt:
        start, cur = next(iter(nxt.items()))
        loop = [start]
        del nxt[start]
        while cur != start and cur in nxt:
            loop.append(cur)
            cur = nxt.pop(cur)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops
