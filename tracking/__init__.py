"""Tracking: video decoding, face detection, landmark models (ONNX on onnxruntime), the tracking loop."""

from tracking._blendshapes import NAMES as SCORE_NAMES
from tracking._blendshapes import BlendshapeModel, scores_for
from tracking._canonical import canonical_face
from tracking._detector import Detection, FaceDetector, ssd_anchors, weighted_nms
from tracking._filter import OneEuroFilter, OneEuroParams
from tracking._geometry import Roi
from tracking._landmarks import N_LANDMARKS, LandmarkModel, LandmarkResult
from tracking._track import Track, load_track, save_track, track_video
from tracking._tracker import TRACKER_REVISION, FaceTracker, FaceTrackerOptions, FaceTrackerResult, Tracker
from tracking._video import Frame, VideoSource

__all__ = [
    "BlendshapeModel",
    "SCORE_NAMES",
    "canonical_face",
    "Detection",
    "FaceDetector",
    "FaceTracker",
    "FaceTrackerOptions",
    "FaceTrackerResult",
    "Frame",
    "LandmarkModel",
    "LandmarkResult",
    "N_LANDMARKS",
    "OneEuroFilter",
    "OneEuroParams",
    "Roi",
    "SUPPORTED_TFLITE_OPS",
    "TRACKER_REVISION",
    "Track",
    "Tracker",
    "VideoSource",
    "convert_tflite",
    "convert_tflite_file",
    "load_track",
    "save_track",
    "scores_for",
    "ssd_anchors",
    "track_video",
    "weighted_nms",
]

#: The converter, imported on first use: it needs ``onnx`` (slow to import), which nothing
#: else at run time does.
_CONVERTER = {"SUPPORTED_TFLITE_OPS": "SUPPORTED", "convert_tflite": "convert_tflite",
              "convert_tflite_file": "convert_tflite_file"}


def __getattr__(name):
    if name in _CONVERTER:
        from tracking import _tflite_onnx

        return getattr(_tflite_onnx, _CONVERTER[name])
    raise AttributeError(f"module 'tracking' has no attribute {name!r}")
