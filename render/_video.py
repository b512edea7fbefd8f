"""The MP4 writer: H.264 (libx264 inside PyAV's wheel), yuv420p, ``+faststart``, atomic; and
the audio of a source video copied into a written one."""

from __future__ import annotations

import contextlib
import os
import warnings
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from physrig import OutputPathError, UsageError, VideoWriteError
from physrig.io import atomic_output, check_writable, os_error, partial_path


def even_size(width: int, height: int) -> tuple[int, int]:
    """The frame size yuv420p can hold: each side rounded up to even."""
    return width + (width % 2), height + (height % 2)


class Mp4Writer:
    """Encode RGB frames to an H.264 MP4. Use as a context manager.

    The file is written to a temporary name beside ``path`` and renamed once the encoder
    is flushed and the container closed; if the block raises, the temporary file is
    removed and nothing appears at ``path``.

    Parameters
    ----------
    path : str or Path
        The ``.mp4`` to write.
    fps : float
        Frame rate (frames are evenly spaced at ``1 / fps``).
    width, height : int
        Size of the frames that will be written; odd sides are padded by one pixel
        (edge replicated), since yuv420p needs even sizes.
    crf : int
        x264 constant rate factor (lower is better quality; 18 is visually lossless).
    preset : str
        x264 speed preset.
    threads : int
        Encoder threads; 0 lets x264 choose (frame threads on every core). One costs the
        least CPU time per frame, right where other work fills the cores.
    """

    def __init__(self, path: str | Path, fps: float, width: int, height: int, crf: int = 18, preset: str = "veryfast",
                 threads: int = 0):
        if not fps > 0:
            raise UsageError(f"the video's fps must be positive, found {fps}")
        self.path = Path(path)
        self.size = (int(width), int(height))
        self.frames = 0
        check_writable(self.path, "video output")
        self._tmp = partial_path(self.path)
        try:
            self._container = av.open(str(self._tmp), mode="w", format="mp4", options={"movflags": "+faststart"})
        except (OSError, av.FFmpegError) as exc:
            raise OutputPathError(f"cannot write video {self.path}: {getattr(exc, 'strerror', None) or exc}; choose another path") from None
        rate = Fraction(fps).limit_denominator(1001)
        self._stream = self._container.add_stream("libx264", rate=rate)
        w, h = even_size(*self.size)
        self._stream.width, self._stream.height = w, h
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(crf), "preset": preset}
        if threads:
            self._stream.codec_context.thread_count = int(threads)
        self._pad = (h - self.size[1], w - self.size[0])
        if any(self._pad):
            warnings.warn(f"{self.path.name}: frames of {self.size[0]}x{self.size[1]} are written as {w}x{h} "
                          "(H.264 in yuv420p needs even sides; the edge pixels repeated)", stacklevel=2)

    def write(self, rgb: np.ndarray) -> None:
        """Encode one frame, uint8 RGB ``(height, width, 3)``."""
        if rgb.shape != (self.size[1], self.size[0], 3) or rgb.dtype != np.uint8:
            raise UsageError(f"expected a uint8 frame of shape {(self.size[1], self.size[0], 3)}, found {rgb.dtype} {rgb.shape}")
        if any(self._pad):
            rgb = np.pad(rgb, ((0, self._pad[0]), (0, self._pad[1]), (0, 0)), mode="edge")
        # OpenCV's RGB -> I420 (BT.601, limited range: swscale's default for this pair; luma
        # the same to one level, chroma subsampled by 2x2 means) and PyAV's planar copy cost
        # a fraction of an rgb24 frame converted by the encoder.
        yuv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420)
        frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        frame.pts = self.frames
        try:
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        except (OSError, av.FFmpegError) as exc:
            raise os_error(exc, self.path) or VideoWriteError(
                f"encoding frame {self.frames} of {self.path} failed: {exc}") from None
        self.frames += 1

    def close(self, keep: bool = True) -> None:
        """Flush and close; rename to the final path if ``keep`` (else delete)."""
        if self._container is None:
            return
        if keep and self.frames == 0:
            self.close(keep=False)
            raise VideoWriteError(f"no frames were written to {self.path}; nothing was kept")
        try:
            if keep:
                for packet in self._stream.encode(None):
                    self._container.mux(packet)
            self._container.close()
            self._container = None
            if keep:
                os.replace(self._tmp, self.path)
        except (OSError, av.FFmpegError) as exc:
            raise os_error(exc, self.path) or VideoWriteError(f"finishing {self.path} failed: {exc}") from None
        finally:
            if self._container is not None:
                with contextlib.suppress(Exception):
                    self._container.close()
                self._container = None
            with contextlib.suppress(FileNotFoundError):
                self._tmp.unlink()

    def __enter__(self) -> "Mp4Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep=exc_type is None)


def has_audio(path: str | Path) -> bool:
    """Whether the video file ``path`` has an audio stream (an image folder has none)."""
    path = Path(path)
    if path.is_dir():
        return False
    with av.open(str(path)) as container:
        return bool(container.streams.audio)


def mux_audio(video: str | Path, source: str | Path, output: str | Path, start: float = 0.0,
              end: float | None = None) -> None:
    """``video``'s picture with ``source``'s first audio stream from ``start`` to ``end``
    seconds (of ``source``), both copied without re-encoding, into ``output`` (atomically)."""
    with atomic_output(output, "video output") as tmp, av.open(str(video)) as vin, av.open(str(source)) as ain, \
            av.open(str(tmp), "w", format="mp4", options={"movflags": "+faststart"}) as out:
        vs = out.add_stream_from_template(vin.streams.video[0])
        a_in = ain.streams.audio[0]
        aus = out.add_stream_from_template(a_in)
        for packet in vin.demux(vin.streams.video[0]):
            if packet.dts is None:
                continue
            packet.stream = vs
            out.mux(packet)
        shift = int(round(start / a_in.time_base)) if start else 0
        limit = None if end is None else int(round(end / a_in.time_base))
        first = a_in.start_time or 0
        for packet in ain.demux(a_in):
            if packet.dts is None or packet.pts is None:
                continue
            if packet.pts - first < shift or (limit is not None and packet.pts - first >= limit):
                continue
            packet.pts -= shift + first
            packet.dts -= shift + first
            packet.stream = aus
            out.mux(packet)
