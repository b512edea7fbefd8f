"""Tracking against MediaPipe's own FaceLandmarker, on the same frames, in one run.

    .venv/bin/python benchmarks/track.py [--frames 90]

Builds (once) a separate environment, .venv-mediapipe, holding mediapipe==0.10.21
installed with --no-deps and the few packages its Tasks API needs (it pins numpy<2 and
the non-headless OpenCV, so it cannot share physrig's environment), and runs MediaPipe
there on the same frames physrig tracks, with the same face_landmarker.task bytes.

Reports, on real face images (scikit-image's astronaut, rotated, scaled, mirrored; 640x480):
- accuracy: physrig's landmarks against MediaPipe's in IMAGE mode (mean and max px);
- speed: ms per frame in VIDEO mode for both, the ratio, and the core count;
- jitter: RMS frame-to-frame landmark motion on a still face with sensor-like noise;
- lag: of physrig's filter against its own unfiltered track on a swaying face.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MP_ENV = REPO / ".venv-mediapipe"
# mediapipe itself without its dependencies (they name the non-headless OpenCV, jax, sounddevice);
# then what its Tasks API imports, with theirs.
MP_WHEEL = "mediapipe==0.10.21"
MP_NEEDS = ["numpy<2", "absl-py", "attrs", "flatbuffers", "protobuf>=4.25.3,<5", "opencv-contrib-python-headless<4.11",
            "matplotlib", "sentencepiece"]


def mediapipe_python() -> Path:
    py = MP_ENV / "bin" / "python"
    if py.exists() and subprocess.run([str(py), "-c", "import mediapipe.tasks.python.vision"], capture_output=True).returncode == 0:
        return py
    print("building .venv-mediapipe (once) ...", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(MP_ENV)], check=True)
    pip = [str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    subprocess.run(pip + ["--no-deps", MP_WHEEL], check=True)
    subprocess.run(pip + MP_NEEDS, check=True)
    return py


def task_bundle() -> Path:
    """MediaPipe's face_landmarker.task, rebuilt from the verified members physrig's assets hold."""
    sys.path.insert(0, str(REPO)) if str(REPO) not in sys.path else None
    from pipeline import ensure_assets

    models = ensure_assets()["face_landmarker"]
    task = Path(tempfile.mkdtemp()) / "face_landmarker.task"
    with zipfile.ZipFile(task, "w") as z:
        for name in ("face_detector.tflite", "face_landmarks_detector.tflite", "face_blendshapes.tflite",
                     "geometry_pipeline_metadata_landmarks.binarypb"):
            z.write(models / name, name)
    return task


def run_mediapipe(py: Path, task: Path, frames: np.ndarray, mode: str, fps: float = 30.0):
    with tempfile.TemporaryDirectory() as d:
        np.save(Path(d) / "f.npy", frames)
        subprocess.run([str(py), str(REPO / "benchmarks" / "_mediapipe_worker.py"), str(task), str(Path(d) / "f.npy"),
                        str(Path(d) / "o.npz"), mode, str(fps)], check=True, capture_output=True)
        out = np.load(Path(d) / "o.npz")
        return out["points"], out["times"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=90, help="frames of the speed and jitter clips")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO)) if str(REPO) not in sys.path else None
    from skimage import data

    from pipeline import ensure_assets
    from tests.footage import place
    from tracking import FaceDetector, FaceTracker, FaceTrackerOptions, LandmarkModel

    models = ensure_assets()["face_landmarker"]
    task = task_bundle()
    py = mediapipe_python()
    img = data.astronaut()
    print(f"tracking benchmark: 640x480 frames, {os.cpu_count()} cores")

    # Accuracy, IMAGE mode: one detection and one landmark pass per image, as MediaPipe does.
    variants = [("upright", {}), ("rot+30", {"angle": 30}), ("rot-30", {"angle": -30}), ("scale0.7", {"scale": 0.7}),
                ("scale1.5", {"scale": 1.5}), ("mirrored", {"mirror": True})]
    frames = np.stack([place(img, **kw)[0] for _, kw in variants])
    ref, _ = run_mediapipe(py, task, frames, "image")
    det, lm = FaceDetector(models / "face_detector.onnx"), LandmarkModel(models / "face_landmarks_detector.onnx")
    errs = []
    for (name, _), f, r in zip(variants, frames, ref):
        faces = det.detect(f)
        ours = lm.run(f, faces[0].roi()).points if faces else np.full((478, 2), np.nan)
        e = np.linalg.norm(ours - r, axis=1)
        errs.append(e)
        print(f"  accuracy {name:9s}: mean {np.nanmean(e):.3f} px, max {np.nanmax(e):.3f} px")
    allerr = np.concatenate(errs)
    print(f"accuracy vs MediaPipe (IMAGE mode): mean {np.nanmean(allerr):.3f} px, max {np.nanmax(allerr):.3f} px")

    # Speed and jitter, VIDEO mode, on a still face with sensor-like noise.
    rng = np.random.default_rng(0)
    still = place(img)[0]
    clip = np.stack([np.clip(still + rng.normal(0, 4.0, still.shape), 0, 255).astype(np.uint8) for _ in range(args.frames)])
    # The machine is shared and noisy: alternate the two three times, compare medians.
    rounds = []
    for _ in range(3):
        mp_pts, mp_times = run_mediapipe(py, task, clip, "video")
        ours, times = [], []
        with FaceTracker(FaceTrackerOptions(model_dir=models)) as tracker:
            for i, f in enumerate(clip):
                t0 = time.perf_counter()
                ours.append(tracker.detect_for_video(f, 1000.0 * i / 30).landmarks)
                times.append(time.perf_counter() - t0)
        rounds.append((statistics.median(times[1:]) * 1000, statistics.median(mp_times[1:]) * 1000))
    ours = np.asarray(ours)
    ms_ours = statistics.median(r[0] for r in rounds)
    ms_mp = statistics.median(r[1] for r in rounds)
    per_round = ", ".join(f"{a / b:.2f}" for a, b in rounds)
    print(f"speed (VIDEO mode, median of 3 alternated rounds): physrig {ms_ours:.2f} ms/frame, MediaPipe "
          f"{ms_mp:.2f} ms/frame, ratio physrig/MediaPipe {ms_ours / ms_mp:.2f} (rounds: {per_round})")
    jitter = lambda p: float(np.sqrt(np.nanmean(np.sum(np.diff(p[5:], axis=0) ** 2, axis=2))))  # noqa: E731
    print(f"jitter on a still face (RMS frame-to-frame): physrig {jitter(ours):.3f} px, MediaPipe {jitter(mp_pts):.3f} px")

    # Lag on a swaying face: physrig's filter against its unfiltered track.
    t = np.arange(args.frames) / 30
    sway = np.stack([place(img, centre=(320 + 60 * np.sin(2 * np.pi * ti), 240.0))[0] for ti in t])
    raw, smooth = [], []
    with FaceTracker(FaceTrackerOptions(model_dir=models)) as tracker:
        for i, f in enumerate(sway):
            r = tracker.detect_for_video(f, 1000.0 * i / 30)
            raw.append(r.raw_landmarks[:, 0].mean())
            smooth.append(r.landmarks[:, 0].mean())
    mp_sway, _ = run_mediapipe(py, task, sway, "video")
    with FaceTracker(FaceTrackerOptions(model_dir=models)) as tracker:
        ours_sway = np.asarray([tracker.detect_for_video(f, 1000.0 * i / 30).landmarks for i, f in enumerate(sway)])
    e = np.linalg.norm(ours_sway - mp_sway, axis=2)
    print(f"agreement with MediaPipe in VIDEO mode (swaying face, both filtered): mean {np.nanmean(e):.3f} px, "
          f"max {np.nanmax(e):.3f} px")
    a, b = np.asarray(raw) - np.mean(raw), np.asarray(smooth) - np.mean(smooth)
    lags = np.arange(-5, 6)
    n = len(a)
    corr = [np.dot(a[5:n - 5], b[5 + k:n - 5 + k]) for k in lags]
    print(f"lag of the filter on a swaying face: {lags[int(np.argmax(corr))]} frames (by cross-correlation)")


if __name__ == "__main__":
    main()
