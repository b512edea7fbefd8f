"""MediaPipe's blendshape network on onnxruntime: 52 ARKit-named scores from 146 of a frame's
478 landmarks (the same FaceLandmarker bundle the landmark model comes from, converted by
physrig's own converter). physrig uses the scores as a prior inside its subspace fit
(``rig/_fit.py``), never instead of it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracking._onnx import session

#: The landmarks the network reads, in its input order (MediaPipe's face_blendshapes_graph.cc,
#: ``kLandmarksSubsetIdxs``); x and y in pixels of the frame.
SUBSET = (
    0, 1, 4, 5, 6, 7, 8, 10, 13, 14, 17, 21, 33, 37, 39, 40, 46, 52, 53, 54, 55, 58, 61, 63, 65, 66, 67, 70, 78, 80,
    81, 82, 84, 87, 88, 91, 93, 95, 103, 105, 107, 109, 127, 132, 133, 136, 144, 145, 146, 148, 149, 150, 152, 153,
    154, 155, 157, 158, 159, 160, 161, 162, 163, 168, 172, 173, 176, 178, 181, 185, 191, 195, 197, 234, 246, 249, 251,
    263, 267, 269, 270, 276, 282, 283, 284, 285, 288, 291, 293, 295, 296, 297, 300, 308, 310, 311, 312, 314, 317, 318,
    321, 323, 324, 332, 334, 336, 338, 356, 361, 362, 365, 373, 374, 375, 377, 378, 379, 380, 381, 382, 384, 385, 386,
    387, 388, 389, 390, 397, 398, 400, 402, 405, 409, 415, 454, 466, 468, 469, 470, 471, 472, 473, 474, 475, 476, 477)

#: The network's outputs in order: a "_neutral" score, then 51 ARKit shapes (no tongueOut).
OUTPUTS = (
    "_neutral", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff",
    "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight",
    "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight",
    "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen", "jawRight",
    "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight", "mouthFunnel", "mouthLeft",
    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight", "mouthPucker", "mouthRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight",
    "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight")

#: The scores' names, in the order :meth:`BlendshapeModel.run` returns them.
NAMES = OUTPUTS[1:]


class BlendshapeModel:
    """Runs the blendshape network on one face's landmarks."""

    def __init__(self, model: Path, threads: int | None = None, spin: bool = True):
        self._session = session(model, threads, spin)
        self._input = self._session.get_inputs()[0].name
        self._x = np.empty((1, len(SUBSET), 2), np.float32)

    def run(self, points: np.ndarray) -> np.ndarray:
        """Scores (51,) float32 in [0, 1], in :data:`NAMES` order, of landmarks ``points``
        (478, 2) in frame pixels."""
        self._x[0] = points[SUBSET, :2]
        return self._session.run(None, {self._input: self._x})[0][1:].astype(np.float32)


def scores_for(names, scores: np.ndarray) -> np.ndarray:
    """``scores`` (..., 51) in :data:`NAMES` order, rearranged for the shapes ``names``
    (..., len(names)); NaN for a shape the network does not score (tongueOut)."""
    index = {n: i for i, n in enumerate(NAMES)}
    out = np.full(scores.shape[:-1] + (len(names),), np.nan, np.float32)
    for k, n in enumerate(names):
        if n in index:
            out[..., k] = scores[..., index[n]]
    return out
