"""The lip line in expression cloning: which side of the mouth a vertex belongs to.

Closed lips touch. A target vertex on the upper lip's inner rim lies a fraction of a
millimetre from the lower lip, so the dense correspondence, given a warp good to a
millimetre, may place it on the source's lower lip; ``jawOpen`` then pulls it down with the
jaw and tears the triangles between the lips, and pucker and funnel crumple them. Along the
surface, though, the two lips are far apart: they meet only at the mouth's corners (or deep
in the mouth bag). So near the mouth each vertex, on both heads, is labelled upper or lower
by which lip's landmarks it is nearer along the surface (``rig._falloff.surface_distance``),
and the dense correspondence places upper-lip target vertices on source triangles off the
lower lip, and lower-lip ones off the upper lip.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rig._closest import closest_points
from rig._falloff import surface_distance

#: FaceMesh landmarks of the upper and lower lip's outer contour, corners left out (the inner
#: contour's points lie where the lips touch, where a carried landmark may land on either).
UPPER_LIP = (185, 40, 39, 37, 0, 267, 269, 270, 409)
LOWER_LIP = (146, 91, 181, 84, 17, 314, 405, 321, 375)
#: The outer mouth corners, whose distance is the mouth's width.
CORNERS = (61, 291)
#: FaceMesh landmarks of the upper and lower lip's inner contour, corners left out.
UPPER_INNER = (191, 80, 81, 82, 13, 312, 311, 310, 415)
LOWER_INNER = (95, 88, 178, 87, 14, 317, 402, 318, 324)

#: Vertex labels.
REST, UPPER, LOWER = 0, 1, 2


def lip_sides(V: np.ndarray, F: np.ndarray, skin: np.ndarray, landmarks: np.ndarray, mask: np.ndarray,
              reach: float = 0.6, margin: float = 0.05) -> np.ndarray:
    """Labels (n,) of the vertices: ``UPPER`` or ``LOWER`` for skin vertices within ``reach``
    mouth widths of the mouth's centre, by the lip nearer along the skin; ``REST`` elsewhere.

    Parameters
    ----------
    V, F : the mesh; ``skin`` the skin triangles (indices into ``F``).
    landmarks : ndarray, (478, 3)
        The face's landmarks on the mesh; ``mask`` (478,) those that are placed.
    """
    from scipy.spatial import cKDTree

    labels = np.zeros(len(V), dtype=np.int8)
    upper = [i for i in UPPER_LIP if mask[i]]
    lower = [i for i in LOWER_LIP if mask[i]]
    if len(upper) < 3 or len(lower) < 3 or not mask[list(CORNERS)].all():
        return labels
    width = float(np.linalg.norm(landmarks[CORNERS[0]] - landmarks[CORNERS[1]]))
    centre = landmarks[upper + lower].mean(axis=0)
    T = F[skin]
    vertices = np.unique(T)
    near = vertices[np.linalg.norm(V[vertices] - centre, axis=1) < reach * width]
    if len(near) == 0 or width <= 0:
        return labels
    tree = cKDTree(V[vertices])
    seeds = [vertices[tree.query(landmarks[ids])[1]] for ids in (upper, lower)]
    d_up, d_lo = (surface_distance(V, T, s) for s in seeds)
    # Only where one lip is clearly the nearer: the mouth bag between them stays unsplit.
    gap = d_lo[near] - d_up[near]
    labels[near] = np.where(gap > margin * width, UPPER, np.where(gap < -margin * width, LOWER, REST))
    return labels


def split_lips(groups: list, skin_source_faces: np.ndarray, source_faces: np.ndarray,
               source_labels: np.ndarray, target_labels: np.ndarray) -> list:
    """``groups`` (pairs of source face indices and target vertex rows, ``rig._correspondence
    .part_groups``) with the skin's split three ways: upper-lip target vertices onto the
    source skin off the lower lip, lower-lip ones off the upper lip, the rest onto all of it."""
    out = []
    for faces, rows in groups:
        if not np.array_equal(faces, skin_source_faces):
            out.append((faces, rows))
            continue
        corner = source_labels[source_faces[faces]]
        for side, other in ((UPPER, LOWER), (LOWER, UPPER)):
            mine = rows[target_labels[rows] == side]
            if len(mine):
                out.append((faces[~(corner == other).all(axis=1)], mine))
        rest = rows[target_labels[rows] == REST]
        if len(rest):
            out.append((faces, rest))
    return out


def inner_lips_on_their_lips(V: np.ndarray, F: np.ndarray, skin: np.ndarray, embedding):
    """``embedding`` (a :class:`rig.LandmarkEmbedding` of the mesh ``V``, ``F``) with each
    inner-lip landmark on its own lip: snapped to the nearest point of the ``skin`` triangles
    (indices into ``F``) that have no corner on the other lip (:func:`lip_sides`). Closed
    lips touch, so a carried landmark of the lower lip's rim can land on the upper lip (or
    stay there when the triangles between the lips are cut); jawOpen then leaves it behind
    with the upper lip, and a fit of the clone reads the mouth as shut. Unchanged where the
    lips are not found."""
    P = embedding.points(V, F)
    labels = lip_sides(V, F, skin, P, embedding.mask)
    if not (labels == UPPER).any() or not (labels == LOWER).any():
        return embedding
    triangle, bary = embedding.triangle.copy(), embedding.bary.copy()
    corner = labels[F[skin]]
    for ids, other in ((UPPER_INNER, LOWER), (LOWER_INNER, UPPER)):
        ids = [i for i in ids if embedding.mask[i]]
        allowed = skin[~(corner == other).any(axis=1)]
        if ids and len(allowed):
            tri, b = closest_points(V, F[allowed], P[ids])
            triangle[ids], bary[ids] = allowed[tri], b
    return replace(embedding, triangle=triangle, bary=bary)
