"""The stages of ``physrig animate``, one object each, joined by :class:`pipeline._stages.Pipeline`.

decode → track → solve → simulate → render → encode. Each object owns its state and has
the methods a :class:`pipeline._stages.Stage` calls: ``work(item)`` (yields zero, one or
several :class:`Frame`), and where it needs them ``setup()``, ``flush()`` and ``close(ok)``.
What a stage leaves for the run's end (a new track for the cache, the fitted rows) it
keeps as attributes, read by :class:`pipeline._animate.AnimateRun` once the pipeline is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physrig import NoFaceError, RigFormatError
from physrig.axes import CV_TO_GL
from pipeline._stages import Background, Stage
from tracking import SCORE_NAMES, scores_for


@dataclass
class Frame:
    """One video frame on its way through the stages.

    ``index``: in the video; ``time``: seconds from ``--start``; ``rgb``: the picture
    (H, W, 3) uint8 until the left panel is made of it (then at its output size, or None);
    ``landmarks`` (L, 2) pixels or None (no face); ``scores`` (51,) the blendshape
    network's reading of them, or None; ``weights`` (K,) and ``pose`` (4, 4,
    camera from rig, OpenCV axes) once fitted, None without a face; ``residual`` pixels;
    ``surface`` (n, 3, rig space) once simulated; ``image`` and ``shot``: the picture end's.
    """

    index: int
    time: float
    rgb: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    scores: np.ndarray | None = None
    weights: np.ndarray | None = None
    pose: np.ndarray | None = None
    residual: float = math.nan
    surface: np.ndarray | None = None
    image: np.ndarray | None = None
    shot: object = None


class Decode:
    """The frames of ``video`` from ``start`` to ``end`` seconds (the source stage)."""

    def __init__(self, video: Path, start: float, end: float | None):
        self.video, self.start, self.end = video, start, end

    def work(self, _):
        from tracking import VideoSource

        with VideoSource(self.video) as src:
            for frame in src:
                if frame.time < self.start - 1e-9:
                    continue
                if self.end is not None and frame.time >= self.end - 1e-9:
                    break
                yield Frame(frame.index, frame.time - self.start, frame.rgb)


class Track:
    """Each frame's landmarks and blendshape scores: the tracker's, written to a new cache
    entry as they come, or a cached track's read back a frame at a time. Then the picture is cut down to what
    the render needs: the left panel at its output size (``panel``: (width, height)), or
    nothing without one, so that the frames held during the solve's warm-up stay small.

    Parameters
    ----------
    tracker : Background
        The :class:`tracking.FaceTracker` being made (its models loaded), used only where
        there is no cached track.
    cache : StageCache
    key : str
        The track's cache key.
    cached : (file, frames, landmarks, scores) or None
        A cached track (:meth:`StageCache.landmarks`).
    landmarks : int
        Landmarks per frame the rig's embedding expects.
    panel : (int, int) or None
        The left panel's size; None when there is none.
    scale : float
        The panel's scale from the input (1: the input as it is).
    """

    def __init__(self, tracker: Background, cache, key: str, cached, landmarks: int, panel: tuple[int, int] | None,
                 scale: float):
        self.starting, self.cache, self.key, self.cached = tracker, cache, key, cached
        self.L = landmarks
        self.panel, self.scale = panel, scale
        self.tracker = None
        self.writer = None  # the new cache entry's landmarks, until committed
        self.written = 0
        self.count = 0

    def setup(self) -> None:
        if self.cached is None:
            self.tracker = self.starting.result()
            self.writer = self.cache.landmark_writer(self.key)

    def work(self, item: Frame):
        import cv2

        k = self.count
        self.count += 1
        if self.cached is not None:
            fh, frames, L_cached, S = self.cached
            if k >= frames or L_cached != self.L or S != len(SCORE_NAMES):
                raise RigFormatError("the cached track does not match the video; remove $PHYSRIG_HOME/animate")
            row = np.frombuffer(fh.read((2 * self.L + S) * 4), dtype="<f4")
            L = row[:2 * self.L].reshape(self.L, 2)
            present = np.isfinite(L).all()
            item.landmarks = L.astype(np.float64) if present else None
            item.scores = row[2 * self.L:].copy() if present else None
        else:
            result = self.tracker.detect_for_video(item.rgb, item.time * 1000.0 + k * 1e-6)
            item.landmarks, item.scores = result.landmarks, result.scores
            if self.writer is not None:
                row = np.full(2 * self.L + len(SCORE_NAMES), np.nan, "<f4")
                if result.landmarks is not None:
                    row[:2 * self.L], row[2 * self.L:] = result.landmarks.ravel(), result.scores
                self.writer.write(row.tobytes())
                self.written += 1
        if self.panel is None:
            item.rgb = None
        elif self.scale != 1.0:
            item.rgb = cv2.resize(item.rgb, self.panel, interpolation=cv2.INTER_AREA)
        yield item

    def close(self, ok: bool) -> None:
        self.starting.wait()  # unused where the track was cached, but still loading, maybe
        if self.tracker is not None:
            self.tracker.close()
        if self.cached is not None:
            self.cached[0].close()
        if not ok:
            self.abandon()

    def commit(self) -> None:
        """Keep the new track in the cache (the run succeeded)."""
        if self.writer is not None:
            self.cache.commit_landmarks(self.key, self.writer, self.written, self.L, len(SCORE_NAMES))
            self.writer = None

    def abandon(self) -> None:
        """Drop the new track's partial file: nothing half-written is kept."""
        if self.writer is not None:
            self.writer.close()
            Path(self.writer.name).unlink(missing_ok=True)
            self.writer = None


class Solve:
    """Head pose and weights per frame: the :class:`rig.OnlineSolver` (which holds its
    warm-up's frames back), or a cached solve read back, both ``loaded()``'s (the run's
    set-up, waited for as the stage starts: the frames tracked meanwhile wait in its queue).
    ``rows`` collects each frame's ``(time, weights, pose, residual)`` for the exports."""

    def __init__(self, loaded, landmarks: int, video: Path):
        self.loaded, self.L, self.video = loaded, landmarks, video
        self.solver, self.cached = None, None
        self.rows: dict[int, tuple] = {}
        self._held: dict[int, Frame] = {}

    def setup(self) -> None:
        run = self.loaded()  # the set-up's solver and cached solve, once loaded
        self.solver, self.cached = run.solver, run.cached_solve

    def work(self, item: Frame):
        if self.cached is not None:
            j = len(self.rows)
            present = np.isfinite(self.cached["residual"][j])
            item.weights = self.cached["weights"][j] if present else None
            item.pose = self.cached["pose"][j] if present else None
            item.residual = float(self.cached["residual"][j])
            self.rows[item.index] = (item.time, item.weights, item.pose, item.residual)
            yield item
            return
        self._held[item.index] = item
        L = item.landmarks if item.landmarks is not None else np.full((self.L, 2), np.nan)
        scores = None if item.scores is None else scores_for(self.solver.rig.names, item.scores)
        for index, fit in self.solver.push(item.index, item.time, L, scores):
            yield self._finish(self._held.pop(index), fit)

    def _finish(self, item: Frame, fit) -> Frame:
        if fit is not None:
            item.weights = fit.weights
            item.pose = np.eye(4)
            item.pose[:3, :3], item.pose[:3, 3] = fit.R, fit.t
            item.residual = float(fit.residual)
        self.rows[item.index] = (item.time, item.weights, item.pose, item.residual)
        return item

    def flush(self):
        if self.cached is None:
            for index, fit in self.solver.finish():
                yield self._finish(self._held.pop(index), fit)
        if not any(np.isfinite(r[3]) for r in self.rows.values()):
            raise NoFaceError(f"no face found in the {len(self.rows)} frames of {self.video}; check the video "
                              "(a face, lit, facing the camera) and --start/--end")

    def arrays(self, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows in frame order: times (T,), weights (T, K), poses (T, 4, 4) and
        residuals (T,), NaN where a frame had no face."""
        rows = [self.rows[k] for k in sorted(self.rows)]
        times = np.array([r[0] for r in rows])
        weights = np.array([r[1] if r[1] is not None else np.full(K, np.nan) for r in rows])
        poses = np.array([r[2] if r[2] is not None else np.full((4, 4), np.nan) for r in rows])
        residual = np.array([r[3] for r in rows])
        return times, weights, poses, residual


class Simulate:
    """The character's output surface per frame (:class:`rig.PhysicsLayer`, made by the
    set-up's ``build_physics()`` in a thread of its own from when the stage's thread starts:
    beside the tracking and the solve's warm-up, which share the stage's thread, not before
    them); a frame with no face shows the neutral and restarts the simulation at rest."""

    def __init__(self, loaded, fps: float):
        self.loaded, self.fps = loaded, fps
        self.neutral = None
        self._building: Background | None = None
        self._last: float | None = None

    def setup(self) -> None:
        run = self.loaded()  # the character and its spring mesh's maker, once the set-up has them
        self.neutral = run.character.neutral
        self._building = Background(run.build_physics, "physics")

    def close(self, ok: bool) -> None:
        if self._building is not None:  # a run that stopped before its first frame here
            self._building.wait()

    @property
    def physics(self):
        """The :class:`rig.PhysicsLayer`, once built (None before the stage has started);
        raises what the build raised."""
        return None if self._building is None else self._building.result()

    def work(self, item: Frame):
        if item.weights is None:
            self.physics.reset()
            item.surface = self.neutral
            self._last = None
            yield item
            return
        world = np.eye(4)
        world[:3] = CV_TO_GL @ item.pose[:3]
        dt = 1.0 / self.fps if self._last is None else max(item.time - self._last, 1e-4)
        self._last = item.time
        item.surface, _ = self.physics.step(item.weights, world, dt)
        yield item


def shot(item: Frame, scale: float):
    """The picture end's view of a frame (:class:`pipeline._picture.Shot`): the left panel
    with its landmarks in panel pixels, the surface and the head's turn as the camera sees it."""
    from pipeline._picture import Shot

    rotation = None if item.pose is None else CV_TO_GL @ item.pose[:3, :3]
    landmarks = None if item.landmarks is None or item.rgb is None else (item.landmarks * scale).astype(np.float32)
    return Shot(item.index, item.time, item.rgb, landmarks, item.surface.astype(np.float32), rotation,
                item.weights is not None)


def local_picture(spec, scale: float) -> list[Stage]:
    """Render and encode in this thread (the sequential baseline)."""
    from pipeline._picture import Presenter

    presenter = Presenter(spec)

    def render(item: Frame):
        item.shot = shot(item, scale)
        item.image = presenter.render(item.shot)
        yield item

    def encode(item: Frame):
        presenter.encode(item.shot, item.image)
        item.image = item.rgb = item.shot = None
        yield item

    return [Stage("render", render, setup=presenter.open_render, close=lambda ok: presenter.close_render()),
            Stage("encode", encode, setup=presenter.open_encode, close=presenter.close_encode)]


def remote_picture(child, scale: float) -> list[Stage]:
    """Render and encode in the render process (:class:`pipeline._present.PresenterProcess`):
    here the stages only hand each shot over and wait for its acknowledgement."""

    def render(item: Frame):
        child.send(shot(item, scale))
        item.rgb = item.surface = None
        yield item

    def encode(item: Frame):
        child.acknowledged(item.index)
        yield item

    return [Stage("render", render), Stage("encode", encode, close=lambda ok: child.close(keep=ok))]
