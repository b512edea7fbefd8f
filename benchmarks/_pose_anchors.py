"""What bounds the synthetic chain's head rotation and its weights, for benchmarks/fidelity.py.

- The landmarks' floor: the head pose fitted to the tracked landmarks with the weights
  and the focal length held at the truth's (physrig's fit, pose only). What is left is
  the tracker's error on the render that the embedding's model of it does not explain;
  no better solve of the weights can go below it.
- The peer: MediaPipe's own head pose (its facial transformation matrix) on the same
  video, with the best constant rotation between its face model and the rig removed
  (which physrig's figure does not get).
- How well the embedding models the tracker on the neutral head: its landmarks' error
  (pixels) against where the tracker puts them, on renders from directions of the view
  grid, half way between them, and moved off the picture's middle.
- What the tracker sees of a shape: the tracked landmarks' motion under it, as measured
  when the embedding was built, projected onto its surface points' motion.
"""

from __future__ import annotations

import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from chain import rotation_error_deg
from physrig.axes import CV_TO_GL  # MediaPipe's matrix is in OpenGL's axes, as the renderer's camera is


def camera_from_rig(camera, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fit's camera-from-rig pose (R, t) of the head drawn at ``pose`` (4, 4, rig to
    world) by the renderer's ``camera``."""
    world = np.linalg.inv(camera.pose) @ pose
    return CV_TO_GL @ world[:3, :3], CV_TO_GL @ world[:3, 3]


def track_still(detector, landmarks, image: np.ndarray) -> np.ndarray:
    """The landmarks (478, 2) of the largest face the detector finds in ``image``, refined
    as the embedding was built (:meth:`tracking.LandmarkModel.refined`)."""
    face = max(detector.detect(image), key=lambda d: d.area)
    return landmarks.refined(image, face.roi()).points[:, :2].astype(np.float64)


def rotations_with_true_weights(rig, landmarks: np.ndarray, truth: dict) -> np.ndarray:
    """Per frame, degrees: the rotation error of a pose-only fit of ``landmarks`` (T, L, 2)
    with the truth's weights and focal length, started from the true pose."""
    from rig import FitOptions, FrameFit, SubspaceFitter

    names = [str(n) for n in truth["names"]]
    W = truth["weights"][:, [names.index(n) for n in rig.names]]
    fitter = SubspaceFitter(rig, truth["K"], options=replace(FitOptions(), pose_only=True))
    errors = []
    for k in range(len(W)):
        R, t = truth["pose_camera"][k, :3, :3], truth["pose_camera"][k, :3, 3]
        fit = fitter.fit(landmarks[k], start=FrameFit(W[k], R, t, 0.0), steps=8)
        errors.append(rotation_error_deg(fit.R, R))
    return np.asarray(errors)


def mediapipe_rotations(py: Path, task: Path, video: Path, worker: Path, truth: dict) -> np.ndarray:
    """Per frame where MediaPipe found the face, degrees: its head rotation's error, after
    the one rotation ``C`` that best maps the rig's axes onto its face model's."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "pose.npz"
        subprocess.run([str(py), str(worker), str(task), str(video), str(out), "pose"], check=True, capture_output=True)
        M = np.load(out)["matrices"]
    n = min(len(M), len(truth["pose_camera"]))
    found = np.isfinite(M[:n, 0, 0])
    if not found.any():
        raise SystemExit(f"MediaPipe found no face in {video}")
    U, _, Vt = np.linalg.svd(M[:n][found, :3, :3])
    theirs = U @ Vt  # the rotation of each matrix (it may carry a scale)
    ours = CV_TO_GL @ truth["pose_camera"][:n][found, :3, :3]
    U, _, Vt = np.linalg.svd(np.einsum("kji,kjl->il", ours, theirs))
    C = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return np.asarray([rotation_error_deg(o @ C, m) for o, m in zip(ours, theirs)])


def tracked_share(rig) -> np.ndarray:
    """(K,): how much of each shape's surface-point motion across the frontal view the
    tracked landmarks follow, the tracked motion projected onto it (over the fitted
    landmarks; 1: all of it; NaN for a shape that moves no surface point)."""
    emb = rig.embedding
    surface = emb.surface_motion(rig.deltas, rig.faces)[emb.mask, :2]  # (L, 2, K)
    tracked = emb.basis(rig)[emb.mask, :2]
    power = np.sum(surface * surface, axis=(0, 1))
    return np.where(power > 1e-12, np.sum(tracked * surface, axis=(0, 1)) / np.maximum(power, 1e-12), np.nan)


def view_model_errors(rig) -> dict[str, tuple[float, float]]:
    """Per set of views (on the grid, half way between, off-centre): the RMS pixel error
    of the embedding's model of the neutral's landmarks (surface points plus view offsets)
    and of the surface points alone, against the tracker on renders as animate draws the
    head (640x480), tracked as the embedding was (detection, then two refinements)."""
    from physrig.paths import face_model_dir
    from pipeline._look import render_options
    from pipeline._poses import view_pose
    from render import FaceRenderer
    from rig import SubspaceFitter, face_paint
    from tracking import FaceDetector, LandmarkModel

    models = face_model_dir()
    detector = FaceDetector(models / "face_detector.onnx")
    landmarks = LandmarkModel(models / "face_landmarks_detector.onnx")
    grid_yaw, grid_pitch = rig.embedding.view_yaw, rig.embedding.view_pitch
    y1, p1 = float(grid_yaw[len(grid_yaw) // 2 + 1]), float(grid_pitch[len(grid_pitch) // 2 + 1])  # one step each way
    views = {"on the grid": [(0, 0, 0, 0), (y1, 0, 0, 0), (y1, p1, 0, 0), (-y1, -p1, 0, 0)],
             "half way between": [(y1 / 2, 0, 0, 0), (y1 / 2, p1 / 2, 0, 0), (-y1 / 2, -p1 / 2, 0, 0),
                                  (1.5 * y1, p1 / 2, 0, 0)],
             "2 cm off the middle": [(0, 0, 0.02, 0), (0, 0, 0, 0.02), (y1, 0, 0.02, 0.01)]}
    out = {}
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, list(rig.part_names), render_options(640, 480),
                      depth=False, paint=face_paint(rig)) as renderer:
        fitter = SubspaceFitter(rig, renderer.camera.intrinsics())
        still = np.zeros(len(rig.names))
        for name, cases in views.items():
            model, surface = [], []
            for yaw, pitch, dx, dy in cases:  # degrees, and metres across and up the picture
                pose = view_pose(-yaw, pitch)
                pose[:3, 3] = (dx, dy, 0.0)
                seen = track_still(detector, landmarks, renderer.render(rig.neutral, pose).color)[fitter.mask]
                R, t = camera_from_rig(renderer.camera, pose)
                for points, rows in ((fitter.model_points(still, R, t), model), (fitter.shape(still), surface)):
                    u, _ = fitter.project(points, R, t)
                    rows.append(np.mean(np.sum((u[fitter.mask] - seen) ** 2, axis=1)))
            out[name] = (float(np.sqrt(np.mean(model))), float(np.sqrt(np.mean(surface))))
    return out

