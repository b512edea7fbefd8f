"""A clean lower edge for a head cut off at the neck.

A scanned or sculpted head usually ends in a ragged neck boundary (the default head's
notches span 1.6 cm). For display the renderer cuts the mesh along a horizontal plane
(rig space) just above the boundary's highest point: triangles below go, triangles across
are clipped, and each new vertex sits on an edge at a fixed fraction, so that the edge
stays straight on the rest mesh and follows the deformation smoothly.
"""

from __future__ import annotations

import numpy as np

#: A boundary loop is a neck cut when it spans at most this fraction of the mesh's height
#: and lies in its lowest quarter (a face mask's outline spans most of the height).
NECK_SPAN = 0.15
#: How far above the boundary's highest vertex the cut goes (metres).
NECK_CLEARANCE = 0.002


def neck_cut(rest: np.ndarray, faces: np.ndarray) -> float | None:
    """The height (rig space, +Y up) at which to cut the neck, None when the mesh has no
    neck boundary (closed, or a face mask)."""
    from rig import boundary_loops

    lo, hi = rest[:, 1].min(), rest[:, 1].max()
    height = hi - lo
    best = None
    for loop in boundary_loops(np.asarray(faces)):
        y = rest[loop, 1]
        if len(loop) >= 8 and y.max() - y.min() <= NECK_SPAN * height and y.max() <= lo + 0.25 * height:
            best = max(best or -np.inf, float(y.max()))
    if best is None:
        return None
    cut = best + NECK_CLEARANCE
    # No vertex exactly on the plane: clipped triangles then have no zero-area pieces.
    on = np.abs(rest[:, 1] - cut) < 1e-6
    return cut + (2e-6 if on.any() else 0.0)


def clip_below(rest: np.ndarray, tris: np.ndarray, height: float):
    """Clip triangles ``tris`` (m, 3) of ``rest`` to the half-space y >= ``height``.

    Returns ``(a, b, t, local)``: the clipped mesh's vertices are ``(1 - t) V[a] + t V[b]``
    for any vertex positions ``V`` (original vertices have a == b, t == 0), and ``local``
    (k, 3) its triangles in those vertices. Winding is kept.
    """
    tris = np.asarray(tris, dtype=np.int64)
    above = rest[:, 1] >= height
    keep = above[tris].all(axis=1)
    cross = above[tris].any(axis=1) & ~keep
    # The rig's vertices that stay come first (vectorized: nearly every triangle is kept
    # whole); the few crossing triangles add the points where the plane cuts their edges.
    crossing = tris[cross]
    kept = np.unique(np.concatenate([tris[keep].ravel(), crossing[above[crossing]]]))
    a_list, b_list, t_list = kept.tolist(), kept.tolist(), [0.0] * len(kept)
    cuts: dict[tuple[int, int], int] = {}

    def vertex(i: int, j: int) -> int:
        """Index of vertex i (kept), or of the cut on edge (i, j), i above and j below."""
        if i == j or rest[i, 1] == height:  # the cut passes through vertex i itself
            return int(np.searchsorted(kept, i))
        key = (i, j)
        if key not in cuts:
            cuts[key] = len(a_list)
            a_list.append(i)
            b_list.append(j)
            t_list.append((height - rest[i, 1]) / (rest[j, 1] - rest[i, 1]))
        return cuts[key]

    out = []
    for tri in crossing.tolist():
        poly = []
        for k in range(3):  # Sutherland-Hodgman against one plane
            p, q = tri[k], tri[(k + 1) % 3]
            if above[p]:
                poly.append(vertex(p, p))
            if above[p] != above[q]:
                poly.append(vertex(p, q) if above[p] else vertex(q, p))
        poly = [v for k, v in enumerate(poly) if v != poly[k - 1]]  # a vertex on the plane once
        out += [[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)]
    local = np.concatenate([np.searchsorted(kept, tris[keep]), np.asarray(out, dtype=np.int64).reshape(-1, 3)])
    return (np.asarray(a_list, dtype=np.int64), np.asarray(b_list, dtype=np.int64), np.asarray(t_list),
            local.astype(np.int64))
