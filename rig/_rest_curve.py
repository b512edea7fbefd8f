"""The rest shape between a video's frames: the substeps of a frame follow a quintic Hermite
curve through the frame's two rest shapes whose velocity and acceleration do not jump at a
frame (a jump in either sets stiff tissue ringing at the frame rate), from backward
differences only, so that a frame is simulated when it arrives."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RestCurve:
    """Where the rest shape's curve between frames (a quintic Hermite) starts the next frame:
    the rest at the last frame's start and end, a substep before its end, and its velocity
    and acceleration there (per frame), for the nodes ``rows`` ("all" or "free")."""

    rows: str
    start: np.ndarray
    end: np.ndarray
    before: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def rest_jet(r0, r1, curve):
    """The rest curve's velocity and acceleration (per frame) at the frame's start and end:
    at the end second-order backward differences (exact for a parabola), at the start the
    last frame's end; the first frame, without one, moves steadily."""
    if curve is None:
        v = r1 - r0
        return v, np.zeros_like(v), v, np.zeros_like(v)
    return (curve.velocity, curve.acceleration, 1.5 * r1 - 2.0 * r0 + 0.5 * curve.start,
            r1 - 2.0 * r0 + curve.start)


def quintic_weights(alpha: float) -> np.ndarray:
    """The quintic Hermite curve's weights at ``alpha`` of its end points and derivatives,
    in the order ``p0, v0, a0, p1, v1, a1`` (exactly ``p1`` at 1)."""
    t2 = alpha * alpha
    t3 = t2 * alpha
    t4, t5 = t3 * alpha, t3 * t2
    return np.array([1 - 10 * t3 + 15 * t4 - 6 * t5, alpha - 6 * t3 + 8 * t4 - 3 * t5, 0.5 * (t2 - 3 * t3 + 3 * t4 - t5),
                     10 * t3 - 15 * t4 + 6 * t5, -4 * t3 + 7 * t4 - 3 * t5, 0.5 * (t3 - 2 * t4 + t5)])


def quintic(alpha, p0, v0, a0, p1, v1, a1):
    """The quintic Hermite curve from ``p0`` to ``p1`` with first and second derivatives
    ``v0``, ``a0`` and ``v1``, ``a1`` (per unit of ``alpha``) at its ends, at ``alpha``."""
    w = quintic_weights(alpha)
    out = w[0] * p0
    for weight, part in zip(w[1:], (v0, a0, p1, v1, a1)):
        out += weight * part
    return out
