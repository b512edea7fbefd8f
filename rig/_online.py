"""The streaming solve: :class:`OnlineSolver` fits frames as a pipeline delivers them
(``physrig animate``), holding a warm-up back for the focal length and the calibration
that :mod:`rig._solve` makes from a whole track."""

from __future__ import annotations

import math

import numpy as np

from physrig import NoFaceError, RigFormatError
from rig._fit import FitOptions, SubspaceFitter
from rig._solve import FocalScan, _calibrate, focal_sample, intrinsics, least_expressive, neutral_scores


class OnlineSolver:
    """Fits frames as they arrive, for a streaming pipeline (``physrig animate``).

    The focal length and the actor calibration need data: the first ``warmup`` seconds
    (or up to the end of ``neutral``) are held back. The focal length is estimated on the
    first ``FOCAL_WARMUP`` seconds of them, and from then on each held frame is fitted
    with its weights free as it arrives (the first pass), all while the rest of the
    warm-up is still being tracked. At the warm-up's end the performer is calibrated on
    its least expressive second's worth of frames by that first pass (or on ``neutral``),
    then the held frames are fitted and every later one at once, warm-started from the
    last. Results come out in frame order.

    Parameters
    ----------
    rig : Rig
        With a landmark embedding.
    frame_size : (int, int)
        Width and height of the video, pixels.
    focal : float or None
        Pixels; None estimates it.
    neutral : (float, float) or None
        Seconds of neutral face; None takes the least expressive second's worth of frames of the warm-up.
    warmup : float
        Seconds held back before fitting starts.
    """

    #: Give up waiting for faces after this long: fit with a focal guess and no calibration.
    MAX_WAIT = 10.0
    #: Seconds of the warm-up the focal length is estimated on (all of a shorter one).
    FOCAL_WARMUP = 1.5

    def __init__(self, rig, frame_size, focal: float | None = None, neutral: tuple[float, float] | None = None,
                 calibrate_actor: bool = True, warmup: float = 2.0, options=None):
        if rig.embedding is None:
            raise RigFormatError("the rig has no landmark embedding; build one with `physrig embed --rig RIG -o RIG_EMBEDDED`")
        self.rig = rig
        self.size = tuple(frame_size)
        self.focal = focal
        self.neutral = neutral
        self.calibrate_actor = calibrate_actor
        self.until = neutral[1] if neutral is not None else warmup
        self.focal_until = min(self.FOCAL_WARMUP, self.until)
        self.options = options or FitOptions()
        self.fitter = None
        self.K = None
        self.offsets = np.zeros((len(rig.embedding.triangle), 3))
        self.calibration_frames = np.zeros(0, dtype=np.int64)
        self._held: list[tuple[int, float, np.ndarray, np.ndarray | None]] = []
        self._faces = 0  # how many of the held frames have a face
        self._rest_scores: np.ndarray | None = None  # each shape's score on the neutral frames
        self._scan: FocalScan | None = None  # the focal length's scan of the warm-up so far
        self._first: SubspaceFitter | None = None  # the first pass, once the focal length is known
        self._found: dict[int, tuple] = {}  # held position -> the first pass's (weights, R, t)

    @staticmethod
    def _present(landmarks: np.ndarray) -> bool:
        return int(np.isfinite(landmarks).all(axis=1).sum()) >= 6

    def push(self, index: int, timestamp: float, landmarks: np.ndarray, scores: np.ndarray | None = None):
        """Add one frame's landmarks (L, 2), NaN when absent, and the blendshape network's
        scores (K,) in the rig's shape order (or None). Returns the frames fitted now, an
        iterable of ``(index, FrameFit or None)`` (None: no face) to take in full before the
        next push: at the warm-up's end, its held frames, each fitted as it is taken."""
        L = len(self.rig.embedding.triangle)
        if landmarks.shape != (L, 2):
            raise RigFormatError(f"the track has {landmarks.shape[0]} landmarks per frame, the rig's embedding {L}; "
                                 "track and rig do not match")
        if self.fitter is not None:
            return [(index, self._fit(landmarks, scores))]
        self._held.append((index, timestamp, np.asarray(landmarks, dtype=np.float64), scores))
        self._faces += self._present(landmarks)
        faces = self._faces
        if self.K is not None:
            self._first_pass(len(self._held) - 1)
        elif self.focal is not None or (timestamp >= self.focal_until and faces >= 6):
            self._set_focal()
        else:
            self._scan_ahead()
        if (timestamp >= self.until and faces >= 6) or timestamp >= self.until + self.MAX_WAIT:
            return self._start()
        return []

    def finish(self):
        """The frames still held (a clip shorter than the warm-up), as :meth:`push` gives them."""
        return self._start() if self.fitter is None and self._held else []

    def _scan_ahead(self) -> None:
        """Scan the focal length on the newest held frame now if it will be in the focal
        length's sample (:func:`focal_sample`), so that the estimate has only the refinement
        left: the sample ends at the first frame at or past ``focal_until``, which the frame
        step so far foretells. (A wrong guess, where faces are missing or frames come
        unevenly, is only scanned in vain; the estimate scans what the sample really holds.)"""
        if len(self._held) < 2:
            return
        first, step = self._held[0][1], self._held[1][1] - self._held[0][1]
        if not step > 0:
            return
        sample = focal_sample(int(math.ceil((self.focal_until - first) / step - 1e-6)) + 1)
        for position in (0, 1) if len(self._held) == 2 else (len(self._held) - 1,):
            landmarks = self._held[position][2]
            if position in sample and self._present(landmarks):
                if self._scan is None:
                    self._scan = FocalScan(self.rig, *self.size)
                self._scan.scan(position, landmarks)

    def _set_focal(self) -> None:
        """The focal length (estimated on the frames held so far, unless given), and the
        first pass over those frames where the calibration will want it."""
        width, height = self.size
        if self.focal is None:
            landmarks = np.stack([l for _, _, l, _ in self._held])
            present = np.flatnonzero([self._present(l) for l in landmarks])
            scan = self._scan or FocalScan(self.rig, width, height)
            self.focal = scan.estimate(landmarks, present) if len(present) else 1.2 * width
            self._scan = None
        self.K = intrinsics(self.focal, width, height)
        if self.calibrate_actor and self.neutral is None:
            self._first = SubspaceFitter(self.rig, self.K, self.options)
            for position in range(len(self._held)):
                self._first_pass(position)

    def _first_pass(self, position: int) -> None:
        landmarks = self._held[position][2]
        if self._first is not None and self._present(landmarks):
            fit = self._first.fit(landmarks)
            self._found[position] = (fit.weights, fit.R, fit.t)

    def _fit(self, landmarks, scores=None):
        if not self._present(landmarks):
            self.fitter.reset()  # an absent frame: the next present one starts cleanly
            return None
        return self.fitter.fit(np.asarray(landmarks, dtype=np.float64), scores=scores)

    def _start(self):
        if self.K is None:
            self._set_focal()
        held, self._held = self._held, []
        landmarks = np.stack([l for _, _, l, _ in held])
        times = np.array([t for _, t, _, _ in held])
        present = np.flatnonzero([self._present(l) for l in landmarks])
        if self.calibrate_actor and len(present):
            starts = None
            if self.neutral is not None:
                frames = np.intersect1d(np.flatnonzero((times >= self.neutral[0]) & (times <= self.neutral[1])), present)
                if len(frames) == 0:
                    raise NoFaceError(f"no frame with a face between {self.neutral[0]} s and {self.neutral[1]} s "
                                      "for calibration")
            else:
                W0 = np.full((len(held), len(self.rig.names)), np.nan)
                for k, (weights, _, _) in self._found.items():
                    W0[k] = weights
                S0 = np.full(W0.shape, np.nan)
                for k, (_, _, _, s) in enumerate(held):
                    if s is not None:
                        S0[k] = s
                frames = np.intersect1d(least_expressive(W0, times, scores=S0), present)
                starts = [self._found[k][1:] for k in frames]
            self.offsets, poses = _calibrate(self.rig, self.K, landmarks, frames, starts=starts)
            self.calibration_frames = np.array([held[k][0] for k in frames])
            scored = [(held[k][3], pose) for k, pose in zip(frames, poses) if held[k][3] is not None]
            if scored:
                self._rest_scores = neutral_scores(self.rig.embedding, np.stack([s for s, _ in scored]),
                                                   [pose for _, pose in scored])
        self._first, self._found = None, {}
        self.fitter = SubspaceFitter(self.rig, self.K, self.options, self.offsets, self._rest_scores)
        # Fitted as they are taken: the stages after the solve start on the first of them.
        return ((index, self._fit(l, s)) for (index, _, l, s) in held)
