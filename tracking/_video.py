"""Video input: any container and codec FFmpeg reads (PyAV), or a folder of images,
streamed frame by frame with exact presentation times and the display rotation applied."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import av
import cv2
import numpy as np

from physrig import VideoReadError
from physrig.files import check_input

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        0-based position in the stream.
    time : float
        Presentation time, seconds from the stream's start.
    rgb : ndarray, uint8, (H, W, 3)
        The upright picture (display rotation applied).
    """

    index: int
    time: float
    rgb: np.ndarray


class VideoSource:
    """Frames of a video file or an image folder. Use as a context manager and iterate.

    Parameters
    ----------
    path : str or Path
        A video file, or a directory of images (sorted by name, timed at ``fps``).
    fps : float
        Frame rate for image folders (videos use their own timestamps).
    """

    def __init__(self, path: str | Path, fps: float = 30.0):
        self.path = check_input(path, "video", folder=True)
        self._container = None
        self.truncated = False
        if self.path.is_dir():
            self._images = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._images:
                raise VideoReadError(f"{self.path} holds no images ({', '.join(IMAGE_SUFFIXES)})")
            self.fps = float(fps)
            first = self._read_image(self._images[0])
            self.size = (first.shape[1], first.shape[0])
            self.rotation = 0
            return
        try:
            self._container = av.open(str(self.path))
        except (av.FFmpegError, OSError) as exc:
            raise VideoReadError(f"cannot open {self.path} as a video: {exc}; give a video file FFmpeg reads") from None
        if not self._container.streams.video:
            kinds = ", ".join(sorted({s.type for s in self._container.streams})) or "nothing"
            self.close()
            raise VideoReadError(f"{self.path} has no video stream (it holds {kinds})")
        stream = self._container.streams.video[0]
        stream.thread_type = "AUTO"
        self._stream = stream
        rate = stream.average_rate or stream.guessed_rate
        self.fps = float(rate) if rate else 30.0
        w, h = stream.codec_context.width, stream.codec_context.height
        self.size = (w, h)  # before rotation; updated with the first frame
        self.rotation = 0

    @property
    def frame_count_hint(self) -> int | None:
        """The container's frame count, for progress display only (headers have been seen
        claiming 6,337 frames for 120: the track never relies on it)."""
        if hasattr(self, "_images"):
            return len(self._images)
        return int(self._stream.frames) or None

    @staticmethod
    def _read_image(path: Path) -> np.ndarray:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise VideoReadError(f"cannot read image {path}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def __iter__(self) -> Iterator[Frame]:
        if self._container is None:
            for i, p in enumerate(self._images):
                rgb = self._read_image(p)
                if (rgb.shape[1], rgb.shape[0]) != self.size:
                    raise VideoReadError(f"image {p} is {rgb.shape[1]}x{rgb.shape[0]}, the folder's first "
                                         f"{self.size[0]}x{self.size[1]}; the images of a folder must share one size")
                yield Frame(i, i / self.fps, rgb)
            return
        tb = self._stream.time_base
        first_pts = None
        index = 0
        try:
            for frame in self._container.decode(self._stream):
                rgb = frame.to_ndarray(format="rgb24")
                rot = int(getattr(frame, "rotation", 0) or 0) % 360
                if rot:
                    # The display matrix's angle is counter-clockwise; np.rot90 turns counter-clockwise.
                    rgb = np.ascontiguousarray(np.rot90(rgb, k=rot // 90))
                self.rotation = rot
                self.size = (rgb.shape[1], rgb.shape[0])
                if frame.pts is None:
                    t = index / self.fps
                else:
                    first_pts = frame.pts if first_pts is None else first_pts
                    t = float((frame.pts - first_pts) * tb)
                yield Frame(index, t, rgb)
                index += 1
        except av.FFmpegError:
            self.truncated = True  # a damaged tail: what decoded is kept, and the caller is told
        if index == 0 and not self.truncated:
            raise VideoReadError(f"{self.path} has a video stream but no frames")
        if index == 0:
            raise VideoReadError(f"{self.path} could not be decoded (damaged or truncated before its first frame)")
        claimed = int(self._stream.frames or 0)
        if self.truncated or index < 0.95 * claimed:
            warnings.warn(f"{self.path}: {index} frames decoded" + (f" of the {claimed} its container claims" if claimed
                          else "") + "; the file seems damaged or cut short, and the rest is left out", stacklevel=2)

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
            self._container = None

    def __enter__(self) -> "VideoSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
