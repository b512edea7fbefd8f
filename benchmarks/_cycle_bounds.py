"""What bounds a real clip's cycle, for benchmarks/fidelity.py: two readings of the
performance with no render in them, by MediaPipe's blendshape network (physrig's converted
copy), to set beside MediaPipe's reading of physrig's render.

- Through the embedding's model: the network on the landmarks that the default head's
  embedding predicts for physrig's weights, the head seen from the front by animate's
  camera. The embedding measures the tracker under each shape alone, so where this reads
  closer to the input than the render does, the rest is the tracker's response to the
  rendered head's combined expressions, not the weights.
- The performer's own motion on the head: each frame's tracked landmarks, aligned to the
  performer's neutral frames by a similarity on landmarks that expressions leave still and
  measured in the performer's eye span, added to the default head's tracked neutral in its
  eye span. No rig and no weights: how the network reads that motion on this head's face.
"""

from __future__ import annotations

import numpy as np

#: Landmarks no expression moves much: the eyes' corners, the nose's ridge and tip, the forehead.
STILL = (33, 133, 362, 263, 168, 6, 197, 195, 5, 4, 1, 10, 151, 9, 8)
#: The eyes' outer corners: the span the motion is measured in.
EYE_SPAN = (33, 263)


class HeadReader:
    """The default head as animate renders it (640x480, from the front), its tracked
    neutral, the embedding's model of the tracker, and the blendshape network."""

    def __init__(self):
        from _pose_anchors import camera_from_rig, track_still
        from physrig.paths import face_model_dir
        from pipeline._embed import default_embedded_rig
        from pipeline._look import render_options
        from render import FaceRenderer
        from rig import SubspaceFitter, face_paint
        from tracking import BlendshapeModel, FaceDetector, LandmarkModel

        models = face_model_dir()
        self.rig = rig = default_embedded_rig()
        self.network = BlendshapeModel(models / "face_blendshapes.onnx")
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, list(rig.part_names), render_options(640, 480),
                          depth=False, paint=face_paint(rig)) as renderer:
            image = renderer.render(rig.neutral).color
            self.fitter = SubspaceFitter(rig, renderer.camera.intrinsics())
            self.R, self.t = camera_from_rig(renderer.camera, np.eye(4))
        self.neutral = track_still(FaceDetector(models / "face_detector.onnx"),
                                   LandmarkModel(models / "face_landmarks_detector.onnx"), image)

    def _read(self, frames) -> dict[str, np.ndarray]:
        from tracking import SCORE_NAMES

        scores = np.array([self.network.run(p) if p is not None else np.full(len(SCORE_NAMES), np.nan)
                           for p in frames])
        return {n: scores[:, i] for i, n in enumerate(SCORE_NAMES)}

    def through_model(self, weights: np.ndarray) -> dict[str, np.ndarray]:
        """The network's scores (name -> (T,)) of the embedding's landmarks for ``weights``
        (T, K) in the rig's shape order (a row with a NaN: no face)."""
        f = self.fitter

        def landmarks(w):
            return f.project(f.model_points(w, self.R, self.t), self.R, self.t)[0] if np.isfinite(w).all() else None

        return self._read(landmarks(w) for w in weights)

    def performer_motion(self, tracked: np.ndarray, rest: np.ndarray) -> dict[str, np.ndarray]:
        """The network's scores of ``tracked`` (T, 478, 2) moved onto the head: each frame's
        motion from the median of the ``rest`` frames (indices), aligned as the module says."""
        home = np.nanmedian(tracked[rest], axis=0)
        scale = np.linalg.norm(self.neutral[EYE_SPAN[0]] - self.neutral[EYE_SPAN[1]]) / np.linalg.norm(
            home[EYE_SPAN[0]] - home[EYE_SPAN[1]])

        def moved(points):
            if not np.isfinite(points).all():
                return None
            return self.neutral + scale * (similar(points, home) - home)

        return self._read(moved(p) for p in tracked)


def similar(points: np.ndarray, onto: np.ndarray) -> np.ndarray:
    """``points`` (n, 2) moved by the similarity that best maps their :data:`STILL`
    landmarks onto those of ``onto`` (least squares: Umeyama's, no reflection)."""
    a, b = points[list(STILL)], onto[list(STILL)]
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    U, S, Vt = np.linalg.svd((a - ma).T @ (b - mb))
    d = np.sign(np.linalg.det(U @ Vt))
    R = (U @ np.diag([1.0, d]) @ Vt).T
    s = (S[0] + d * S[1]) / np.sum((a - ma) ** 2)
    return (points - ma) @ R.T * s + mb
