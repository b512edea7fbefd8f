"""Tetrahedral meshes of faces and bodies: an extruded shell for open surfaces, a shell
around a star-shaped core for closed ones.

Both methods conform to the input surface exactly (its vertices are the first nodes,
its triangles faces of the mesh), so the mesh's volume is the volume the surface bounds.
A prism between two layers is split into three tetrahedra by a rule on global vertex
order (on each side quad, the diagonal joins the larger-index vertex of the outer edge
to the smaller-index vertex of the inner edge), so neighbouring prisms split their
shared quad the same way: no gaps, no overlaps.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from physrig import TetrahedralizationError
from rig._mesh import face_normals, unique_rows, vertex_normals


@dataclass(frozen=True)
class TetMesh:
    """A tetrahedral mesh built on a surface.

    Attributes
    ----------
    X : ndarray, float64, (N, 3)
        Node positions, metres; the first ``n`` are the surface's vertices, in order.
    T : ndarray, int64, (M, 4)
        Tetrahedra, each positively oriented (``tet_volumes(X, T) > 0``).
    layer : ndarray, int64, (N,)
        0 for surface nodes, ``k`` for the k-th layer inward, -1 for a core's apex.
    n_surface : int
        Number of surface vertices ``n``.
    depth : ndarray, float64, (n,)
        How deep under each surface vertex the shell reaches, metres (thinned from the
        asked thickness where the surface curves tightly: lips, eyelids, ears).
    """

    X: np.ndarray
    T: np.ndarray
    layer: np.ndarray
    n_surface: int
    depth: np.ndarray

    @functools.cached_property
    def _column(self) -> np.ndarray:
        """Each node's column: the surface vertex its layer repeats, ``arange(N) % n_surface``
        (kept: :meth:`rest_positions` runs every simulated frame)."""
        return np.arange(len(self.X)) % self.n_surface

    @property
    def surface_vertex(self) -> np.ndarray:
        """For each node, the surface vertex it was offset from ((N,) int64; -1 for a core's apex)."""
        return np.where(self.layer < 0, -1, self._column)

    def rest_positions(self, surface: np.ndarray) -> np.ndarray:
        """Node positions for a deformed surface: each node moves with its surface vertex.

        Parameters
        ----------
        surface : ndarray, float64, (n, 3)
            The surface's vertices in a new pose (a blendshape frame), metres.

        Returns
        -------
        ndarray, float64, (N, 3)
            Interior layers keep their offsets; a core's apex moves by the mean displacement.
        """
        moved = surface - self.X[: self.n_surface]
        shift = moved[self._column]
        apex = self.layer < 0
        if apex.any():
            shift[apex] = moved.mean(axis=0)
        return self.X + shift


def tet_volumes(X: np.ndarray, T: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Signed volumes ``det(b - a, c - a, d - a) / 6`` of tetrahedra ``(a, b, c, d)``, (M,),
    in ``dtype`` (float32 for a quick check of their signs: a third of the time)."""
    # Coordinate by coordinate on contiguous columns, faster than gathering rows for
    # np.cross: it runs every simulated frame.
    x, y, z = np.ascontiguousarray(np.asarray(X).T, dtype=dtype)
    a, b, c, d = T.T
    bx, by, bz = x[b] - x[a], y[b] - y[a], z[b] - z[a]
    cx, cy, cz = x[c] - x[a], y[c] - y[a], z[c] - z[a]
    dx, dy, dz = x[d] - x[a], y[d] - y[a], z[d] - z[a]
    return ((by * cz - bz * cy) * dx + (bz * cx - bx * cz) * dy + (bx * cy - by * cx) * dz) / 6.0


def tet_edges(T: np.ndarray) -> np.ndarray:
    """The unique edges of tetrahedra, (S, 2) int64 with ``i < j``."""
    pairs = T[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    return unique_rows(np.sort(pairs, axis=1))


def boundary_faces(T: np.ndarray) -> np.ndarray:
    """Faces used by exactly one (positively oriented) tetrahedron, oriented outward, (K, 3) int64."""
    # Faces of (a, b, c, d) seen from outside, counter-clockwise, for positive orientation.
    faces = T[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3)
    _, inverse, counts = unique_rows(np.sort(faces, axis=1), return_inverse=True, return_counts=True)
    return faces[counts[inverse.ravel()] == 1]


def enclosed_volume(V: np.ndarray, F: np.ndarray) -> float:
    """Volume bounded by a closed, outward-oriented surface (divergence theorem)."""
    return float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0)


def _edge_use(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    undirected, inverse, counts = unique_rows(np.sort(directed, axis=1), return_inverse=True, return_counts=True)
    return directed, counts[inverse.ravel()], undirected[counts > 2]


def is_closed(F: np.ndarray) -> bool:
    """Whether every edge of the triangles ``F`` (m, 3) is shared by exactly two of them."""
    return bool((_edge_use(F)[1] == 2).all())


def check_surface(V: np.ndarray, F: np.ndarray, closed: bool) -> None:
    """Raise :class:`TetrahedralizationError` unless the surface is an oriented manifold (closed if asked)."""
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        raise TetrahedralizationError(
            f"the surface has {int((~used).sum())} vertices on no triangle; remove them before tetrahedralizing"
        )
    directed, uses, bad = _edge_use(F)
    if len(bad):
        raise TetrahedralizationError(
            f"the surface is non-manifold: {len(bad)} edges are shared by more than two triangles "
            f"(e.g. vertices {bad[0][0]}-{bad[0][1]}); repair the mesh (e.g. Blender's 'Select Non-Manifold')"
        )
    if len(unique_rows(directed)) != len(directed):
        raise TetrahedralizationError("the surface's triangles are not consistently oriented; recalculate its normals")
    if closed and (uses == 1).any():
        raise TetrahedralizationError(
            f"the surface is not closed: {int((uses == 1).sum())} boundary edges; filling needs a closed mesh "
            "(an open surface can be made a shell instead)"
        )


def self_intersections(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Pairs of triangles (not sharing a vertex) that cross each other, (K, 2) int64.

    Candidates come from a k-d tree on the triangles' centroids; each is decided by six
    segment-triangle tests (each edge of one against the other, Möller-Trumbore).
    """
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import, and few commands need it

    tri = V[F]
    centre = tri.mean(axis=1)
    reach = np.linalg.norm(tri - centre[:, None], axis=2).max()
    pairs = cKDTree(centre).query_pairs(2.0 * reach, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    share = (F[pairs[:, 0]][:, :, None] == F[pairs[:, 1]][:, None, :]).any(axis=(1, 2))
    pairs = pairs[~share]
    hit = np.zeros(len(pairs), dtype=bool)
    for first, second in ((0, 1), (1, 0)):
        A, B = tri[pairs[:, first]], tri[pairs[:, second]]
        for k in range(3):
            hit |= _segment_hits_triangle(A[:, k], A[:, (k + 1) % 3], B)
    return pairs[hit].astype(np.int64)


def _segment_hits_triangle(p: np.ndarray, q: np.ndarray, tri: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    d = q - p
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    a = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(a) > eps
    f = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
    s = p - tri[:, 0]
    u = f * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    v = f * np.einsum("ij,ij->i", d, qv)
    t = f * np.einsum("ij,ij->i", e2, qv)
    return ok & (u > 0) & (v > 0) & (u + v < 1) & (t > 0) & (t < 1)


def _prism_tets(F: np.ndarray, outer: np.ndarray, inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Three tetrahedra per surface triangle between two layers of node ids.

    Returns the tetrahedra (3m, 4) in construction order and, for each, the sign its
    volume has when the prism is not inverted (for triangles counter-clockwise seen
    from outside, the inner layer inward).
    """
    order = np.argsort(F, axis=1, kind="stable")
    S = np.take_along_axis(F, order, axis=1)  # vertices by global index: the diagonal rule
    # An odd permutation from the face's own order flips the construction's handedness.
    even = np.isin(order[:, 0] * 9 + order[:, 1] * 3 + order[:, 2], [0 * 9 + 1 * 3 + 2, 1 * 9 + 2 * 3 + 0, 2 * 9 + 0 * 3 + 1])
    p, q = outer[S], inner[S]
    tets = np.stack([
        np.stack([p[:, 0], p[:, 1], p[:, 2], q[:, 0]], axis=1),
        np.stack([p[:, 1], p[:, 2], q[:, 0], q[:, 1]], axis=1),
        np.stack([p[:, 2], q[:, 0], q[:, 1], q[:, 2]], axis=1),
    ], axis=1).reshape(-1, 4)
    expected = np.repeat(np.where(even, -1.0, 1.0), 3)
    return tets, expected


def offset_directions(V: np.ndarray, F: np.ndarray, smooth: int = 2, min_cos: float = 0.3,
                      rounds: int = 50) -> np.ndarray:
    """Unit directions to offset each vertex along: smoothed normals, then bent until every
    incident triangle sees them (cosine with its normal at least ``min_cos``) where possible.

    A plain vertex normal can point against a triangle at a crease (lip, eyelid), which
    would invert the prism offset along it.

    Returns
    -------
    ndarray, float64, (n, 3)
    """
    N, valid = vertex_normals(V, F)
    FN, fvalid = face_normals(V, F)
    if not valid.all() or not fvalid.all():
        raise TetrahedralizationError("the surface has degenerate (zero-area) triangles; remove them first")
    import scipy.sparse as sp

    n, m = len(V), len(F)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    # Sums over neighbours as sparse products (np.add.at is slow): each directed edge adds
    # its far end's vector to both ends; each triangle corner adds to its vertex.
    ones = np.ones(len(E))
    neighbours = sp.csr_matrix((np.r_[ones, ones], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
    corners = [sp.csr_matrix((np.ones(m), (F[:, k], np.arange(m))), shape=(n, m)) for k in range(3)]
    for _ in range(smooth):
        acc = N + neighbours @ N
        N = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    for _ in range(rounds):
        push = np.maximum(0.0, min_cos - np.einsum("ijk,ik->ij", N[F], FN))
        if not push.any():
            break
        acc = N + sum(corners[k] @ (push[:, k, None] * FN) for k in range(3))
        N = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    return N


def _shell(V, F, thickness, layers, smooth, max_rounds=40):
    """Layers offset inward with per-vertex thickness reduced until no prism inverts."""
    n = len(V)
    N = offset_directions(V, F, smooth)
    h = np.full(n, float(thickness))
    ids = np.arange(n * (layers + 1)).reshape(layers + 1, n)
    # The connectivity does not change as the shell thins: build it once.
    parts = [_prism_tets(F, ids[l], ids[l + 1]) for l in range(layers)]
    T = np.concatenate([t for t, _ in parts])
    expected = np.concatenate([e for _, e in parts])
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    for _ in range(max_rounds):
        X = np.concatenate([V - (l / layers) * h[:, None] * N for l in range(layers + 1)])
        vol = tet_volumes(X, T) * expected
        # Each of a prism's three tetrahedra holds about a third of area x thickness;
        # one with under 2% of that is a (nearly) inverted prism.
        ref = np.tile(np.repeat(area * h[F].mean(axis=1) / (3 * layers), 3), layers)
        bad = vol <= 0.02 * ref
        if not bad.any():
            T[expected < 0] = T[expected < 0][:, [1, 0, 2, 3]]
            return X, T, np.repeat(np.arange(layers + 1), n), h
        faces = np.unique(np.nonzero(bad)[0] // 3 % len(F))
        h[np.unique(F[faces])] *= 0.7  # thin the shell where it folds over itself
    error = TetrahedralizationError(
        f"cannot extrude a shell of thickness {thickness:g} m without inverted tetrahedra at {len(faces)} "
        "triangles, even thinned; use a smaller thickness, or smooth the surface"
    )
    error.faces = faces  # the triangles that would not extrude (a caller may leave them out)
    raise error


#: The most tetrahedra a body may be made of (about a gigabyte at the peak of building one).
MAX_TETRAHEDRA = 600_000


def _check_size(F: np.ndarray, layers: int) -> None:
    """Refuse, before any work, a body whose tetrahedra would not fit the memory they need."""
    count = 3 * len(F) * layers + len(F)
    if count > MAX_TETRAHEDRA:
        raise TetrahedralizationError(
            f"a soft body of {len(F)} triangles and {layers} layers would have {count:,} tetrahedra, more than the "
            f"{MAX_TETRAHEDRA:,} physrig builds; decimate the mesh (to about {MAX_TETRAHEDRA // (3 * layers + 1):,} "
            "triangles) or use fewer layers")


def extrude_shell(V: np.ndarray, F: np.ndarray, thickness: float = 0.01, layers: int = 1,
                  smooth_normals: int = 2) -> TetMesh:
    """A volumetric shell under an (open or closed) surface, extruded inward along its normals.

    Parameters
    ----------
    V : ndarray, float64, (n, 3)
        Surface vertices, metres; every vertex on some triangle.
    F : ndarray, int64, (m, 3)
        Triangles, counter-clockwise seen from outside (normals point out of the body).
    thickness : float
        Shell thickness, metres; thinned per vertex where the surface curves more
        tightly than that (no prism may invert).
    layers : int
        Number of prism layers through the thickness.
    smooth_normals : int
        Rounds of neighbour averaging of the offset directions.

    Returns
    -------
    TetMesh
        ``layer == layers`` marks the innermost layer (by default the boundary that
        rests on the skull).
    """
    if not thickness > 0:
        raise TetrahedralizationError(f"shell thickness must be positive, found {thickness}")
    if layers < 1:
        raise TetrahedralizationError(f"a shell needs at least one layer, found {layers}")
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    _check_size(F, layers)
    check_surface(V, F, closed=False)
    X, T, layer, h = _shell(V, F, thickness, layers, smooth_normals)
    return TetMesh(X, T, layer, len(V), h)


def fill_closed(V: np.ndarray, F: np.ndarray, layers: int = 2, thickness: float | None = None,
                smooth_normals: int = 2) -> TetMesh:
    """Fill a closed surface with tetrahedra: shell layers inward, then a core fanned from its centre.

    The innermost layer must be star-shaped from its centroid (every triangle of it
    faces away from the centre), which holds for bellies, heads and blobs; a body that
    is not (a torus, a hand) is refused with a clear error.

    Parameters
    ----------
    V, F : closed, outward-oriented, manifold, not self-intersecting surface.
    layers : int
        Shell layers before the core.
    thickness : float, optional
        Shell thickness; default 0.2 of the distance from the volume's centroid to the
        nearest vertex.

    Returns
    -------
    TetMesh
        The core's apex is the last node, with ``layer == -1``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    _check_size(F, layers)
    check_surface(V, F, closed=True)
    volume = enclosed_volume(V, F)
    if volume <= 0:
        raise TetrahedralizationError("the closed surface is oriented inward (negative volume); flip its triangles")
    crossing = self_intersections(V, F)
    if len(crossing):
        a, b = crossing[0]
        raise TetrahedralizationError(
            f"the surface intersects itself ({len(crossing)} crossing triangle pairs, e.g. {a} and {b}); repair it first"
        )
    if thickness is None:
        # The volume's centroid: the cones (origin, triangle) weighted by signed volume.
        cone = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])) / 6.0
        centre = (cone[:, None] * V[F].sum(axis=1) / 4.0).sum(axis=0) / cone.sum()
        thickness = 0.2 * np.linalg.norm(V - centre, axis=1).min()
    X, T, layer, h = _shell(V, F, thickness, layers, smooth_normals)
    n = len(V)
    inner = np.arange(layers * n, (layers + 1) * n)
    apex = len(X)
    X = np.vstack([X, X[inner].mean(axis=0)])
    core = np.concatenate([np.full((len(F), 1), apex), inner[F]], axis=1)
    vol = tet_volumes(X, core)
    if (vol <= 1e-3 * np.median(np.abs(vol))).any():
        raise TetrahedralizationError(
            "the body is not star-shaped from its centre, so its core cannot be filled by this method; "
            "give it a shell instead (more layers or a larger thickness) or simplify the shape"
        )
    return TetMesh(X, np.vstack([T, core]), np.append(layer, -1), n, h)
