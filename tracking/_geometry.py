"""Rotated rectangles in pixel space, and crops of them (MediaPipe's ROI conventions).

A region of interest is a rectangle of centre ``(cx, cy)``, size ``w x h`` (pixels of
the upright frame) and rotation ``r`` (radians, positive turning +x towards +y, i.e.
clockwise on screen). A crop maps the rectangle's corners onto the output's pixel
corners ``(0, 0)..(W, H)``, as MediaPipe's ImageToTensor does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Roi:
    """A rotated rectangle in frame pixels (x right, y down)."""

    cx: float
    cy: float
    w: float
    h: float
    rotation: float = 0.0

    def corners(self) -> np.ndarray:
        """(4, 2) float64: top-left, top-right, bottom-right, bottom-left (in the rectangle's frame)."""
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        local = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) * (self.w, self.h)
        R = np.array([[c, -s], [s, c]])
        return local @ R.T + (self.cx, self.cy)

    def crop_matrix(self, out_w: int, out_h: int) -> np.ndarray:
        """The (2, 3) affine taking frame pixels to crop pixels."""
        src = self.corners()[:3].astype(np.float32)
        dst = np.array([[0, 0], [out_w, 0], [out_w, out_h]], dtype=np.float32)
        return cv2.getAffineTransform(src, dst).astype(np.float64)

    def scaled(self, sx: float, sy: float, square_long: bool = False) -> "Roi":
        """MediaPipe's RectTransformation: optionally square on the long side, then scale."""
        w, h = self.w, self.h
        if square_long:
            w = h = max(w, h)
        return Roi(self.cx, self.cy, w * sx, h * sy, self.rotation)


def rotation_from(p0: np.ndarray, p1: np.ndarray, target: float = 0.0) -> float:
    """MediaPipe's ComputeRotation: the angle that turns the vector ``p0 -> p1`` (pixels) onto +x."""
    angle = target - math.atan2(-(p1[1] - p0[1]), p1[0] - p0[0])
    return (angle + math.pi) % (2 * math.pi) - math.pi


def crop(frame: np.ndarray, roi: Roi, out_w: int, out_h: int, border: int = cv2.BORDER_REPLICATE) -> tuple[np.ndarray, np.ndarray]:
    """Crop ``roi`` out of ``frame`` (H, W, 3) uint8 into (out_h, out_w, 3); returns the crop and its matrix."""
    M = roi.crop_matrix(out_w, out_h)
    out = cv2.warpAffine(frame, M, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=border, borderValue=0)
    return out, M


def invert_affine(M: np.ndarray) -> np.ndarray:
    """The inverse of a (2, 3) affine."""
    return cv2.invertAffineTransform(M.astype(np.float64))


def apply_affine(M: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``M`` (2, 3) applied to points (n, 2)."""
    return pts @ M[:, :2].T + M[:, 2]
