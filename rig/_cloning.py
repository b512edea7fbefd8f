"""Expression cloning (Noh & Neumann 2001): a source rig's blendshapes onto another mesh.

The four steps of the seed's "Expression Cloning" section (DESIGN.md):

1. correspondences, about 20 point pairs between the two neutrals;
2. an RBF warp of the source neutral onto the target (thin plate + affine): the
   *deformed source*, the source's topology in the target's shape;
3. dense correspondence by cylindrical projection: every target vertex located in a
   triangle of the deformed source, ``P = t1 A1 + t2 A2 + t3 A3``; where the cylinder
   parametrizes badly, the nearest surface point instead;
4. motion-vector transfer: each source motion vector turned into the deformed source's
   local frame and scaled by the ratio of the local sizes, ``M' = S . (W_D R) (O_W R) . M``,
   then mixed onto the target with the barycentric coordinates of step 3.

Deformation transfer (Sumner & Popović 2004) on the same correspondences is the second
method (``method="dt"``): each triangle's deformation gradient, carried into the target's
frame, and a Poisson solve for the target's vertices.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from physrig import CorrespondenceError
from rig._closest import closest_points
from rig._mesh import vertex_normals
from rig._rig import LandmarkEmbedding, Rig

#: How each target vertex found its place on the deformed source (``SurfaceMap.method``).
CYLINDER, NEAREST, UNCOVERED = 0, 1, -1


@dataclass(frozen=True)
class CloneOptions:
    """Options of :func:`clone_rig`.

    Attributes
    ----------
    method : str
        ``"mvt"`` (the seed's motion-vector transfer) or ``"dt"`` (deformation transfer).
    frames : str
        The local frames of the direction and magnitude adjustment. ``"principal"``: the
        principal axes of the local deformation (singular vectors of the 2-ring's best
        linear map, so the per-axis size ratio is exact for any locally affine warp);
        ``"surface"``: the seed's literal choice, normal plus a tangent towards the first
        neighbour, with per-axis bounding-box ratios.
    kernel : str
        Kernel of scipy's ``RBFInterpolator`` for the warp (``thin_plate_spline``,
        ``multiquadric`` needs ``epsilon``, ``cubic``, ``linear``, ...).
    epsilon : float
        Shape parameter for the kernels that need one.
    max_angle_deg : float
        Cylindrical projection is used where the target's normal is within this angle of
        the cylinder's radial direction; elsewhere (under the chin, nostrils, the top of
        the head) the nearest surface point.
    max_distance : float
        Target vertices farther than this from the deformed source (metres) are not
        covered: they get no motion and are reported.
    """

    method: str = "mvt"
    frames: str = "principal"
    kernel: str = "thin_plate_spline"
    epsilon: float = 1.0
    max_angle_deg: float = 60.0
    max_distance: float = 0.015

    def __post_init__(self) -> None:
        if self.method not in ("mvt", "dt"):
            raise ValueError(f"clone method must be 'mvt' or 'dt', found {self.method!r}")
        if self.frames not in ("principal", "surface"):
            raise ValueError(f"clone frames must be 'principal' or 'surface', found {self.frames!r}")
        if not 0 < self.max_angle_deg <= 90:
            raise ValueError(f"max_angle_deg must be in (0, 90], found {self.max_angle_deg}")
        if not self.max_distance > 0:
            raise ValueError(f"max_distance must be > 0 metres, found {self.max_distance}")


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


@dataclass(frozen=True)
class CloneResult:
    """The cloned rig and how it was made.

    Attributes
    ----------
    rig : Rig
        The target with the source's blendshapes (same names) and the landmark embedding
        carried over.
    surface_map : SurfaceMap
    deformed_source : ndarray, float64, (n_source, 3)
        The source neutral warped onto the target.
    affine : ndarray, float64, (3, 4)
        The best affine map of the correspondences (source to target), ``[A | b]``.
    warp_residual : float
        RMS distance of the deformed source's landmarks to the target surface, metres.
    seconds : dict
        Time of each step.
    """

    rig: Rig
    surface_map: SurfaceMap
    deformed_source: np.ndarray
    affine: np.ndarray
    warp_residual: float
    seconds: dict = field(default_factory=dict)

    @property
    def uncovered(self) -> np.ndarray:
        """Indices of the target vertices that got no motion."""
        return np.flatnonzero(~self.surface_map.covered)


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


def rbf_warp(source: np.ndarray, target: np.ndarray, options: CloneOptions = CloneOptions()):
    """The RBF warp (with an affine part) taking the ``source`` points (m, 3) to ``target`` (m, 3).

    Returns a callable mapping points (n, 3) in source space to target space.
    """
    check_correspondences(source, target)
    try:
        from scipy.interpolate import RBFInterpolator  # here: its import (with scipy.optimize) costs every command 0.1-0.16 s

        rbf = RBFInterpolator(np.asarray(source, float), np.asarray(target, float) - source,
                              kernel=options.kernel, epsilon=options.epsilon, degree=1)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise CorrespondenceError(f"cannot fit the RBF warp to the correspondences: {exc}") from None
    return lambda P: np.asarray(P, float) + rbf(np.asarray(P, float))


def _neighbourhoods(F: np.ndarray, n: int, rings: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(i, j)`` with ``j`` within ``rings`` edges of ``i`` (i != j), and each
    vertex's first neighbour (``-1`` when it has none)."""
    rows = np.concatenate([F[:, 0], F[:, 1], F[:, 2], F[:, 1], F[:, 2], F[:, 0]])
    cols = np.concatenate([F[:, 1], F[:, 2], F[:, 0], F[:, 0], F[:, 1], F[:, 2]])
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    A.data[:] = 1.0
    R = A.copy()
    for _ in range(rings - 1):
        R = R + R @ A
    R = R.tocoo()
    keep = R.row != R.col
    first = np.full(n, -1, dtype=np.int64)
    A = A.tocsr()
    has = np.diff(A.indptr) > 0
    first[has] = A.indices[A.indptr[:-1][has]]
    return np.stack([R.row[keep], R.col[keep]]), first


def local_maps(S: np.ndarray, D: np.ndarray, F: np.ndarray, frames: str = "principal") -> np.ndarray:
    """Per-vertex linear maps (n, 3, 3) turning a source motion vector into the deformed
    source's: ``M' = S_xyz . (W_D R) . (O_W R) . M`` (the seed's motion-vector transfer).

    ``frames="principal"``: the frames are the principal axes of the 2-ring's best linear
    map ``J`` (``ΔD ≈ J ΔS``, least squares), ``J = U Σ Vᵀ``: ``O_W R = Vᵀ``, ``W_D R = U`` and
    the size ratios ``S = Σ`` (clamped to a factor 5 of their median; where the 2-ring is
    planar, the normal's ratio is the mean of the in-plane ones). ``frames="surface"``:
    the seed's literal frames (vertex normal, tangent towards the first neighbour) and
    per-axis ratios of the 2-ring's bounding boxes in them.

    Parameters
    ----------
    S, D : ndarray, float64, (n, 3)
        Source and deformed source vertices (same topology ``F``).
    """
    n = len(S)
    (i, j), first = _neighbourhoods(F, n)
    dS, dD = S[j] - S[i], D[j] - D[i]
    if frames == "principal":
        C = np.zeros((n, 3, 3))
        B = np.zeros((n, 3, 3))
        np.add.at(C, i, dS[:, :, None] * dS[:, None, :])
        np.add.at(B, i, dD[:, :, None] * dS[:, None, :])
        scale = np.trace(C, axis1=1, axis2=2)
        valid = scale > 0
        C[valid] += 1e-13 * scale[valid, None, None] * np.eye(3)
        J = np.tile(np.eye(3), (n, 1, 1))
        J[valid] = B[valid] @ np.linalg.inv(C[valid])
        U, sig, Vt = np.linalg.svd(J)
        # A planar 2-ring says nothing about the normal: there, scale it by the mean of the
        # in-plane ratios, and keep the map orientation-preserving.
        eig = np.linalg.eigvalsh(C)
        planar = valid & (eig[:, 0] <= 1e-9 * scale)
        sig[planar, 2] = np.sqrt(sig[planar, 0] * sig[planar, 1])
        flip = planar & (np.linalg.det(U) * np.linalg.det(Vt) < 0)
        U[flip, :, 2] *= -1
        med = np.median(sig[valid]) if valid.any() else 1.0
        sig = np.clip(sig, med / 5, med * 5)
        return U @ (sig[:, :, None] * Vt)
    frames_o = _surface_frames(S, F, first)
    frames_d = _surface_frames(D, F, first)
    lo = np.einsum("kab,kb->ka", frames_o[i], dS)  # 2-ring offsets in the local frames
    ld = np.einsum("kab,kb->ka", frames_d[i], dD)
    size_o, size_d = _box_size(lo, i, n), _box_size(ld, i, n)
    flat = size_o <= 1e-9 * size_o.max(axis=1, keepdims=True)  # e.g. no depth in a planar patch
    ratio = size_d / np.where(flat, 1.0, size_o)
    # A degenerate axis takes the mean of the others' ratios (isotropic there).
    fill = np.where(flat, 1.0, ratio).prod(axis=1) ** (1.0 / np.maximum((~flat).sum(axis=1), 1))
    ratio = np.where(flat, fill[:, None], ratio)
    # M' = W_D R . S . O_W R . M, with the frames' rows the local axes.
    return np.transpose(frames_d, (0, 2, 1)) @ (ratio[:, :, None] * frames_o)


def _surface_frames(V: np.ndarray, F: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Rows: local x (towards the first neighbour, in the tangent plane), y, z (normal)."""
    normal, _ = vertex_normals(V, F)
    nb = np.where(first >= 0, first, 0)
    t = V[nb] - V
    t -= np.einsum("ij,ij->i", t, normal)[:, None] * normal
    length = np.linalg.norm(t, axis=1)
    ok = length > 1e-15
    t[ok] /= length[ok, None]
    t[~ok] = np.eye(3)[np.argmin(np.abs(normal[~ok]), axis=1)]  # any tangent will do
    y = np.cross(normal, t)
    return np.stack([t, y, normal], axis=1)


def _box_size(local: np.ndarray, i: np.ndarray, n: int) -> np.ndarray:
    hi = np.zeros((n, 3))
    lo = np.zeros((n, 3))  # the vertex itself (offset 0) is in its box
    np.maximum.at(hi, i, local)
    np.minimum.at(lo, i, local)
    return hi - lo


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
                centre: np.ndarray, options: CloneOptions = CloneOptions()) -> SurfaceMap:
    """Dense correspondence of the target vertices ``T`` (n, 3) on the deformed source ``D``.

    Cylindrical projection first (step 3 of the seed); the nearest surface point where the
    target's normal ``T_normals`` (n, 3) is more than ``max_angle_deg`` from the cylinder's
    radial direction, where the ray meets no triangle, or where the ray's point is much
    farther than the nearest one (a fold of the surface in between).

    Parameters
    ----------
    allowed : list of (ndarray, ndarray)
        Pairs ``(source face indices, rows of T)``: the rows land only on those faces
        (a target part on the source part of its name).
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
        use_cyl = (cyl_tri >= 0) & (cos >= np.cos(np.radians(options.max_angle_deg)))
        use_cyl &= cyl_gap <= 2.0 * near_d + 1e-6
        tri = np.where(use_cyl, cyl_tri, near_tri)
        b = np.where(use_cyl[:, None], cyl_bary, near_bary)
        pt = np.einsum("ij,ijk->ik", b, D[sub[tri]])
        dist = np.linalg.norm(pt - P, axis=1)
        covered = dist <= options.max_distance
        triangle[rows] = part_faces[tri]
        bary[rows] = b
        distance[rows] = dist
        method[rows] = np.where(covered, np.where(use_cyl, CYLINDER, NEAREST), UNCOVERED)
    return SurfaceMap(triangle, bary, distance, method)


def _part_groups(source: Rig, target_faces: np.ndarray, target_face_part: np.ndarray, target_parts: list[str],
                 n_target: int):
    """Pairs (source face indices, target vertex rows): a target part lands on the source
    part of the same name, or on the source's skin."""
    vertex_part = np.full(n_target, -1, dtype=np.int64)
    for k in range(len(target_parts)):
        vertex_part[np.unique(target_faces[target_face_part == k])] = k
    skin = source.part_names.index(source.skin_part)
    groups = {}
    for k, name in enumerate(target_parts):
        s = source.part_names.index(name) if name in source.part_names else skin
        if not (source.face_part == s).any():
            s = skin
        groups.setdefault(s, []).append(np.flatnonzero(vertex_part == k))
    loose = np.flatnonzero(vertex_part < 0)
    if len(loose):
        groups.setdefault(skin, []).append(loose)
    return [(np.flatnonzero(source.face_part == s), np.concatenate(rows)) for s, rows in groups.items()]


def motion_vector_transfer(deltas: np.ndarray, maps: np.ndarray, F: np.ndarray, smap: SurfaceMap) -> np.ndarray:
    """Target deltas (K, n_target, 3): each source motion vector adjusted by its local map
    (n_source, 3, 3), then mixed with the barycentric coordinates of ``smap``; zero where
    the target is not covered."""
    adjusted = np.einsum("nij,knj->kni", maps, deltas)
    corners = F[smap.triangle]
    out = np.einsum("nc,kncj->knj", smap.bary, adjusted[:, corners])
    out[:, ~smap.covered] = 0.0
    return out


def _deformation_gradients(V: np.ndarray, F: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    """Sumner & Popović's per-triangle gradients (K, m, 3, 3): ``Q = Ṽ V⁻¹`` with
    ``V = [e1, e2, e1×e2/√|e1×e2|]`` (their eq. 3-4)."""

    def frame(X):
        e1, e2 = X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]
        n = np.cross(e1, e2)
        n /= np.sqrt(np.maximum(np.linalg.norm(n, axis=1), 1e-30))[:, None]
        return np.stack([e1, e2, n], axis=-1)

    base = frame(V)
    det = np.abs(np.linalg.det(base))
    inv = np.zeros_like(base)
    good = det > 1e-30
    inv[good] = np.linalg.inv(base[good])
    return np.stack([frame(V + d) @ inv for d in deltas])


def _transfer_dt(source: Rig, target: Rig, groups: list, D: np.ndarray, maps: np.ndarray, smap: SurfaceMap,
                 anchor: np.ndarray, options: CloneOptions) -> np.ndarray:
    """Deformation transfer with each target triangle's source gradient the mean of those
    at four points inside it (the centroid and towards each corner), each at its nearest
    point of the deformed source."""
    T, TF = target.neutral, target.faces
    vertex_group = np.zeros(len(T), dtype=np.int64)
    for g, (_, rows) in enumerate(groups):
        vertex_group[rows] = g
    samples = np.array([[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4]], dtype=float)
    samples /= samples.sum(axis=1, keepdims=True)
    tri_of_face = np.zeros((len(TF), len(samples)), dtype=np.int64)
    covered = smap.covered[TF].all(axis=1)
    for g, (source_faces, _) in enumerate(groups):
        rows = np.flatnonzero(vertex_group[TF[:, 0]] == g)
        points = np.einsum("sj,ijk->isk", samples, T[TF[rows]]).reshape(-1, 3)  # (rows x 4 samples)
        tri, bary = closest_points(D, source.faces[source_faces], points)
        tri_of_face[rows] = source_faces[tri].reshape(len(rows), len(samples))
        gap = np.linalg.norm(np.einsum("ij,ijk->ik", bary, D[source.faces[source_faces[tri]]]) - points, axis=1)
        covered[rows] &= (gap <= options.max_distance).reshape(len(rows), len(samples)).all(axis=1)
    out = deformation_transfer(source, maps, T, TF, tri_of_face, covered, anchor)
    out[:, ~smap.covered] = 0.0
    return out


def deformation_transfer(source: Rig, maps: np.ndarray, T: np.ndarray, TF: np.ndarray, tri_of_face: np.ndarray,
                         covered_face: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """Target deltas (K, n, 3) by deformation transfer.

    Each target triangle takes the mean gradient ``Q`` of the source triangles its samples
    lie in (``tri_of_face``, (mt,) or (mt, s)), each carried into the target's frame by the
    local warp ``J`` (``Q' = J Q J⁻¹``, so the transfer is exact under an affine warp); the target's vertices solve
    ``min Σ_t area_t ||E_t(X) − Q'_t E_t(T)||²`` (one sparse factorization for all shapes).
    Uncovered triangles keep ``Q' = I``. Each connected piece's free translation is set so
    its mean motion equals ``anchor``'s (K, n, 3) mean over it.
    """
    K, n = len(source.names), len(T)
    tri_of_face = tri_of_face.reshape(len(TF), -1)
    gradients = _deformation_gradients(source.neutral, source.faces, source.deltas)
    J = maps[source.faces].mean(axis=1)
    Qs = J[None] @ gradients @ np.linalg.inv(J)[None]  # (K, m, 3, 3), in the target's frame
    Qp = sum(Qs[:, tri_of_face[:, s]] for s in range(tri_of_face.shape[1])) / tri_of_face.shape[1]
    Qp[:, ~covered_face] = np.eye(3)
    e1, e2 = T[TF[:, 1]] - T[TF[:, 0]], T[TF[:, 2]] - T[TF[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    w = np.sqrt(np.maximum(area, 1e-30))
    mt = len(TF)
    rows = np.concatenate([np.arange(mt), np.arange(mt), mt + np.arange(mt), mt + np.arange(mt)])
    cols = np.concatenate([TF[:, 1], TF[:, 0], TF[:, 2], TF[:, 0]])
    vals = np.concatenate([w, -w, w, -w])
    G = sp.csr_matrix((vals, (rows, cols)), shape=(2 * mt, n))
    L = (G.T @ G).tocsc()
    L = L + sp.identity(n, format="csc") * (1e-12 * L.diagonal().mean())
    from scipy.sparse.linalg import splu

    lu = splu(L)
    target_e1 = np.einsum("ktij,tj->kti", Qp, e1) * w[None, :, None]
    target_e2 = np.einsum("ktij,tj->kti", Qp, e2) * w[None, :, None]
    Y = np.concatenate([target_e1, target_e2], axis=1)  # (K, 2mt, 3)
    rhs = G.T @ Y.transpose(1, 0, 2).reshape(2 * mt, K * 3)
    X = lu.solve(np.asarray(rhs)).reshape(n, K, 3).transpose(1, 0, 2)
    out = X - T[None]
    _, labels = sp.csgraph.connected_components(G.T @ G, directed=False)
    for c in np.unique(labels):
        rows_c = labels == c
        out[:, rows_c] += (anchor[:, rows_c].mean(axis=1) - out[:, rows_c].mean(axis=1))[:, None]
    return out


def carry_embedding(embedding: LandmarkEmbedding, source: Rig, warp, target_V: np.ndarray,
                    target_F: np.ndarray, target_skin: np.ndarray) -> tuple[LandmarkEmbedding, np.ndarray]:
    """The source's landmark embedding on the target: each landmark's source point warped,
    then snapped to the nearest point of the target's skin triangles (``target_skin``).
    Also returns the warped points (L, 3), before snapping."""
    P = warp(embedding.points(source.neutral, source.faces))
    sub = target_F[target_skin]
    tri, bary = closest_points(target_V, sub, P)
    carried = LandmarkEmbedding(target_skin[tri], bary, embedding.mask.copy(),
                                None if embedding.contour is None else embedding.contour.copy())
    return carried, P


def clone_rig(source: Rig, target: Rig, source_points: np.ndarray, target_points: np.ndarray,
              options: CloneOptions = CloneOptions()) -> CloneResult:
    """Give ``target`` (a rig or a bare mesh as a rig with no shapes) ``source``'s blendshapes.

    Parameters
    ----------
    source : Rig
        The rig whose expressions are cloned (metres, +Y up, facing +Z).
    target : Rig
        The character's neutral (same conventions); its own blendshapes, if any, are replaced.
    source_points, target_points : ndarray, float64, (m, 3)
        Corresponding points on the two neutrals, metres, ``m >= 4``.

    Raises
    ------
    CorrespondenceError
        If the correspondences cannot determine a warp.
    """
    seconds = {}
    clock = time.perf_counter()
    warp = rbf_warp(source_points, target_points, options)
    D = warp(source.neutral)
    affine = fit_affine(np.asarray(source_points, float), np.asarray(target_points, float))
    seconds["warp"] = time.perf_counter() - clock

    clock = time.perf_counter()
    T, TF = target.neutral, target.faces
    T_normals, _ = vertex_normals(T, TF)
    centre = D.mean(axis=0)
    groups = _part_groups(source, TF, target.face_part, target.part_names, len(T))
    smap = surface_map(D, source.faces, T, T_normals, groups, centre, options)
    seconds["correspondence"] = time.perf_counter() - clock

    clock = time.perf_counter()
    maps = local_maps(source.neutral, D, source.faces, options.frames)
    deltas = motion_vector_transfer(source.deltas, maps, source.faces, smap)
    if options.method == "dt":
        deltas = _transfer_dt(source, target, groups, D, maps, smap, deltas, options)
    seconds["transfer"] = time.perf_counter() - clock

    target_skin = np.flatnonzero(target.face_part == target.part_names.index(target.skin_part))
    embedding = None
    residual = float("nan")
    if source.embedding is not None:
        embedding, P = carry_embedding(source.embedding, source, warp, T, TF, target_skin)
        mask = source.embedding.mask
        residual = float(np.sqrt(np.mean(np.sum((P[mask] - embedding.points(T, TF)[mask]) ** 2, axis=1))))
    rig = Rig(T, deltas, list(source.names), TF, target.face_part, list(target.part_names), embedding)
    return CloneResult(rig, smap, D, affine, residual, seconds)

