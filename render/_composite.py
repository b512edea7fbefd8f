"""Compositing on rendered frames: simulation nodes drawn as dots, occluded ones hidden."""

from __future__ import annotations

import cv2
import numpy as np

from render._renderer import Camera

BOUNDARY_RGB = (220, 40, 40)
FREE_RGB = (40, 90, 230)


def draw_nodes(color: np.ndarray, depth: np.ndarray, camera: Camera, points: np.ndarray, boundary: np.ndarray,
               radius: int = 2, tolerance: float = 0.004) -> np.ndarray:
    """Dots for simulation nodes: boundary red, free blue (as in the figures of Dinghuang Ji's *Physical based Rigging*), in place.

    Parameters
    ----------
    color : ndarray, uint8, (H, W, 3)
        The rendered frame, modified and returned.
    depth : ndarray, float32, (H, W)
        Its depth buffer (metres along the camera axis, 0 = background).
    camera : Camera
        The camera it was rendered with.
    points : ndarray, (n, 3)
        Node positions, world space, metres.
    boundary : ndarray, bool, (n,)
    tolerance : float
        How far behind the drawn surface (metres) a node still counts as visible.
    """
    uv, z = camera.project(points)
    h, w = depth.shape
    px = np.floor(uv).astype(np.int64)
    inside = (z > 0) & (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    idx = np.flatnonzero(inside)
    surface = depth[px[idx, 1], px[idx, 0]]
    visible = idx[(surface == 0) | (z[idx] <= surface + tolerance)]
    for k in visible:
        rgb = BOUNDARY_RGB if boundary[k] else FREE_RGB
        cv2.circle(color, (int(px[k, 0]), int(px[k, 1])), radius, rgb, thickness=-1, lineType=cv2.LINE_AA)
    return color


#: A dot of radius about 1.2 px, as coverage weights on the 3x3 pixels around a point.
_DOT = ((0, 0, 1.0), (-1, 0, 0.6), (1, 0, 0.6), (0, -1, 0.6), (0, 1, 0.6),
        (-1, -1, 0.2), (-1, 1, 0.2), (1, -1, 0.2), (1, 1, 0.2))


def draw_landmarks(color: np.ndarray, points: np.ndarray, rgb=(60, 230, 90)) -> np.ndarray:
    """Anti-aliased dots at ``points`` (n, 2) frame pixels on ``color`` (H, W, 3) uint8, in
    place; NaN points and points off the frame skipped. Vectorized (a 3x3 coverage stamp
    blended at every point at once), far cheaper than as many cv2.circle calls."""
    h, w = color.shape[:2]
    p = points[np.isfinite(points).all(axis=1)]
    x, y = np.floor(p[:, 0]).astype(np.int64), np.floor(p[:, 1]).astype(np.int64)
    dot = np.asarray(rgb, dtype=np.float32)
    for dy, dx, weight in _DOT:
        yy, xx = y + dy, x + dx
        keep = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
        yy, xx = yy[keep], xx[keep]
        color[yy, xx] = (color[yy, xx] * (1.0 - weight) + dot * weight + 0.5).astype(np.uint8)
    return color
