"""Solving a performance: a track's landmarks to head pose and blendshape weights per frame.

The camera's focal length is estimated once from the data (or given); the performer is
calibrated against the rig on neutral frames (given, or the least expressive second's worth);
then every present frame is fitted (:class:`rig.SubspaceFitter`), warm-started from the
last. :func:`solve_track` does it for a whole track, :class:`rig.OnlineSolver`
(:mod:`rig._online`) frame by frame as a stream delivers them.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from physrig import NoFaceError, RigFormatError
from rig._fit import FitOptions, FrameFit, SubspaceFitter
from rig._gaze import gaze as eye_gaze

#: Bumped when a solve's results change for the same track and rig (the stage cache's solves
#: made by an older solver are not reused).
SOLVER_REVISION = 4


@dataclass(frozen=True)
class Performance:
    """Weights and head pose through a video.

    Attributes
    ----------
    weights : ndarray, float64, (T, K)
        In [0, 1]; NaN where the frame has no face.
    names : list of str
    pose : ndarray, float64, (T, 4, 4)
        Camera from rig (OpenCV axes: x right, y down, z forward), metres; NaN where absent.
    K : ndarray, (3, 3)
        Camera intrinsics, pixels.
    residual : ndarray, (T,)
        RMS reprojection error per frame, pixels (NaN where absent).
    timestamps : ndarray, (T,)
        Seconds.
    offsets : ndarray, (L, 3)
        The actor calibration (rig space, metres).
    gaze : ndarray, (T, 2, 3) or None
        Each eye's rotation in the head's frame (rotation vectors, rig space, radians;
        left eye first; :func:`rig.gaze`), NaN where absent; None for a rig without eyes.
    """

    weights: np.ndarray
    names: list[str]
    pose: np.ndarray
    K: np.ndarray
    residual: np.ndarray
    timestamps: np.ndarray
    offsets: np.ndarray
    gaze: np.ndarray | None = None

    @property
    def present(self) -> np.ndarray:
        return np.isfinite(self.residual)


def observable_shapes(rig, threshold: float = 1e-3) -> np.ndarray:
    """(K,) bool: shapes that move some landmark by ``threshold`` metres across the view
    (x or y, frontal), as the tracker was measured to see them (or, without that, as the
    surface points move); the others cannot be seen in 2-D (the default head: cheekSquint,
    which the tracker barely follows; by the surface alone tongueOut, inside the mouth)."""
    emb = rig.embedding
    motion = emb.basis(rig)[emb.mask]  # (L, 3, K)
    return np.abs(motion[:, :2]).max(axis=(0, 1)) > threshold


def intrinsics(focal: float, width: int, height: int) -> np.ndarray:
    return np.array([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1.0]])


def estimate_focal(rig, landmarks: np.ndarray, frames: np.ndarray, width: int, height: int) -> float:
    """The focal length (pixels) whose fits of ``frames`` leave the least reprojection error:
    a scan over vertical fields of view of 15-90 degrees, then parabolic interpolation in
    log f to about 1% (golden sections where the scan's best is at its end and the cost
    still falls towards it).

    Six frames are fitted at each focal length (:func:`focal_sample`). Only the first scan
    point fits them from EPnP; every later evaluation starts each frame from its fit at the
    nearest focal length already tried, the translation scaled by the focal ratio (a longer
    lens sees the same picture from proportionally farther), and takes three Gauss-Newton
    steps. (:class:`FocalScan` does the same work a frame at a time.)
    """
    return FocalScan(rig, width, height).estimate(landmarks, frames)


def focal_sample(count: int) -> np.ndarray:
    """Which of ``count`` frames :func:`estimate_focal` fits: six spread evenly, the first and
    the last among them (positions into the frames given)."""
    return np.linspace(0, count - 1, min(6, count)).astype(int)


class FocalScan:
    """:func:`estimate_focal` in two parts: :meth:`scan` fits one frame at every scan point
    (a frame's scan needs no other frame, so a streaming solve scans each sample frame as it
    arrives), :meth:`estimate` scans what is missing and refines over the sample."""

    def __init__(self, rig, width: int, height: int):
        self.size = (width, height)
        self.fitter = SubspaceFitter(rig, intrinsics(1.0, width, height), FitOptions(temporal=0.0))
        fovs = np.radians(np.linspace(15, 90, 9))
        self.logs = np.log(0.5 * height / np.tan(fovs / 2))[::-1]  # log f rising
        self.scans: dict[int, list] = {}  # frame key -> its fits at self.logs

    def _fit(self, landmarks: np.ndarray, log_f: float, start=None, from_log: float | None = None):
        self.fitter.K = intrinsics(math.exp(log_f), *self.size)  # the rig's precomputation is kept
        if start is None:
            self.fitter.reset()
            return self.fitter.fit(landmarks)
        start = FrameFit(start.weights, start.R, start.t * math.exp(log_f - from_log), start.residual)
        return self.fitter.fit(landmarks, start=start, steps=3)

    def scan(self, key: int, landmarks: np.ndarray) -> None:
        """Fit the frame ``key`` at every scan point, each from the one before."""
        fits = [self._fit(landmarks, self.logs[0])]
        for i in range(1, len(self.logs)):
            fits.append(self._fit(landmarks, self.logs[i], fits[-1], self.logs[i - 1]))
        self.scans[key] = fits

    def estimate(self, landmarks: np.ndarray, frames: np.ndarray) -> float:
        """The focal length from the sample of ``frames`` (indices into ``landmarks``, also the
        keys :meth:`scan` was given)."""
        sample = frames[focal_sample(len(frames))]
        for k in sample:
            if int(k) not in self.scans:
                self.scan(int(k), landmarks[k])
        tried = {v: [self.scans[int(k)][i] for k in sample] for i, v in enumerate(self.logs)}  # log f -> fits

        def cost(log_f):
            near = min(tried, key=lambda v: abs(v - log_f))
            tried[log_f] = [self._fit(landmarks[k], log_f, s, near) for k, s in zip(sample, tried[near])]
            return sum(f.residual ** 2 for f in tried[log_f])

        logs = self.logs
        costs = [sum(f.residual ** 2 for f in tried[v]) for v in logs]
        i = int(np.argmin(costs))
        if 0 < i < len(logs) - 1:
            return float(math.exp(_parabolic_minimum(cost, logs[i - 1:i + 2], costs[i - 1:i + 2], 0.01)))
        # The scan's best is at its end: the minimum lies between its last two points, or at
        # the end itself where the cost still falls towards it.
        (a, fa), (b, fb) = ((logs[0], costs[0]), (logs[1], costs[1])) if i == 0 else \
            ((logs[-2], costs[-2]), (logs[-1], costs[-1]))
        m = (a + b) / 2
        fm = cost(m)
        if fm < min(fa, fb):  # bracketed between them: the parabolas, as above
            return float(math.exp(_parabolic_minimum(cost, [a, m, b], [fa, fm, fb], 0.01)))
        g = (math.sqrt(5) - 1) / 2  # golden sections
        c, d = b - g * (b - a), a + g * (b - a)
        fc, fd = cost(c), cost(d)
        while b - a > 0.01:
            if fc < fd:
                b, d, fd = d, c, fc
                c = b - g * (b - a)
                fc = cost(c)
            else:
                a, c, fc = c, d, fd
                d = a + g * (b - a)
                fd = cost(d)
        return float(math.exp((a + b) / 2))


def _parabolic_minimum(cost, xs, fs, tol: float) -> float:
    """The minimum of ``cost`` inside the bracket ``xs[0] < xs[1] < xs[2]`` (``fs[1]`` the
    lowest): successive parabolic interpolation through the best three points, a golden
    step into the larger side where the parabola's vertex is no use, until the vertex moves
    less than ``tol / 4`` or the bracket is narrower than ``tol`` (Brent's method, simplified).
    A smooth cost like the focal length's needs 3-5 evaluations where golden sections to
    the same width need 9."""
    (a, m, b), (fa, fm, fb) = xs, fs
    g = (3 - math.sqrt(5)) / 2
    for _ in range(20):
        if b - a <= tol:
            break
        num = (m - a) ** 2 * (fm - fb) - (m - b) ** 2 * (fm - fa)
        den = (m - a) * (fm - fb) - (m - b) * (fm - fa)
        v = m - 0.5 * num / den if den < 0 else None  # den < 0: the parabola opens upward
        if v is None or not a + tol / 4 < v < b - tol / 4 or abs(v - m) < tol / 8:
            v = m + g * (b - m) if b - m > m - a else m - g * (m - a)  # golden step
        fv = cost(v)
        close = abs(v - m) < tol / 4
        if fv < fm:  # v is the new middle; m bounds the side v moved away from
            if v > m:
                a, fa = m, fm
            else:
                b, fb = m, fm
            m, fm = v, fv
        elif v > m:
            b, fb = v, fv
        else:
            a, fa = v, fv
        if close:
            break
    return m


def calibrate(rig, K: np.ndarray, landmarks: np.ndarray, frames: np.ndarray, neighbours: int = 8) -> np.ndarray:
    """Per-landmark offsets (L, 3), rig space, that make the rig's neutral match the
    performer's on ``frames`` (which should be neutral).

    For each frame the head pose is fitted on the neutral shape (the weights held at 0);
    each observed landmark is lifted onto its camera ray at the model point's depth; the
    differences, brought into rig space, are averaged over the frames and smoothed over
    the face (each landmark takes the mean of its nearest ``neighbours``).
    """
    return _calibrate(rig, K, landmarks, frames, neighbours)[0]


def _calibrate(rig, K, landmarks, frames, neighbours: int = 8, starts=None):
    """:func:`calibrate`'s offsets and the head pose ``(R, t)`` fitted on each of ``frames``.

    ``starts``: each frame's pose ``(R, t)`` from an earlier fit (its weights free), which
    four Gauss-Newton steps refine to the neutral shape's pose as closely as EPnP and ten
    steps find it (to thousandths of a degree and of a millimetre), in a third of the time."""
    fitter = SubspaceFitter(rig, K, FitOptions(pose_only=True, first_iterations=10))
    poses = []
    Kinv = np.linalg.inv(K)
    acc = np.zeros_like(fitter.base)
    count = np.zeros(len(fitter.base))
    rest = np.zeros(fitter.n_weights)
    for j, k in enumerate(frames):
        l = landmarks[k]
        sel = fitter.mask & np.isfinite(l).all(axis=1)
        fitter.reset()
        if starts is None:
            fit = fitter.fit(l)
        else:
            fit = fitter.fit(l, start=FrameFit(rest, *starts[j], 0.0), steps=4)
        R, t = fit.R, fit.t
        poses.append((R, t))
        X = fitter.model_points(np.zeros(fitter.n_weights), R, t) @ R.T + t
        rays = np.c_[l, np.ones(len(l))] @ Kinv.T
        lifted = rays * X[:, 2:3]
        off = (lifted - X) @ R  # camera -> rig axes (R orthonormal: Rᵀ applied on the right)
        acc[sel] += off[sel]
        count[sel] += 1
    offsets = np.where(count[:, None] > 0, acc / np.maximum(count, 1)[:, None], 0.0)
    # The nearest neighbours of a few hundred points: all their distances (no k-d tree,
    # whose import alone would lengthen the warm-up).
    d2 = np.sum((fitter.base[:, None] - fitter.base[None]) ** 2, axis=2)
    nn = np.argpartition(d2, min(neighbours, len(d2)) - 1, axis=1)[:, :neighbours]
    return offsets[nn].mean(axis=1), poses


def neutral_scores(embedding, scores, poses) -> np.ndarray:
    """Each shape's median score (K,) over the blendshape network's scores (n, K) of
    neutral frames seen at ``poses`` (n camera-from-rig ``(R, t)``), less what the network
    reads into each frame's view alone (:meth:`rig.LandmarkEmbedding.score_view`); 0
    where none (a shape the network never scores, tongueOut, is all NaN)."""
    scores = np.asarray(scores, dtype=np.float64)
    if len(scores) == 0 or not np.isfinite(scores).any():
        return np.zeros(scores.shape[1])
    table = embedding.score_view_table()
    scores = scores - np.reshape([embedding.score_view(R, t, table) for R, t in poses], (len(poses), -1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nan_to_num(np.nanmedian(scores, axis=0), nan=0.0)


def least_expressive(weights: np.ndarray, timestamps: np.ndarray, seconds: float = 1.0,
                     scores: np.ndarray | None = None) -> np.ndarray:
    """Frame indices (sorted) of the least expressive ``seconds`` of the track: as many
    frames as that many seconds hold (at the median frame step), those with the smallest
    total weight, wherever they fall (all frames of a shorter track). A performer who
    never rests for a whole second still passes through neutral moments, and a contiguous
    second would carry whatever expression it held into the calibration.

    ``scores`` (n, K), the blendshape network's of the same frames (NaN where none), add
    their total to each frame's: the uncalibrated fit reads a performer's own face as
    weights too, which can hide an expression, where the network reads a raised brow as
    raised on any face."""
    total = np.where(np.isfinite(weights).all(axis=1), np.nansum(weights, axis=1), np.inf)
    if scores is not None:
        total = total + np.nansum(scores, axis=1)
    step = float(np.median(np.diff(timestamps))) if len(timestamps) > 1 else 0.0
    count = len(total) if not step > 0 else max(1, int(round(seconds / step)))
    return np.sort(np.argsort(total, kind="stable")[:count])


def solve_track(track, rig, focal: float | None = None, neutral: tuple[float, float] | None = None,
                calibrate_actor: bool = True, options=None, on_frame=None) -> Performance:
    """Fit every present frame of ``track`` to ``rig`` (see the module's notes); where the
    track has blendshape scores (``track.scores_for``), each frame's weights are pulled
    towards them, measured from the calibration's neutral frames (:func:`neutral_scores`)."""
    if rig.embedding is None:
        raise RigFormatError("the rig has no landmark embedding; build one with `physrig embed --rig RIG -o RIG_EMBEDDED`")
    L = len(rig.embedding.triangle)
    if track.landmarks.shape[1] != L:
        raise RigFormatError(f"the track has {track.landmarks.shape[1]} landmarks per frame, the rig's embedding {L}; "
                             "track and rig do not match")
    landmarks = track.landmarks.astype(np.float64)
    present = np.flatnonzero(np.isfinite(landmarks).all(axis=2).sum(axis=1) >= 6)
    if len(present) == 0:
        raise NoFaceError(f"the track has no frame with a face ({len(track)} frames); nothing to solve")
    width, height = track.frame_size
    f = focal or estimate_focal(rig, landmarks, present, width, height)
    K = intrinsics(f, width, height)
    options = options or FitOptions()

    scores = track.scores_for(rig.names) if getattr(track, "scores", None) is not None else None

    def run(offsets, scores=None, rest=None):
        fitter = SubspaceFitter(rig, K, options, offsets, rest)
        T = len(landmarks)
        W = np.full((T, len(rig.names)), np.nan)
        pose = np.full((T, 4, 4), np.nan)
        res = np.full(T, np.nan)
        for k in range(T):
            if k not in present_set:
                fitter.reset()  # an absent frame: the next present one starts cleanly
            else:
                r = fitter.fit(landmarks[k], scores=None if scores is None else scores[k])
                W[k], res[k] = r.weights, r.residual
                pose[k] = np.eye(4)
                pose[k, :3, :3], pose[k, :3, 3] = r.R, r.t
            if on_frame is not None:
                on_frame()
        return W, pose, res

    present_set = set(present.tolist())
    offsets, rest, starts = np.zeros((L, 3)), None, None
    if calibrate_actor:
        if neutral is not None:
            frames = np.flatnonzero((track.timestamps >= neutral[0]) & (track.timestamps <= neutral[1]))
            frames = np.intersect1d(frames, present)
            if len(frames) == 0:
                raise NoFaceError(f"no frame with a face between {neutral[0]} s and {neutral[1]} s for calibration")
        else:
            W0, pose0, _ = run(None)
            frames = np.intersect1d(least_expressive(W0, track.timestamps, scores=scores), present)
            starts = [(pose0[k, :3, :3], pose0[k, :3, 3]) for k in frames]
        offsets, poses = _calibrate(rig, K, landmarks, frames, starts=starts)
        if scores is not None:
            rest = neutral_scores(rig.embedding, scores[frames], poses)
    W, pose, res = run(offsets, scores, rest)
    return Performance(W, list(rig.names), pose, K, res, track.timestamps, offsets, eye_gaze(rig, W))
