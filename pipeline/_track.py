"""``physrig track``: a video's face landmarks to a track file, optionally with an overlay video."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

from pipeline._progress import progress_bar
from tracking import OneEuroParams


@dataclass(frozen=True)
class TrackConfig:
    """Options of ``physrig track``.

    Attributes
    ----------
    video : Path
        A video file or a folder of images.
    output : Path
        The track file (.npz) to write.
    overlay : Path or None
        An MP4 of the input with the landmarks drawn.
    allow_empty : bool
        Write a track even when no face is found.
    face_index : int
        Which face to follow: 0 the largest.
    smoothing : bool
        Apply the One Euro filter.
    min_cutoff, filter_beta : float
        The One Euro filter's cutoff at rest (Hz) and speed coefficient; by default the
        filter's own, which ``physrig animate`` tracks with.
    """

    video: Path
    output: Path
    overlay: Path | None = None
    allow_empty: bool = False
    face_index: int = 0
    smoothing: bool = True
    min_cutoff: float = OneEuroParams.min_cutoff
    filter_beta: float = OneEuroParams.beta


def run_track(config: TrackConfig):
    """Track and write the outputs; returns the :class:`tracking.Track`.

    The outputs are checked writable before any work; the overlay is written to a
    temporary name and kept only if tracking completes.
    """
    from physrig.io import check_writable
    from render import Mp4Writer, draw_landmarks
    from tracking import FaceTrackerOptions, VideoSource, save_track, track_video

    check_writable(config.output, "track file")
    if config.overlay is not None:
        check_writable(config.overlay, "overlay video")
    with VideoSource(config.video) as probe:  # fails early on a file that is not a video
        fps = probe.fps
        total = probe.frame_count_hint
    smoothing = OneEuroParams(min_cutoff=config.min_cutoff, beta=config.filter_beta) if config.smoothing else None
    options = FaceTrackerOptions(face_index=config.face_index, smoothing=smoothing)
    with contextlib.ExitStack() as stack:
        advance = stack.enter_context(progress_bar("track", total))
        overlay: list = []

        def on_frame(index, frame, result):
            if config.overlay is not None:
                if not overlay:
                    h, w = frame.rgb.shape[:2]
                    overlay.append(stack.enter_context(Mp4Writer(config.overlay, fps, w, h)))
                img = frame.rgb.copy()
                if result.landmarks is not None:
                    draw_landmarks(img, result.landmarks)
                overlay[0].write(img)
            advance()

        track = track_video(config.video, options, allow_empty=config.allow_empty, on_frame=on_frame)
        save_track(config.output, track)
    return track
