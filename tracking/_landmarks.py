"""FaceMesh v2 on onnxruntime: 478 landmarks (with iris) and a presence score from a
256x256 crop of a rotated region, mapped back to frame pixels."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracking._geometry import Roi, apply_affine, crop, invert_affine, rotation_from
from tracking._onnx import session

INPUT = 256
N_LANDMARKS = 478
#: Outer corners of the subject's right and left eyes: the ROI's rotation axis (MediaPipe).
EYE_AXIS = (33, 263)


@dataclass(frozen=True)
class LandmarkResult:
    """Landmarks of one face.

    Attributes
    ----------
    points : ndarray, float64, (478, 2)
        Frame pixels (x right, y down).
    depth : ndarray, float64, (478,)
        Relative depth, in pixels of the frame's scale (smaller is nearer the camera).
    presence : float
        Probability in [0, 1] that a face fills the crop.
    roi : Roi
        The region the model looked at.
    """

    points: np.ndarray
    depth: np.ndarray
    presence: float
    roi: Roi

    def next_roi(self) -> Roi:
        """The region for the next frame: the landmarks' bounding box, rotated by the eye line,
        squared on its long side and scaled 1.5x (MediaPipe's face_landmarks_to_roi)."""
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        centre, size = (lo + hi) / 2, hi - lo
        rot = rotation_from(self.points[EYE_AXIS[0]], self.points[EYE_AXIS[1]])
        return Roi(centre[0], centre[1], size[0], size[1], rot).scaled(1.5, 1.5, square_long=True)


class LandmarkModel:
    """Runs the landmark model on a region of a frame."""

    def __init__(self, model: Path, threads: int | None = None, spin: bool = True):
        self._session = session(model, threads, spin)
        self._input = self._session.get_inputs()[0].name
        self._x = np.empty((1, INPUT, INPUT, 3), np.float32)  # reused: no allocation per frame

    def run(self, frame: np.ndarray, roi: Roi) -> LandmarkResult:
        """Landmarks in ``roi`` of ``frame`` (H, W, 3) uint8 RGB."""
        tensor, M = crop(frame, roi, INPUT, INPUT)
        np.multiply(tensor, np.float32(1.0 / 255.0), out=self._x[0])
        landmarks, presence, _ = self._session.run(None, {self._input: self._x})
        pts = landmarks.reshape(N_LANDMARKS, 3).astype(np.float64)
        score = 1.0 / (1.0 + np.exp(-float(presence.ravel()[0])))
        inv = invert_affine(M)
        scale = roi.w / INPUT
        return LandmarkResult(apply_affine(inv, pts[:, :2]), pts[:, 2] * scale, score, roi)

    def refined(self, frame: np.ndarray, roi: Roi, times: int = 2) -> LandmarkResult:
        """Landmarks in ``roi`` of ``frame``, then run again ``times`` times on the region
        their own last landmarks give (:meth:`LandmarkResult.next_roi`): on a still image,
        what the tracker settles on from a detector's coarser box."""
        result = self.run(frame, roi)
        for _ in range(times):
            result = self.run(frame, result.next_roi())
        return result
