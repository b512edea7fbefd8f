"""Runs MediaPipe's FaceLandmarker (the reference) on frames; executed by benchmarks/track.py
inside its own environment (mediapipe pins numpy<2 and the non-headless OpenCV).

    python _mediapipe_worker.py TASK FRAMES.npy OUT.npz MODE FPS
"""

import sys
import time

import mediapipe as mp
import numpy as np
from mediapipe.tasks import python as mp_python
from mediapipe.tasks.python import vision


def main() -> None:
    task, frames_path, out_path, mode, fps = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5])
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


if __name__ == "__main__":
    main()
