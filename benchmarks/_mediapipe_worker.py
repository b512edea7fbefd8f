"""Runs MediaPipe's FaceLandmarker (the reference) on frames; executed by benchmarks/track.py
and benchmarks/fidelity.py inside its own environment (mediapipe pins numpy<2 and the
non-headless OpenCV).

    python _mediapipe_worker.py TASK FRAMES.npy OUT.npz MODE FPS      (landmarks: points, times)
    python _mediapipe_worker.py TASK VIDEO.mp4 OUT.npz blendshapes     (scores, names, fps)
    python _mediapipe_worker.py TASK FRAMES.npy OUT.npz blendshapes    (the same, IMAGE mode)
    python _mediapipe_worker.py TASK VIDEO.mp4 OUT.npz pose            (matrices)

The second form decodes the video itself (OpenCV, its rotation applied) in VIDEO mode at
the container's frame rate and writes the 52 blendshape scores of every frame (NaN where
no face was found), "_neutral" included; the third scores still images one by one. The
fourth writes MediaPipe's own head pose: its facial transformation matrix per frame (4, 4;
NaN where no face was found).
"""

import sys
import time

import mediapipe as mp
import numpy as np
from mediapipe.tasks import python as mp_python
from mediapipe.tasks.python import vision


def landmarks(task: str, frames_path: str, out_path: str, mode: str, fps: float) -> None:
    frames = np.load(frames_path)
    running = vision.RunningMode.VIDEO if mode == "video" else vision.RunningMode.IMAGE
    options = vision.FaceLandmarkerOptions(base_options=mp_python.BaseOptions(model_asset_path=task),
                                           running_mode=running, num_faces=1)
    points, times = [], []
    with vision.FaceLandmarker.create_from_options(options) as lm:
        for i, f in enumerate(frames):
            image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(f))
            t = time.perf_counter()
            res = lm.detect_for_video(image, int(round(1000 * i / fps))) if mode == "video" else lm.detect(image)
            times.append(time.perf_counter() - t)
            h, w = f.shape[:2]
            if res.face_landmarks:
                points.append([[p.x * w, p.y * h] for p in res.face_landmarks[0]])
            else:
                points.append(np.full((478, 2), np.nan))
    np.savez(out_path, points=np.asarray(points, dtype=np.float64), times=np.asarray(times))


def _decode(cap):
    while True:
        ok, bgr = cap.read()
        if not ok:
            return
        yield bgr[..., ::-1]


def blendshapes(task: str, video: str, out_path: str) -> None:
    import cv2

    stills = video.endswith(".npy")
    if stills:
        frames, fps = np.load(video), 0.0
    else:
        cap = cv2.VideoCapture(video)
        fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
        frames = _decode(cap)
    options = vision.FaceLandmarkerOptions(base_options=mp_python.BaseOptions(model_asset_path=task),
                                           running_mode=vision.RunningMode.IMAGE if stills else vision.RunningMode.VIDEO,
                                           num_faces=1, output_face_blendshapes=True)
    scores, names = [], None
    with vision.FaceLandmarker.create_from_options(options) as lm:
        for i, rgb in enumerate(frames):
            image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
            res = lm.detect(image) if stills else lm.detect_for_video(image, int(round(1000 * i / fps)))
            if res.face_blendshapes:
                cats = res.face_blendshapes[0]
                names = names or [c.category_name for c in cats]
                scores.append([c.score for c in cats])
            else:
                scores.append(None)
    width = len(names) if names else 52
    out = np.array([s if s is not None else [np.nan] * width for s in scores], dtype=np.float64).reshape(-1, width)
    np.savez(out_path, scores=out, names=np.asarray(names or []), fps=fps)


def pose(task: str, video: str, out_path: str) -> None:
    import cv2

    cap = cv2.VideoCapture(video)
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    options = vision.FaceLandmarkerOptions(base_options=mp_python.BaseOptions(model_asset_path=task),
                                           running_mode=vision.RunningMode.VIDEO, num_faces=1,
                                           output_facial_transformation_matrixes=True)
    matrices = []
    with vision.FaceLandmarker.create_from_options(options) as lm:
        for i, rgb in enumerate(_decode(cap)):
            image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
            res = lm.detect_for_video(image, int(round(1000 * i / fps)))
            found = res.facial_transformation_matrixes
            matrices.append(np.asarray(found[0], dtype=np.float64) if found else np.full((4, 4), np.nan))
    np.savez(out_path, matrices=np.asarray(matrices).reshape(-1, 4, 4))


if __name__ == "__main__":
    if sys.argv[4] == "blendshapes":
        blendshapes(sys.argv[1], sys.argv[2], sys.argv[3])
    elif sys.argv[4] == "pose":
        pose(sys.argv[1], sys.argv[2], sys.argv[3])
    else:
        landmarks(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5]))
