"""A track: landmarks over a whole video, its file (``.npz``), and the loop that makes it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from physrig import InputNotFoundError, NoFaceError, RigFormatError
from physrig.files import read_npz, require
from physrig.io import atomic_output
from tracking._blendshapes import NAMES as SCORE_NAMES
from tracking._blendshapes import scores_for
from tracking._tracker import FaceTracker, FaceTrackerOptions
from tracking._video import VideoSource

TRACK_FORMAT_VERSION = 2
#: Versions :func:`load_track` reads: version 1 has no blendshape scores.
READABLE_VERSIONS = (1, 2)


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
    scores : ndarray, float32, (T, 51) or None
        The blendshape network's scores of the filtered landmarks
        (``tracking._blendshapes.NAMES`` order); NaN where absent; None for a track
        made without them.
    """

    landmarks: np.ndarray
    raw_landmarks: np.ndarray
    presence: np.ndarray
    timestamps: np.ndarray
    frame_size: tuple[int, int]
    source: str
    scores: np.ndarray | None = None

    @property
    def present(self) -> np.ndarray:
        """(T,) bool: frames with a face."""
        return np.isfinite(self.landmarks[:, 0, 0])

    def __len__(self) -> int:
        return len(self.timestamps)

    def scores_for(self, names) -> np.ndarray | None:
        """The blendshape scores (T, len(names)) for the shapes ``names`` (NaN for one the
        network does not score); None for a track without scores."""
        return None if self.scores is None else scores_for(names, self.scores)


def save_track(path: str | Path, track: Track) -> None:
    """Write ``track`` as ``.npz`` (atomically; plain arrays, ``allow_pickle=False``)."""
    extra = {} if track.scores is None else {"scores": np.asarray(track.scores, np.float32)}
    with atomic_output(path, "track file") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh, format_version=np.int64(TRACK_FORMAT_VERSION), landmarks=track.landmarks,
            raw_landmarks=track.raw_landmarks, presence=track.presence, timestamps=track.timestamps,
            frame_size=np.asarray(track.frame_size, dtype=np.int64), source=np.asarray(track.source), **extra,
        )


def load_track(path: str | Path) -> Track:
    """Read a track file written by :func:`save_track`, checked: its arrays agree on the
    frame count, the timestamps increase, the frame size is positive, and each frame with
    a face has landmarks spread over the picture (a track is refused, not fitted, when
    it is not one).

    Raises
    ------
    InputNotFoundError, RigFormatError
    """
    path = Path(path)
    hint = "run `physrig track` again"
    z = read_npz(path, RigFormatError, "track file", hint)
    where = f"cannot read track file {path}"

    def bad(problem: str) -> RigFormatError:
        return RigFormatError(f"{where}: {problem}; {hint}")

    version = require(z, "format_version", RigFormatError, where, "iu", 0)
    if int(version) not in READABLE_VERSIONS:
        raise bad(f"track format version {int(version)}, expected {TRACK_FORMAT_VERSION}")
    with np.errstate(over="ignore", invalid="ignore"):  # values beyond float32 become inf, refused below
        landmarks = require(z, "landmarks", RigFormatError, where, "f", 3).astype(np.float32)
        raw = require(z, "raw_landmarks", RigFormatError, where, "f", 3).astype(np.float32)
        presence = require(z, "presence", RigFormatError, where, "f", 1).astype(np.float32)
        scores = require(z, "scores", RigFormatError, where, "f", 2).astype(np.float32) if "scores" in z else None
    times = require(z, "timestamps", RigFormatError, where, "f", 1, finite=True)
    size = require(z, "frame_size", RigFormatError, where, "iu", 1)
    source = require(z, "source", RigFormatError, where, "U", 0)
    T = len(times)
    if landmarks.shape[0] != T or landmarks.shape[2:] != (2,) or landmarks.shape[1] == 0 or raw.shape != landmarks.shape \
            or presence.shape != (T,):
        raise bad(f"its arrays disagree: {T} timestamps, landmarks {landmarks.shape}, raw landmarks {raw.shape}, "
                  f"presence {presence.shape} (expected (T, L, 2) and (T,))")
    if T == 0:
        raise bad("it holds no frames")
    if scores is not None and (scores.shape != (T, len(SCORE_NAMES)) or np.isinf(scores).any()):
        raise bad(f"its scores are {scores.shape}, expected ({T}, {len(SCORE_NAMES)}) finite or NaN values")
    if (np.diff(times) <= 0).any():
        k = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise bad(f"its timestamps do not increase (frame {k + 1}: {times[k + 1]:.4f} s after {times[k]:.4f} s)")
    if size.shape != (2,) or not ((size >= 1) & (size <= 65536)).all():
        raise bad(f"its frame size is {size.tolist()}, expected [width, height] of 1 to 65536 pixels")
    if np.isinf(landmarks).any() or np.isinf(raw).any() or not np.isfinite(presence).all():
        raise bad("it holds infinite values")
    finite = np.isfinite(landmarks).all(axis=2)
    rows = np.flatnonzero(finite.any(axis=1))
    if len(rows):
        lm, ok = landmarks[rows], finite[rows][..., None]
        spread = (np.where(ok, lm, -np.inf).max(axis=1) - np.where(ok, lm, np.inf).min(axis=1)).max(axis=1)
        flat = rows[spread < 1.0]
        if len(flat):
            raise bad(f"in {len(flat)} frames (the first: {int(flat[0])}) every landmark lies at one point: "
                      "not a tracked face")
    return Track(landmarks, raw, presence, times.astype(np.float64), (int(size[0]), int(size[1])), str(source),
                 scores)


def track_video(path: str | Path, options: FaceTrackerOptions = FaceTrackerOptions(), allow_empty: bool = False,
                on_frame: Callable[[int, "object", "object"], None] | None = None,
                seconds: float | None = None) -> Track:
    """Track the face through a video (or image folder), streaming its frames.

    Parameters
    ----------
    on_frame : callable, optional
        Called as ``on_frame(index, frame, result)`` after each frame (progress, overlays).
    allow_empty : bool
        Return a track with no face instead of raising :class:`NoFaceError`.
    seconds : float, optional
        Only the frames of the first ``seconds`` (None: all of them).

    Raises
    ------
    InputNotFoundError
        If no frame lies within ``seconds``.
    """
    pts, raw, presence, times, scores = [], [], [], [], []
    size = None
    with VideoSource(path) as video, FaceTracker(options) as tracker:
        last_ms = -np.inf
        for frame in video:
            if seconds is not None and frame.time > seconds:
                break
            ms = frame.time * 1000.0
            if ms <= last_ms:  # a repeated or out-of-order timestamp: keep order, nudge forward
                ms = last_ms + 1e-3
            last_ms = ms
            result = tracker.detect_for_video(frame.rgb, ms)
            nan = np.full((478, 2), np.nan)
            pts.append(nan if result.landmarks is None else result.landmarks)
            raw.append(nan if result.raw_landmarks is None else result.raw_landmarks)
            presence.append(result.presence)
            scores.append(np.full(len(SCORE_NAMES), np.nan) if result.scores is None else result.scores)
            times.append(frame.time)
            size = video.size
            if on_frame is not None:
                on_frame(frame.index, frame, result)
    if size is None:
        raise InputNotFoundError(f"{path} has no frames" + (f" in its first {seconds:g} s" if seconds is not None else ""))
    track = Track(np.asarray(pts, np.float32), np.asarray(raw, np.float32), np.asarray(presence, np.float32),
                  np.asarray(times, np.float64), tuple(size), str(path), np.asarray(scores, np.float32).reshape(-1, len(SCORE_NAMES)))
    if not track.present.any() and not allow_empty:
        raise NoFaceError(f"no face found in {len(track)} frames of {path}; check the video, or pass --allow-empty")
    return track
