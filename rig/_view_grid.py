"""Splines over a grid of view directions (yaw x pitch), as the landmark embedding reads
its view offsets and view scores (:class:`rig.LandmarkEmbedding`)."""

from __future__ import annotations

import math

import numpy as np


def view_angles(c: np.ndarray) -> tuple[float, float]:
    """Yaw and pitch (degrees) of the direction to the camera's centre ``c`` (rig space)."""
    x, y, z = float(c[0]), float(c[1]), float(c[2])
    yaw = math.degrees(math.atan2(x, z))
    return yaw, math.degrees(math.asin(max(-1.0, min(1.0, y / max(math.sqrt(x * x + y * y + z * z), 1e-12)))))


def padded_grid(T: np.ndarray) -> np.ndarray:
    """A grid table (A, B, ...) padded by one linearly extrapolated direction on each side,
    as :func:`grid_spline` reads it."""
    T = np.concatenate([2 * T[:1] - T[1:2], T, 2 * T[-1:] - T[-2:-1]], axis=0)
    T = np.concatenate([2 * T[:, :1] - T[:, 1:2], T, 2 * T[:, -1:] - T[:, -2:-1]], axis=1)
    return np.ascontiguousarray(T)  # rows of the grid are sliced contiguously


def catmull_rom(u: float, h: float) -> np.ndarray:
    """(2, 4): the four Catmull-Rom weights at ``u`` in [0, 1] (the segment between the
    middle two of four points ``h`` apart) and their derivatives in position (``u`` / h)."""
    u2, u3 = u * u, u * u * u
    return np.array([[0.5 * (-u3 + 2 * u2 - u), 0.5 * (3 * u3 - 5 * u2 + 2), 0.5 * (-3 * u3 + 4 * u2 + u),
                      0.5 * (u3 - u2)],
                     [0.5 * (-3 * u2 + 4 * u - 1) / h, 0.5 * (9 * u2 - 10 * u) / h, 0.5 * (-9 * u2 + 8 * u + 1) / h,
                      0.5 * (3 * u2 - 2 * u) / h]])


def grid_spline(table: np.ndarray, xs: np.ndarray, ys: np.ndarray, x: float, y: float, gradient: bool):
    """A padded ``table`` (A + 2, B + 2, ...) over the grid ``xs`` (A,) x ``ys`` (B,)
    interpolated at (x, y) by Catmull-Rom splines, clamped to the grid, and (``gradient``)
    its derivatives in x and y (0 across a clamped edge); else None for those."""
    cx, cy = min(max(x, xs[0]), xs[-1]), min(max(y, ys[0]), ys[-1])
    i = min(int(np.searchsorted(xs, cx, side="right")) - 1, len(xs) - 2)
    j = min(int(np.searchsorted(ys, cy, side="right")) - 1, len(ys) - 2)
    hx, hy = xs[i + 1] - xs[i], ys[j + 1] - ys[j]
    wx = catmull_rom((cx - xs[i]) / hx, hx)
    wy = catmull_rom((cy - ys[j]) / hy, hy)
    # Along x over the four padded rows i-1 .. i+2 (contiguous), then along y.
    rows = table[i:i + 4].reshape(4, -1)
    shape = table.shape[2:]
    if not gradient:
        return (wy[0] @ (wx[0] @ rows).reshape(table.shape[1], -1)[j:j + 4]).reshape(shape), None, None
    along_x = (wx @ rows).reshape(2, table.shape[1], -1)[:, j:j + 4]
    value = (wy[0] @ along_x[0]).reshape(shape)
    dx = (wy[0] @ along_x[1]).reshape(shape) if cx == x else np.zeros(shape)
    dy = (wy[1] @ along_x[0]).reshape(shape) if cy == y else np.zeros(shape)
    return value, dx, dy
