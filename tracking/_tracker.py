"""The tracking loop, in the style of MediaPipe Tasks' FaceLandmarker (VIDEO mode).

Each frame's crop comes from the previous frame's landmarks; the detector runs only
when there is no face to follow (the first frame, or presence dropped below its
threshold, or the face left the frame), and then on that same frame, so a face that
comes back is re-acquired at once; the landmarks found from its box are refined once
from their own crop. Lost frames are reported absent, never filled with
stale points. With several faces the largest is followed (or the one ``face_index``
ranks); after a loss, the detection nearest to where the face was is taken back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from physrig import UsageError
from tracking._blendshapes import BlendshapeModel
from tracking._detector import Detection, FaceDetector
from tracking._filter import OneEuroFilter, OneEuroParams
from tracking._landmarks import LandmarkModel, LandmarkResult


@dataclass(frozen=True)
class FaceTrackerOptions:
    """Options of :class:`FaceTracker`.

    Attributes
    ----------
    model_dir : Path or None
        Folder with ``face_detector.onnx``, ``face_landmarks_detector.onnx`` and
        ``face_blendshapes.onnx``; None for the built default assets.
    min_detection_confidence : float
        Detector score threshold.
    min_presence : float
        Landmark presence below which the face counts as lost.
    face_index : int
        Which face to follow when several are found: 0 the largest, 1 the next, ...
    smoothing : OneEuroParams or None
        The temporal filter; None for raw landmarks.
    threads : int or None
        onnxruntime threads per model.
    spin : bool
        Let onnxruntime's idle threads spin-wait (fastest alone; off when other work
        shares the cores).
    """

    model_dir: Path | None = None
    min_detection_confidence: float = 0.5
    min_presence: float = 0.5
    face_index: int = 0
    smoothing: OneEuroParams | None = field(default_factory=OneEuroParams)
    threads: int | None = None
    spin: bool = True


@dataclass(frozen=True)
class FaceTrackerResult:
    """What one frame gave.

    Attributes
    ----------
    landmarks : ndarray (478, 2) float64 or None
        Filtered landmarks, frame pixels; None when no face is present.
    raw_landmarks : ndarray (478, 2) float64 or None
        The same before the temporal filter.
    presence : float
        The landmark model's presence score (0 when nothing was tracked).
    detected : bool
        Whether the detector ran on this frame.
    faces : list of Detection
        The detector's faces this frame (empty when it did not run).
    scores : ndarray (51,) float32 or None
        The blendshape network's scores of the filtered landmarks
        (``tracking._blendshapes.NAMES`` order); None when no face is present.
    """

    landmarks: np.ndarray | None
    raw_landmarks: np.ndarray | None
    presence: float
    detected: bool
    faces: list[Detection]
    scores: np.ndarray | None = None

    @property
    def present(self) -> bool:
        return self.landmarks is not None


#: Bumped when the tracking loop's results change (caches of tracks made by an older loop are not reused).
TRACKER_REVISION = 3


class Tracker(Protocol):
    """What physrig asks of a face tracker (:class:`FaceTracker` is the one it has): the
    landmarks of each frame, fed in timestamp order, in FaceMesh's 478-point order and
    frame pixels — the order the rigs' landmark embeddings are measured in
    (``pipeline/_embed.py``). A tracker with other landmarks needs embeddings of its own."""

    def detect_for_video(self, frame: np.ndarray, timestamp_ms: float) -> FaceTrackerResult:
        """Track the face in ``frame`` (H, W, 3) uint8 RGB at ``timestamp_ms`` (increasing)."""

    def close(self) -> None:
        """Release the models."""


class FaceTracker:
    """Face landmarks frame after frame. Use as a context manager.

    >>> with FaceTracker(FaceTrackerOptions()) as tracker:          # doctest: +SKIP
    ...     result = tracker.detect_for_video(rgb, timestamp_ms=0)
    """

    def __init__(self, options: FaceTrackerOptions = FaceTrackerOptions()):
        model_dir = options.model_dir
        if model_dir is None:
            from physrig.paths import face_model_dir

            model_dir = face_model_dir()
        self.options = options
        self._detector = FaceDetector(Path(model_dir) / "face_detector.onnx", options.min_detection_confidence, options.threads,
                                       options.spin)
        self._landmarks = LandmarkModel(Path(model_dir) / "face_landmarks_detector.onnx", options.threads, options.spin)
        self._blendshapes = BlendshapeModel(Path(model_dir) / "face_blendshapes.onnx", options.threads, options.spin)
        self._filter = OneEuroFilter(options.smoothing) if options.smoothing is not None else None
        self._last: LandmarkResult | None = None
        self._last_centre: np.ndarray | None = None
        self._last_ms: float | None = None

    def _choose(self, faces: list[Detection]) -> Detection | None:
        if not faces:
            return None
        if self._last_centre is not None:  # take back the face we were following
            centres = np.array([f.box[:2] + f.box[2:] / 2 for f in faces])
            return faces[int(np.argmin(np.linalg.norm(centres - self._last_centre, axis=1)))]
        ranked = sorted(faces, key=lambda f: -f.area)
        return ranked[min(self.options.face_index, len(ranked) - 1)]

    def _inside(self, result: LandmarkResult, shape) -> bool:
        h, w = shape[:2]
        c = result.points.mean(axis=0)
        return 0 <= c[0] < w and 0 <= c[1] < h

    def detect_for_video(self, frame: np.ndarray, timestamp_ms: float) -> FaceTrackerResult:
        """Track the face in ``frame`` (H, W, 3) uint8 RGB at ``timestamp_ms``.

        Raises
        ------
        UsageError
            If ``timestamp_ms`` does not increase from the previous call.
        """
        if self._last_ms is not None and timestamp_ms <= self._last_ms:
            raise UsageError(f"timestamps must increase: {timestamp_ms} ms after {self._last_ms} ms")
        self._last_ms = timestamp_ms
        result, faces, detected = None, [], False
        if self._last is not None:
            result = self._landmarks.run(frame, self._last.next_roi())
            if result.presence < self.options.min_presence or not self._inside(result, frame.shape):
                result = None
        if result is None:
            detected = True
            faces = self._detector.detect(frame)
            face = self._choose(faces)
            if face is not None:
                result = self._landmarks.run(frame, face.roi())
                if result.presence >= self.options.min_presence:
                    # The detector's box is coarser than a crop from landmarks: refined once,
                    # as every later frame's crop is (MediaPipe does not; its first frame of
                    # a face is ~1 px off the next ones on a still face).
                    result = self._landmarks.run(frame, result.next_roi())
                if result.presence < self.options.min_presence:
                    result = None
        if result is None:
            self._last = None
            if self._filter is not None:
                self._filter.reset()  # a new appearance starts the filter afresh
            return FaceTrackerResult(None, None, 0.0, detected, faces)
        self._last = result
        self._last_centre = result.points.mean(axis=0)
        smooth = result.points
        if self._filter is not None:
            smooth = self._filter(result.points, timestamp_ms / 1000.0, scale=result.roi.w / 1.5)
        return FaceTrackerResult(smooth, result.points, result.presence, detected, faces, self._blendshapes.run(smooth))

    def close(self) -> None:
        self._detector = self._landmarks = self._blendshapes = None

    def __enter__(self) -> "FaceTracker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
