"""A track: landmarks over a whole video, its file (``.npz``), and the loop that makes it."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from physrig import InputNotFoundError, NoFaceError, RigFormatError
from physrig.io import atomic_output
from tracking._tracker import FaceTracker, FaceTrackerOptions
from tracking._video import VideoSource

TRACK_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Track:
    """Landmarks of one face through a video (docs/design.md, "Data conventions").

    Attributes
    ----------
    landmarks : ndarray, float32, (T, L, 2)
        Filtered positions, pixels of the upright frame; NaN where absent.
    raw_landmarks : ndarray, float32, (T, L, 2)
        Before the temporal filter; NaN where absent.
    presence : ndarray, float32, (T,)
        The landmark model's presence score (0 where absent).
    timestamps : ndarray, float64, (T,)
        Seconds, from the container's presentation times.
    frame_size : tuple of int
        ``(width, height)`` of the upright frames.
    source : str
        The video's path.
    """

    landmarks: np.ndarray
    raw_landmarks: np.ndarray
    presence: np.ndarray
    timestamps: np.ndarray
    frame_size: tuple[int, int]
    source: str

    @property
    def present(self) -> np.ndarray:
        """(T,) bool: frames with a face."""
        return np.isfinite(self.landmarks[:, 0, 0])

    def __len__(self) -> int:
        return len(self.timestamps)


def save_track(path: str | Path, track: Track) -> None:
    """Write ``track`` as ``.npz`` (atomically; plain arrays, ``allow_pickle=False``)."""
    with atomic_output(path, "track file") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh, format_version=np.int64(TRACK_FORMAT_VERSION), landmarks=track.landmarks,
            raw_landmarks=track.raw_landmarks, presence=track.presence, timestamps=track.timestamps,
            frame_size=np.asarray(track.frame_size, dtype=np.int64), source=np.asarray(track.source),
        )


def load_track(path: str | Path) -> Track:
    """Read a track file written by :func:`save_track`."""
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"track file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["format_version"]) != TRACK_FORMAT_VERSION:
                raise RigFormatError(f"{path}: track format version {int(z['format_version'])}, expected {TRACK_FORMAT_VERSION}")
            return Track(z["landmarks"], z["raw_landmarks"], z["presence"], z["timestamps"],
                         tuple(int(v) for v in z["frame_size"]), str(z["source"]))
    except RigFormatError:
        raise
    except (zipfile.BadZipFile, ValueError, KeyError, OSError, EOFError) as exc:
        raise RigFormatError(f"cannot read track file {path}: not a physrig track or damaged ({exc}); run `physrig track` again") from None


def track_video(path: str | Path, options: FaceTrackerOptions = FaceTrackerOptions(), allow_empty: bool = False,
                on_frame: Callable[[int, "object", "object"], None] | None = None) -> Track:
    """Track the face through a video (or image folder), streaming its frames.

    Parameters
    ----------
    on_frame : callable, optional
        Called as ``on_frame(index, frame, result)`` after each frame (progress, overlays).
    allow_empty : bool
        Return a track with no face instead of raising :class:`NoFaceError`.
    """
    pts, raw, presence, times = [], [], [], []
    size = None
    with VideoSource(path) as video, FaceTracker(options) as tracker:
        last_ms = -np.inf
        for frame in video:
            ms = frame.time * 1000.0
            if ms <= last_ms:  # a repeated or out-of-order timestamp: keep order, nudge forward
                ms = last_ms + 1e-3
            last_ms = ms
            result = tracker.detect_for_video(frame.rgb, ms)
            nan = np.full((478, 2), np.nan)
            pts.append(nan if result.landmarks is None else result.landmarks)
            raw.append(nan if result.raw_landmarks is None else result.raw_landmarks)
            presence.append(result.presence)
            times.append(frame.time)
            size = video.size
            if on_frame is not None:
                on_frame(frame.index, frame, result)
    track = Track(np.asarray(pts, np.float32), np.asarray(raw, np.float32), np.asarray(presence, np.float32),
                  np.asarray(times, np.float64), tuple(size), str(path))
    if not track.present.any() and not allow_empty:
        raise NoFaceError(f"no face found in {len(track)} frames of {path}; check the video, or pass --allow-empty")
    return track
