"""Step 4 of expression cloning: the motion transferred onto the target. Motion-vector
transfer (Noh & Neumann 2001, as Dinghuang Ji's *Physical based Rigging* describes it):
each source motion vector turned into the deformed source's local frame and scaled by the
ratio of the local sizes, ``M' = S . (W_D R) (O_W R) . M``, then mixed onto the target
with the barycentric coordinates of the dense correspondence. Deformation transfer
(Sumner & Popović 2004): each triangle's deformation gradient carried into the target's
frame, and a Poisson solve for the target's vertices."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rig._correspondence import SurfaceMap
from rig._mesh import vertex_normals
from rig._rig import Rig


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
    source's: ``M' = S_xyz . (W_D R) . (O_W R) . M`` (motion-vector transfer, Noh & Neumann 2001).

    ``frames="principal"``: the frames are the principal axes of the 2-ring's best linear
    map ``J`` (``ΔD ≈ J ΔS``, least squares), ``J = U Σ Vᵀ``: ``O_W R = Vᵀ``, ``W_D R = U`` and
    the size ratios ``S = Σ`` (clamped to a factor 5 of their median; where the 2-ring is
    planar, the normal's ratio is the mean of the in-plane ones). ``frames="surface"``:
    the paper's literal frames (vertex normal, tangent towards the first neighbour) and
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
