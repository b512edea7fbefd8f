"""The eyes' gaze of a performance: each eye's rotation, from the weights of the shapes
that turn it (the ARKit eyeLook* shapes) and how far the rig turns it at weight 1.

What a viewer reads as gaze is where the pupil points, which turns with the eyeball: for
each eye part and shape, the rotation of the eyeball's least-squares rigid motion under the
shape at weight 1 (not the direction from its resting centre to its front, which a pivot
behind the centre, as the default head's, makes turn further). A performance's gaze is
the weights' sum of those rotation vectors, each eye in its own part — the linear blend
the blendshapes themselves make.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig._parts import rigid_motions
from rig._rig import Rig, part_role


def _pupil_rotation(P: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of the eyeball ``P`` (n, 3) under ``D``: the rotation of its
    least-squares rigid motion, which the pupil's direction turns by wherever the eyeball
    pivots (the default head's face units turn it about a point behind its middle)."""
    R, _, _ = rigid_motions(P, D[None])
    return cv2.Rodrigues(R[0])[0].ravel()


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
