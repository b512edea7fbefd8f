"""Eyelids that do not pass through each other: a cloned blink whose upper lid would come
down past the lower one (the target's eyes open narrower than the source's, or the lid's
outer half travels farther than its middle) is scaled down, column by column along the
eye, until at each of the tracker's lid landmark pairs the lids just meet."""

from __future__ import annotations

import numpy as np

#: Per eye (FaceMesh order): the corners (outer, inner) and the upper/lower lid landmark
#: pairs between them, outer to inner.
EYES = (
    ((33, 133), ((161, 163), (160, 144), (159, 145), (158, 153), (157, 154))),
    ((263, 362), ((388, 390), (387, 373), (386, 374), (385, 380), (384, 381))),
)
#: How far a blink is scaled: down to half (a lid pair measured wrongly stays plausible),
#: never up (a blink that stops a hair short is not seen; the tracker's lid points on a
#: closed eye are not quite together either).
SCALE_RANGE = (0.5, 1.0)


def close_lids(deltas: np.ndarray, names, V: np.ndarray, F: np.ndarray, landmarks) -> np.ndarray:
    """``deltas`` with each eyeBlink shape scaled so that its lids do not pass each other.

    The eye is the one whose lids the shape moves most. At each of its lid pairs of
    ``landmarks`` (a :class:`rig.LandmarkEmbedding` of the tracker's landmarks on the mesh
    ``V``, ``F``) the blink's closure is the upper point's travel towards the lower one
    along the line between them at rest, over that gap; a pair closed past 1 takes the
    scale that brings it to 1 (within :data:`SCALE_RANGE`). Each vertex's motion is scaled
    by the scale at its place along the eye's corner-to-corner line, linear between pairs
    and held beyond the outer ones. Unchanged without those landmarks.
    """
    if landmarks is None or len(landmarks.triangle) < 468:
        return deltas
    out = deltas.copy()
    rest = landmarks.points(V, F)
    for name in ("eyeBlinkLeft", "eyeBlinkRight"):
        if name not in names:
            continue
        k = list(names).index(name)
        moved = landmarks.points(deltas[k], F)  # the shape's motion at each landmark
        eyes = [(corners, [p for p in pairs if landmarks.mask[p[0]] and landmarks.mask[p[1]]])
                for corners, pairs in EYES if landmarks.mask[list(corners)].all()]
        eyes = [(c, p) for c, p in eyes if p]
        if not eyes:
            continue
        (outer, inner), pairs = max(eyes, key=lambda e: max(np.linalg.norm(moved[u]) for u, _ in e[1]))
        axis = rest[inner] - rest[outer]
        length = float(axis @ axis)
        if length < 1e-10:
            continue
        where, scale = [], []
        for upper, lower in pairs:
            line = rest[upper] - rest[lower]
            gap = float(np.linalg.norm(line))
            closure = -float(np.dot(moved[upper] - moved[lower], line / max(gap, 1e-12)))
            where.append(float((0.5 * (rest[upper] + rest[lower]) - rest[outer]) @ axis) / length)
            scale.append(float(np.clip(gap / closure, *SCALE_RANGE)) if gap > 1e-4 and closure > gap else 1.0)
        if min(scale) >= 1.0:
            continue
        order = np.argsort(where)
        t = (V - rest[outer]) @ axis / length
        out[k] = deltas[k] * np.interp(t, np.asarray(where)[order], np.asarray(scale)[order])[:, None]
    return out
