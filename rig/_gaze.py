"""The eyes' gaze of a performance: each eye's rotation, from the weights of the shapes
that turn it (the ARKit eyeLook* shapes) and how far the rig turns it at weight 1.

What a viewer reads as gaze is where the pupil points: for each eye part and shape, the
rotation that takes the direction from the eyeball's centre to its front cap (the
vertices within a fifth of the radius of its +Z pole) to that direction under the shape at
weight 1. A performance's gaze is the weights' sum of those rotation vectors, each eye in
its own part — the linear blend the blendshapes themselves make.
"""

from __future__ import annotations

import numpy as np

from rig._rig import Rig, part_role


def _pupil_rotation(P: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) turning the eyeball ``P`` (n, 3)'s pupil direction to that of
    ``P + D`` (the eyeball's centre: its vertices' mean)."""
    centre = P.mean(axis=0)
    rel = P - centre
    radius = float(np.linalg.norm(rel, axis=1).mean())
    cap = rel[:, 2] >= 0.8 * radius
    if not cap.any() or radius <= 0:
        return np.zeros(3)
    d0 = rel[cap].mean(axis=0)
    d1 = d0 + D[cap].mean(axis=0)
    d0, d1 = d0 / np.linalg.norm(d0), d1 / np.linalg.norm(d1)
    axis = np.cross(d0, d1)
    s = float(np.linalg.norm(axis))
    if s <= 1e-12:
        return np.zeros(3)
    return axis / s * np.arctan2(s, float(d0 @ d1))


def eye_parts(rig: Rig) -> tuple[str, str] | None:
    """The rig's left and right eye parts (the character's left: +X; where a side has several,
    such as a sclera and a cornea, the one of most vertices), or None without one each side."""
    sides: dict[bool, list[tuple[int, str]]] = {True: [], False: []}
    for p in rig.part_names:
        if part_role(p) == "eye" and (rig.face_part == rig.part_names.index(p)).any():
            v = rig.vertices_of_part(p)
            sides[bool(rig.neutral[v, 0].mean() > 0)].append((len(v), p))
    if not sides[True] or not sides[False]:
        return None
    return max(sides[True])[1], max(sides[False])[1]


def eye_rotations(rig: Rig) -> np.ndarray | None:
    """(2, K, 3): each eye's pupil rotation vector (rig space, radians) per unit weight of
    each shape, left eye first; None when the rig has no pair of eye parts."""
    parts = eye_parts(rig)
    if parts is None:
        return None
    out = np.zeros((2, len(rig.names), 3))
    for e, part in enumerate(parts):
        v = rig.vertices_of_part(part)
        P = rig.neutral[v]
        for k in range(len(rig.names)):
            d = rig.deltas[k, v]
            if np.abs(d).max() > 0:
                out[e, k] = _pupil_rotation(P, d)
    return out


def gaze(rig: Rig, weights: np.ndarray) -> np.ndarray | None:
    """Each eye's rotation per frame, (T, 2, 3) rotation vectors in the head's frame (rig
    space, radians; left eye first), NaN where the weights are; None without eye parts.

    Parameters
    ----------
    weights : ndarray, float, (T, K)
        The rig's weights, NaN rows where a frame has no face.
    """
    per_shape = eye_rotations(rig)
    if per_shape is None:
        return None
    return np.einsum("tk,ekd->ted", np.asarray(weights, dtype=np.float64), per_shape)
