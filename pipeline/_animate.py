"""``physrig animate``: video in, a physically enriched animated face out.

Stages (``pipeline._animate_stages``): decode → track → solve → simulate (the spring mesh
and the physical-rigging energy) → render (and the side-by-side composite) → encode (MP4,
PC2). Decode and track each have a thread, solve and simulate share one; render and
encode run in a process of their own (``pipeline._present``), out of this one's GIL.
The fit always uses the default human head (the performer is human); its 52 weights
drive the character, cloned from the head when it has no ARKit shapes of its own.

Track, solve and clone results are kept in the stage cache (``pipeline._cache``): a second
run with another β or stiffness tracks nothing again.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, PhysrigError, UsageError, __version__
from pipeline._look import render_options

LAYOUTS = ("side-by-side", "render")
#: The composite is at most this tall (a 4K input is shown scaled down).
MAX_HEIGHT = 720
#: The suffixes of a per-vertex β map.
BETA_MAPS = (".json", ".npy")
#: Seconds of video the solve holds back (without --neutral) for the focal length and the calibration.
WARMUP_S = 2.0


@dataclass(frozen=True)
class AnimateConfig:
    """Options of ``physrig animate`` (see its ``--help``).

    ``beta`` is a number >= 0 or a ``.json``/``.npy`` map (:func:`rig.beta_map`);
    ``frequency`` (Hz) and ``damping_ratio`` the tissue's ringing (:func:`rig.tune`), or ``stiffness`` (N/m)
    and ``damping`` (N·s/m) set directly (None: from those), ``density`` (kg/m³) and
    ``thickness`` (metres, None: the first of :attr:`rig.PhysicsLayer.THICKNESSES` the mesh
    takes) are the spring mesh's; ``start``/``end`` seconds of the video; ``csv``/``glb``/``pc2``/``report``
    the exports (None: not written, but the report, which defaults to :attr:`report_path`);
    ``csv_fps`` the CSV's frame rate (None: the video's frames); ``network_prior`` the fit's
    pull towards the blendshape network's scores (:class:`rig.FitOptions`' ``learned``; None its default, 0 off); ``physics_file`` a physics file
    (:func:`rig.read_physics`, saved by ``physrig studio``) whose settings and maps replace
    ``beta`` and the tissue's.

    Raises
    ------
    UsageError
        For an option out of its range, naming its flag.
    """

    video: Path
    output: Path = Path("out/animate.mp4")
    character: str | None = None
    beta: float | str | Path = 1.0
    stiffness: float | None = None
    damping: float | None = None
    frequency: float = 8.0
    damping_ratio: float = 0.5
    density: float = 1050.0
    thickness: float | None = None
    physics: bool = True
    layout: str = "side-by-side"
    csv: Path | None = None
    csv_fps: float | None = 60.0
    glb: Path | None = None
    pc2: Path | None = None
    report: Path | None = None
    start: float | None = None
    end: float | None = None
    focal: float | None = None
    neutral: tuple[float, float] | None = None
    calibrate: bool = True
    network_prior: float | None = None
    cache: bool = True
    samples: int = 0
    physics_file: Path | None = None

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise UsageError(f"--layout must be one of {', '.join(LAYOUTS)}, found {self.layout!r}")
        for name in ("stiffness", "density", "thickness", "frequency"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise UsageError(f"--{name.replace('_', '-')} must be positive, found {getattr(self, name)}")
        for name in ("damping", "damping_ratio"):
            if getattr(self, name) is not None and not getattr(self, name) >= 0:
                raise UsageError(f"--{name.replace('_', '-')} must be zero or positive, found {getattr(self, name)}")
        if isinstance(self.beta, (str, Path)):
            if Path(self.beta).suffix.lower() not in BETA_MAPS:
                raise UsageError(f"--beta must be a number >= 0 or a {'/'.join(BETA_MAPS)} map, found {str(self.beta)!r}")
        elif not self.beta >= 0:
            raise UsageError(f"--beta must be a number >= 0 or a {'/'.join(BETA_MAPS)} map, found {self.beta}")
        if self.csv_fps is not None and not self.csv_fps > 0:
            raise UsageError(f"--csv-fps must be a positive number or 'source', found {self.csv_fps}")
        if self.start is not None and self.end is not None and not self.end > self.start:
            raise UsageError(f"--end ({self.end}) must be after --start ({self.start})")

    @property
    def report_path(self) -> Path:
        return self.report if self.report is not None else self.output.with_suffix(".report.json")


@contextlib.contextmanager
def _stage(name: str):
    """Errors raised in the block name the stage (work done before the pipeline starts)."""
    from pipeline._stages import StageError, named_error

    try:
        yield
    except PhysrigError as exc:
        raise named_error(StageError(name, exc)) from None


def solve_key(track_key: str, config: AnimateConfig) -> str:
    """The stage cache's key of the solve of the track ``track_key`` with ``config``'s
    settings, by this solver (:data:`rig.SOLVER_REVISION`) on this default head."""
    import rig
    from pipeline._assets import default_rig_path
    from pipeline._cache import cache_key, hash_file
    from pipeline._embed import EMBEDDING_RECIPE

    c = config
    return cache_key("solve", track_key, rig.SOLVER_REVISION, hash_file(default_rig_path()), EMBEDDING_RECIPE,
                     c.focal, c.neutral, c.calibrate, rig.fit_options(c.network_prior))


def tracker_options():
    """The tracker's options here: one thread, not spinning, for each model. The stages run
    side by side and fill the cores themselves; one thread apiece costs the least CPU time
    a frame."""
    from tracking import FaceTrackerOptions

    return FaceTrackerOptions(threads=1, spin=False)


def _ranges(indices: list[int]) -> list[list[int]]:
    """Runs of consecutive integers as ``[first, last]`` pairs."""
    out: list[list[int]] = []
    for i in indices:
        if out and out[-1][1] == i - 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


class AnimateRun:
    """One run of ``physrig animate``: :meth:`run` sets up, runs the stages, writes the
    exports and returns :meth:`report`'s dict.

    ``sequential``: every stage in one thread, one frame at a time through all of them (the
    baseline of benchmarks/animate.py; the output is the same). ``started``: the
    ``time.perf_counter()`` the wall time and the real-time factor count from (the
    command's start, its imports included); default: the run's creation.
    """

    def __init__(self, config: AnimateConfig, sequential: bool = False, started: float | None = None):
        self.config = config
        self.sequential = sequential
        self.started = time.perf_counter() if started is None else started
        self.video = Path(config.video)
        self.timings: dict[str, float] = {}

    # ------------------------------------------------------------------ set-up

    def _probe(self) -> None:
        """Refuse a missing video, probe it, size the output and find whether the cache holds
        its track: all the tracker needs to start (the rigs load beside it, :meth:`_load`)."""
        from physrig.io import partial_path
        from physrig.paths import cache_home, face_models_fingerprint
        from pipeline._cache import StageCache, cache_key, hash_file
        from render import even_size, has_audio
        from tracking import TRACKER_REVISION, VideoSource

        c = self.config
        if not self.video.exists():
            raise InputNotFoundError(f"video not found: {self.video}")
        self.cache = StageCache(cache_home() / "animate" if c.cache else None)
        with _stage("decode"):
            with VideoSource(self.video) as probe:
                self.frames_hint = probe.frame_count_hint
                self.fps = float(probe.fps)
                first = next(iter(probe))  # the upright size (a phone video's rotation applied)
                self.size = first.rgb.shape[1::-1]
            self.audio = has_audio(self.video)
        # The output: the input (scaled to at most MAX_HEIGHT) beside a 4:3 render of the same height.
        width, height = self.size
        out_h = min(height, MAX_HEIGHT)
        self.scale = out_h / height
        left_w = int(round(width * self.scale))
        self.render_size = even_size(int(round(out_h * 4 / 3)), out_h)
        self.out_size = (self.render_size[0] + (left_w if c.layout == "side-by-side" else 0), out_h)
        self.panel = (left_w, out_h) if c.layout == "side-by-side" else None
        # With audio, the picture goes to a temporary file first (its audio is muxed in at the end).
        self.video_target = partial_path(c.output, "video") if self.audio else c.output
        self.start = c.start or 0.0
        self.track_key = cache_key("track", __version__, TRACKER_REVISION, hash_file(self.video), c.start, c.end,
                                   repr(replace(tracker_options(), model_dir=None)), face_models_fingerprint())
        self.cached_track = self.cache.landmarks(self.track_key)
        if self.cached_track is None:
            self.cache.status.setdefault("solve", "miss")

    def _load(self, child) -> None:
        """Refuse an output that cannot be written, load the rigs, start the picture end
        (``child``, None when sequential), read a physics file, find whether the cache holds
        the solve and make the solver. In a thread of its own, while the video is tracked:
        rig's imports and the rigs' loading take most of a second."""
        from export import EXPORTERS
        from physrig.io import check_writable
        from pipeline._character import load_character
        from pipeline._embed import default_embedded_rig
        from pipeline._picture import PresentSpec
        from rig import OnlineSolver, PhysicsLayer, face_paint, fit_options, primitive_vertices

        c = self.config
        clock = time.perf_counter()
        for path, what in ((c.output, "video output"), (c.csv, EXPORTERS[".csv"].what),
                           (c.glb, EXPORTERS[".glb"].what), (c.pc2, EXPORTERS[".pc2"].what),
                           (c.report_path, EXPORTERS[".json"].what)):
            if path is not None:
                check_writable(path, what)
        self.source = default_embedded_rig()
        with _stage("character"):
            self.character = ch = load_character(c.character, self.source, self.cache)
        self.spec = PresentSpec(ch.neutral, ch.faces, ch.face_part, list(ch.part_names),
                                render_options(*self.render_size, c.samples), c.layout, self.out_size, self.fps,
                                self.video_target, c.pc2, primitive_vertices(ch), self.start, face_paint(ch))
        if child is not None:
            child.start(self.spec)
        # The spring mesh (its tetrahedra and factored system) is built by the simulate stage,
        # in its own thread while the video is tracked; a physics file is read here, so that
        # a bad one is refused before any frame is fitted.
        with _stage("simulate"):
            if c.physics_file is not None:  # the tissue and maps painted in physrig studio
                from rig import read_physics

                s = read_physics(c.physics_file, ch.n_vertices)
                self.build_physics = functools.partial(
                    PhysicsLayer, ch, s.beta, s.stiffness, s.damping, s.density, s.thickness, c.physics, s.frequency,
                    s.damping_ratio, fixed=s.fixed, free=s.free)
            else:
                self.build_physics = functools.partial(PhysicsLayer, ch, c.beta, c.stiffness, c.damping, c.density,
                                                       c.thickness, c.physics, c.frequency, c.damping_ratio)
        self.solve_key = solve_key(self.track_key, c)
        self.cached_solve = self.cache.load("solve", self.solve_key) if self.cached_track is not None else None
        self.solver = OnlineSolver(self.source, self.size, c.focal, c.neutral, c.calibrate, warmup=WARMUP_S,
                                   options=fit_options(c.network_prior))
        self.timings["setup_s"] = time.perf_counter() - clock

    # ------------------------------------------------------------------ the stages

    def _pipeline(self, child, progress):
        from pipeline._animate_stages import Decode, Simulate, Solve, Track, local_picture, remote_picture
        from pipeline._stages import Pipeline, Stage

        from tracking import N_LANDMARKS

        def loaded():
            self.loading.result()
            return self

        self.track = Track(self.tracker, self.cache, self.track_key, self.cached_track, N_LANDMARKS, self.panel,
                           self.scale)
        self.solve = Solve(loaded, N_LANDMARKS, self.video)
        self.simulate = Simulate(loaded, self.fps)
        picture = local_picture(self.spec, self.scale) if child is None else remote_picture(child, self.scale)
        stages = [Stage.of("decode", Decode(self.video, self.start, self.config.end)), Stage.of("track", self.track),
                  Stage.of("solve", self.solve),
                  Stage.of("simulate", self.simulate)] + picture
        # The solve holds its warm-up's frames back (seconds of them) while it estimates the
        # focal length and calibrates: a queue that deep lets the tracker run on meanwhile.
        until = self.config.neutral[1] if self.config.neutral is not None else WARMUP_S
        warmup_frames = min(int(math.ceil(self.fps * until)) + 1, 150)
        # The solve and the simulation share a thread: both hold the GIL most of their time,
        # and two threads of them only add the switching between them.
        return Pipeline(stages, on_item=(lambda name: progress(name)) if progress else None,
                        depths={"solve": max(6, warmup_frames)}, together=("simulate",))

    def _total_frames(self) -> int | None:
        """The frames the progress bars expect (None when the container does not say)."""
        if not self.frames_hint:
            return None
        end = self.config.end if self.config.end is not None else self.frames_hint / self.fps
        return max(1, int(round((end - self.start) * self.fps)))

    def run(self, progress=None) -> dict:
        """Run the whole command; returns the report (also written as JSON).

        ``progress``: a :class:`pipeline._progress.StageProgress` (or None for none).
        """
        from pipeline._present import PresenterProcess

        # The picture end's process starts first, before this one's own heavy imports (the
        # tracker's, a tenth of a second with the other core idle): its imports (most of a
        # second) come up while the video is probed, the tracker started and the rest of the
        # set-up done beside the tracking, which sends it its spec.
        child = None if self.sequential else PresenterProcess()
        from pipeline._stages import Background
        from tracking import FaceTracker

        # The tracker's models load meanwhile too, on the other core (unused where the track
        # turns out to be cached).
        self.tracker = Background(lambda: FaceTracker(tracker_options()), "tracker")
        self.loading = None
        try:  # until the pipeline owns the child (its encode stage closes it), a failure here aborts it
            self._probe()
            # The rest of the set-up in a thread: the tracker starts without waiting for it.
            self.loading = Background(lambda: self._load(child), "set-up")
            if child is None:  # the sequential baseline renders in this thread: it needs the spec now
                self.loading.result()
            pipeline = self._pipeline(child, progress)
        except BaseException:
            if self.loading is not None:
                self.loading.wait()  # first: it may still be sending the child its spec
            if child is not None:
                child.close(keep=False)
            self.tracker.wait()
            raise

        from threadpoolctl import threadpool_limits

        from export import write_report
        from pipeline._stages import StageError, named_error

        if child is not None:
            child.stop = pipeline.stopping  # a stage waiting on the child gives up when the pipeline stops
        if progress is not None:
            progress.start([s.name for s in pipeline.stages], self._total_frames())
        try:
            # OpenBLAS's threads spin-wait after every small matrix product (the fit, the
            # energy), taking the cores the renderer and tracker need: one BLAS thread here.
            with threadpool_limits(limits=1, user_api="blas"):
                pipeline.run_sequential() if self.sequential else pipeline.run()
        except BaseException as exc:
            self.loading.wait()  # first: it may still be sending the child its spec
            if child is not None:
                child.close(keep=False)
            self.track.abandon()  # the run failed: its track is not kept
            if isinstance(exc, StageError):
                if exc.error is self.loading.error:  # a stage waited on the set-up, which failed: its error
                    raise exc.error from None
                raise named_error(exc) from None
            raise
        finally:
            if progress is not None:
                progress.stop()
        frames = pipeline.stats["encode"].items
        if frames == 0:
            raise InputNotFoundError(f"no frames of {self.video} between {self.start} s and {self.config.end} s")
        perf = self._finish()
        report = self.report(pipeline, child, perf, frames)
        write_report(self.config.report_path, report)
        return report

    # ------------------------------------------------------------------ the end

    def _finish(self):
        """The run succeeded: the audio, the cache entries and the exports. Returns the
        :class:`rig.Performance`."""
        from export import Take, write_exports
        from render import mux_audio
        from rig import Performance, gaze

        c = self.config
        times, weights, poses, residual = self.solve.arrays(len(self.source.names))
        if self.audio:
            try:
                mux_audio(self.video_target, self.video, c.output, self.start, c.end)
            finally:
                self.video_target.unlink(missing_ok=True)
        self.track.commit()
        if self.cached_solve is None:
            self.cache.save("solve", self.solve_key, weights=weights, pose=poses, residual=residual)
        K = self.solver.K if self.solver.K is not None else np.eye(3)
        perf = Performance(weights, list(self.source.names), poses, K, residual, times, self.solver.offsets,
                           gaze(self.source, weights))
        write_exports(Take(perf, self.fps, self.character, csv_fps=c.csv_fps), {".csv": c.csv, ".glb": c.glb})
        return perf

    def report(self, pipeline, child, perf, frames: int) -> dict:
        """What the run did: each stage's busy time and when it produced its first and last
        frame, the real-time factor, each process's CPU time and peak memory, the fit, the
        cache, the physics and the outputs."""
        from physrig.usage import usage

        c = self.config
        physics = self.simulate.physics
        wall = time.perf_counter() - self.started
        stages, busy_total = {}, 0.0
        for name, st in pipeline.stats.items():
            # The picture end's own busy time, measured in its process (here its stages only hand over).
            remote = child is not None and name in child.busy
            busy = float(child.busy[name] if remote else st.busy)
            busy_total += busy
            first, last = child.times.get(name, (None, None)) if remote else (st.first, st.last)
            stages[name] = {"ms_per_frame": 1000 * busy / max(frames, 1), "busy_s": busy, "frames": st.items,
                            # when its first and last frames came out, seconds from the command's start
                            "first_s": None if first is None else first - self.started,
                            "last_s": None if last is None else last - self.started}
        present = perf.present
        residual = perf.residual
        return {
            "physrig": __version__,
            "video": str(self.video),
            "frames": frames,
            "fps": self.fps,
            "duration_s": frames / self.fps,
            "wall_s": wall,
            "pipeline_s": pipeline.wall,
            "realtime_factor": frames / self.fps / wall,
            "frames_per_second": frames / wall,
            "cores": os.cpu_count(),
            "stages": stages,
            "overlap": busy_total / max(pipeline.wall, 1e-9),
            "sequential": self.sequential,
            "processes": {"main": usage(), "render": child.usage if child is not None else None},
            "setup": self.timings,
            "cache": self.cache.status,
            "fit": {
                "focal_px": float(self.solver.focal) if self.solver.focal is not None else None,
                "residual_px_median": float(np.nanmedian(residual)) if present.any() else None,
                "residual_px_max": float(np.nanmax(residual)) if present.any() else None,
                "calibration_frames": [int(k) for k in self.solver.calibration_frames],
                "network_prior": float(self.solver.options.learned),  # ν of the learned prior (0: off)
            },
            "no_face_frames": _ranges([int(k) for k in np.flatnonzero(~present)]),
            "physics": {"on": c.physics, "repaired_tetrahedra": physics.repaired,
                        "file": None if c.physics_file is None else str(c.physics_file),
                        "beta": str(c.beta) if isinstance(c.beta, Path) else c.beta,
                        **physics.summary(), "density": c.density,
                        "thickness": physics.thickness, "triangles_left_out": physics.left_out},
            "character": c.character or "default",
            "outputs": {k: str(v) for k, v in (("video", c.output), ("csv", c.csv), ("glb", c.glb),
                                               ("pc2", c.pc2)) if v is not None},
        }


def run_animate(config: AnimateConfig, progress=None, sequential: bool = False, started: float | None = None) -> dict:
    """Run ``physrig animate`` (:class:`AnimateRun`); returns the report (also written as JSON)."""
    return AnimateRun(config, sequential, started).run(progress)
