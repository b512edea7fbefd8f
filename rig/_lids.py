"""Eyelids that do not pass through each other: a cloned blink whose upper lid would come
down past the lower one (the target's eyes open narrower than the source's) is scaled
down until, at the middle of the eye, the lids just meet."""

from __future__ import annotations

import numpy as np

#: The tracker's landmarks at the middle of each eye's upper and lower lid (FaceMesh order).
LID_MIDDLES = ((159, 145), (386, 374))
#: How far a blink is scaled: down to half (a lid pair measured wrongly stays plausible),
#: never up (a blink that stops a hair short is not seen; the tracker's lid points on a
#: closed eye are not quite together either).
SCALE_RANGE = (0.5, 1.0)


def close_lids(deltas: np.ndarray, names, V: np.ndarray, F: np.ndarray, landmarks) -> np.ndarray:
    """``deltas`` with each eyeBlink shape that would close the lids it moves most past
    each other scaled down so that it closes them exactly: the gap between the upper and
    lower lid's middle points of ``landmarks`` (a :class:`rig.LandmarkEmbedding` of the
    tracker's landmarks on the mesh ``V``, ``F``), along the line between them at rest,
    falls to zero. Unchanged without those landmarks."""
    if landmarks is None or len(landmarks.triangle) < 468:
        return deltas
    out = deltas.copy()
    rest = landmarks.points(V, F)
    pairs = [(u, l) for u, l in LID_MIDDLES if landmarks.mask[u] and landmarks.mask[l]]
    for name in ("eyeBlinkLeft", "eyeBlinkRight"):
        if name not in names or not pairs:
            continue
        k = list(names).index(name)
        moved = landmarks.points(deltas[k], F)  # the shape's motion at each landmark
        upper, lower = max(pairs, key=lambda p: np.linalg.norm(moved[p[0]]))
        axis = rest[upper] - rest[lower]
        gap = float(np.linalg.norm(axis))
        closure = -float(np.dot(moved[upper] - moved[lower], axis / max(gap, 1e-12)))
        if gap > 1e-4 and closure > 1e-4:
            out[k] = deltas[k] * float(np.clip(gap / closure, *SCALE_RANGE))
    return out
