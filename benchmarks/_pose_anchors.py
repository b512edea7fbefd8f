"""What bounds the synthetic chain's head rotation and its weights, for benchmarks/fidelity.py.

- The landmarks' floor: the head pose fitted to the tracked landmarks with the weights
  and the focal length held at the truth's (physrig's fit, pose only). What is left is
  the tracker's error on the render that the embedding's model of it does not explain;
  no better solve of the weights can go below it.
- The peer: MediaPipe's own head pose (its facial transformation matrix) on the same
  video, with the best constant rotation between its face model and the rig removed
  (which physrig's figure does not get).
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

#: OpenCV's camera axes (x right, y down, z forward) to OpenGL's, which MediaPipe's matrix uses.
CV_TO_GL = np.diag([1.0, -1.0, -1.0])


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
