"""BlazeFace (short range) on onnxruntime: SSD anchors, box and keypoint decoding,
weighted non-max suppression — with the parameters of MediaPipe's FaceDetectorGraph."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracking._geometry import Roi, apply_affine, crop, invert_affine, rotation_from
from tracking._onnx import session

INPUT = 128
STRIDES = (8, 16, 16, 16)
SCALE = 128.0


def ssd_anchors(size: int = INPUT, strides=STRIDES) -> np.ndarray:
    """Anchor centres (896, 2) in [0, 1] as MediaPipe's SsdAnchorsCalculator builds them for
    this model (fixed anchor size; two anchors per cell per layer; layers of equal stride
    share a grid)."""
    anchors, layer = [], 0
    while layer < len(strides):
        stride = strides[layer]
        same = 0
        while layer + same < len(strides) and strides[layer + same] == stride:
            same += 1
        grid = int(np.ceil(size / stride))
        per_cell = 2 * same
        ys, xs = np.meshgrid((np.arange(grid) + 0.5) / grid, (np.arange(grid) + 0.5) / grid, indexing="ij")
        cells = np.stack([xs.ravel(), ys.ravel()], axis=1)
        anchors.append(np.repeat(cells, per_cell, axis=0))
        layer += same
    return np.concatenate(anchors)


@dataclass(frozen=True)
class Detection:
    """A detected face, frame pixels.

    Attributes
    ----------
    score : float
        Confidence in [0, 1].
    box : ndarray, float64, (4,)
        ``xmin, ymin, width, height``.
    keypoints : ndarray, float64, (6, 2)
        Right eye, left eye, nose tip, mouth, right ear, left ear (the subject's sides).
    """

    score: float
    box: np.ndarray
    keypoints: np.ndarray

    @property
    def area(self) -> float:
        return float(self.box[2] * self.box[3])

    def roi(self) -> Roi:
        """The landmark model's region: the box rotated by the eye line, scaled 1.5x
        (MediaPipe's DetectionsToRects with keypoints 0 -> 1, then RectTransformation)."""
        x, y, w, h = self.box
        return Roi(x + w / 2, y + h / 2, w, h, rotation_from(self.keypoints[0], self.keypoints[1])).scaled(1.5, 1.5)


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[0] + box[2], boxes[:, 0] + boxes[:, 2])
    y1 = np.minimum(box[1] + box[3], boxes[:, 1] + boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    union = box[2] * box[3] + boxes[:, 2] * boxes[:, 3] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def weighted_nms(scores: np.ndarray, boxes: np.ndarray, keypoints: np.ndarray, threshold: float = 0.3):
    """MediaPipe's weighted non-max suppression: each kept face is the score-weighted mean
    of the candidates overlapping the best one by more than ``threshold`` IoU.

    Returns a list of (score, box (4,), keypoints (6, 2)).
    """
    order = np.argsort(-scores, kind="stable")
    out = []
    while len(order):
        best = order[0]
        overlap = _iou(boxes[best], boxes[order]) > threshold
        group = order[overlap]
        w = scores[group][:, None]
        box = (boxes[group] * w).sum(axis=0) / w.sum()
        kps = (keypoints[group] * w[:, :, None]).sum(axis=0) / w.sum()
        out.append((float(scores[best]), box, kps))
        order = order[~overlap]
    return out


class FaceDetector:
    """Finds faces in an RGB frame.

    Parameters
    ----------
    model : Path
        ``face_detector.onnx`` (converted by ``physrig assets``).
    min_score : float
        Detections below this confidence are dropped (MediaPipe: 0.5).
    threads : int, optional
        onnxruntime intra-op threads.
    """

    def __init__(self, model: Path, min_score: float = 0.5, threads: int | None = None, spin: bool = True):
        self._session = session(model, threads, spin)
        self._input = self._session.get_inputs()[0].name
        self.anchors = ssd_anchors()
        self.min_score = min_score

    def detect(self, frame: np.ndarray) -> list[Detection]:
        """Faces in ``frame`` (H, W, 3) uint8 RGB, most confident first."""
        H, W = frame.shape[:2]
        # Letterbox the whole frame into the square input (keep aspect, zero border).
        side = max(W, H)
        roi = Roi(W / 2, H / 2, side, side)
        tensor, M = crop(frame, roi, INPUT, INPUT, border=cv2.BORDER_CONSTANT)
        x = (tensor.astype(np.float32) / 127.5 - 1.0)[None]
        raw, logits = self._session.run(None, {self._input: x})
        raw, logits = raw[0], logits[0, :, 0]
        scores = 1.0 / (1.0 + np.exp(-np.clip(logits.astype(np.float64), -100.0, 100.0)))
        keep = np.flatnonzero(scores >= self.min_score)
        if len(keep) == 0:
            return []
        a = self.anchors[keep]
        r = raw[keep].astype(np.float64)
        centre = r[:, :2] / SCALE + a
        size = r[:, 2:4] / SCALE
        kps = r[:, 4:16].reshape(-1, 6, 2) / SCALE + a[:, None, :]
        # Tensor-normalized -> tensor pixels -> frame pixels.
        inv = invert_affine(M)
        boxes = np.concatenate([centre - size / 2, size], axis=1) * INPUT
        kps = kps * INPUT
        dets = []
        for score, box, kp in weighted_nms(scores[keep], boxes, kps):
            corner = apply_affine(inv, box[None, :2])[0]
            wh = box[2:] * side / INPUT
            dets.append(Detection(score, np.r_[corner, wh], apply_affine(inv, kp)))
        return dets
