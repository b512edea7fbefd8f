"""The One Euro filter (Casiez, Roussel, Vogel, CHI 2012), vectorized over landmarks.

A first-order low-pass whose cutoff rises with speed: ``f_c = f_min + β |ẋ|``, so a
still face does not jitter and a fast one does not lag. Speeds are measured in face
sizes per second (the tracked region's width), so one ``β`` suits near and far faces.
The defaults were chosen on the astronaut photo played as video (still with sensor-like
noise, and swaying at 1 Hz) and on the shared footage: a still face's jitter a small
fraction of a pixel, near MediaPipe's, and a moving face followed as closely as MediaPipe's
own filter follows it; a lower ``β`` held the landmarks back on every expression, and the
character made the performer's face a fraction of a frame late.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return 1.0 / (1.0 + tau / dt)


@dataclass(frozen=True)
class OneEuroParams:
    """Filter parameters.

    Attributes
    ----------
    min_cutoff : float
        Hz: the cutoff of a still face (lower = less jitter, more lag at rest).
    beta : float
        How fast the cutoff rises with speed (per face size per second).
    d_cutoff : float
        Hz: the cutoff of the speed estimate.
    """

    min_cutoff: float = 0.05
    beta: float = 100.0
    d_cutoff: float = 1.0


class OneEuroFilter:
    """Causal One Euro filter over arrays of points (e.g. (478, 2) pixels)."""

    def __init__(self, params: OneEuroParams = OneEuroParams()):
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._x = None
        self._dx = None
        self._t = None

    def __call__(self, x: np.ndarray, t: float, scale: float = 1.0) -> np.ndarray:
        """Filter the points ``x`` observed at time ``t`` (seconds); ``scale`` is the face
        size in the same units as ``x``."""
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or t <= self._t:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            return x.copy()
        dt = t - self._t
        p = self.params
        dx = (x - self._x) / dt / max(scale, 1e-9)
        a_d = _alpha(p.d_cutoff, dt)
        self._dx = a_d * dx + (1 - a_d) * self._dx
        speed = np.linalg.norm(self._dx, axis=-1, keepdims=True) if x.ndim > 1 else np.abs(self._dx)
        a = _alpha(p.min_cutoff + p.beta * speed, dt)
        self._x = a * x + (1 - a) * self._x
        self._t = t
        return self._x.copy()
