"""Real face footage for tests: scikit-image's astronaut photo, moved and played as video."""

from __future__ import annotations

import cv2
import numpy as np

FACE = (255.0, 110.0)  # the astronaut's face centre in the 512x512 photo
BASE_SCALE = 1.6  # the photo's face (about 95 px wide) at webcam framing in 640x480: about 150 px


def place(img: np.ndarray, size=(640, 480), centre=(320.0, 240.0), angle=0.0, scale=1.0, mirror=False):
    """The photo moved so that its face centre lands at ``centre`` of a ``size`` frame,
    turned by ``angle`` degrees (counter-clockwise on screen) and scaled (relative to
    :data:`BASE_SCALE`)."""
    src = img[:, ::-1] if mirror else img
    fx = src.shape[1] - 1 - FACE[0] if mirror else FACE[0]
    M = cv2.getRotationMatrix2D((fx, FACE[1]), angle, scale * BASE_SCALE)
    M[:, 2] += (centre[0] - fx, centre[1] - FACE[1])
    return cv2.warpAffine(src, M, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(120, 120, 120)), M


def write_video(path, frames, fps=30.0):
    from render import Mp4Writer

    h, w = frames[0].shape[:2]
    with Mp4Writer(path, fps, w, h, crf=12) as out:
        for f in frames:
            out.write(np.ascontiguousarray(f))
    return path


def write_wav(path, seconds: float = 0.1, rate: int = 8000):
    """A silent mono WAV: a file FFmpeg opens that has no video stream."""
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("pcm_s16le", rate=rate)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, int(seconds * rate)), np.int16), format="s16", layout="mono")
        frame.sample_rate = rate
        for pkt in s.encode(frame):
            c.mux(pkt)
        for pkt in s.encode(None):
            c.mux(pkt)
    return path
