"""``physrig animate``: video in, a physically enriched animated face out.

Stages (``pipeline._stages``): decode → track → solve → simulate (spring mesh and the
seed's energy) → render (and the side-by-side composite) → encode (MP4, PC2). Decode and
track each have a thread, solve and simulate share one; render and encode run in a
process of their own (``pipeline._present``), out of this one's GIL.
The fit always uses the default human head (the performer is human); its 52 weights
drive the character, cloned from the head when it has no ARKit shapes of its own.

Stage results are cached by content hash under ``$PHYSRIG_HOME/animate``: the track (video
bytes, interval, tracker settings, models), the solve (track, rig, solve settings) and the
clone (character file, clone settings). A second run with another β or stiffness tracks
nothing again. A cache entry is written only when its run succeeds, under a temporary
name renamed into place, so an interrupted run leaves nothing a later run would trust.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, NoFaceError, PhysrigError, RigFormatError, TetrahedralizationError, __version__

#: OpenCV camera axes (x right, y down, z forward) to OpenGL's (y up, looking down -z).
CV_TO_GL = np.diag([1.0, -1.0, -1.0])
LAYOUTS = ("side-by-side", "render")
CHARACTERS = ("default", "canonical-face")
#: The composite is at most this tall (a 4K input is shown scaled down).
MAX_HEIGHT = 720


@dataclass(frozen=True)
class AnimateConfig:
    """Options of ``physrig animate`` (see its ``--help``)."""

    video: Path
    output: Path = Path("out/animate.mp4")
    character: str | None = None
    beta: float | str = 1.0
    stiffness: float = 10.0
    damping: float = 0.02
    density: float = 1050.0
    thickness: float | None = None
    physics: bool = True
    layout: str = "side-by-side"
    csv: Path | None = None
    glb: Path | None = None
    pc2: Path | None = None
    report: Path | None = None
    start: float | None = None
    end: float | None = None
    focal: float | None = None
    neutral: tuple[float, float] | None = None
    calibrate: bool = True
    cache: bool = True
    samples: int = 0

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, found {self.layout!r}")
        for name in ("stiffness", "density") + (("thickness",) if self.thickness is not None else ()):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, found {getattr(self, name)}")
        if not self.damping >= 0:
            raise ValueError(f"damping must be zero or positive, found {self.damping}")
        if self.start is not None and self.end is not None and not self.end > self.start:
            raise ValueError(f"--end ({self.end}) must be after --start ({self.start})")

    @property
    def report_path(self) -> Path:
        return self.report if self.report is not None else self.output.with_suffix(".report.json")


# --------------------------------------------------------------------------- caching


def _hash_file(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_dir():  # an image folder: names and contents
        for p in sorted(path.iterdir()):
            h.update(p.name.encode())
            if p.is_file():
                h.update(_hash_file(p).encode())
        return h.hexdigest()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:24]


class _Cache:
    """Entries ``<kind>-<key>.npz`` under ``directory``; absent when disabled."""

    def __init__(self, directory: Path | None):
        self.directory = directory
        self.status: dict[str, str] = {}

    def load(self, kind: str, key: str):
        if self.directory is None:
            self.status[kind] = "off"
            return None
        path = self.directory / f"{kind}-{key}.npz"
        if not path.is_file():
            self.status[kind] = "miss"
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError) as exc:  # damaged: ignore it (it is rebuilt)
            self.status[kind] = f"damaged ({type(exc).__name__}), rebuilt"
            return None
        self.status[kind] = "hit"
        return data

    def landmarks(self, key: str):
        """A cached track's landmarks, read a frame at a time (constant memory): an open file
        and the frame count, or None."""
        if self.directory is None:
            return None
        path = self.directory / f"track-{key}.f32"
        meta = self.load("track", key)
        if meta is None or not path.is_file():
            self.status["track"] = "miss"
            return None
        if "frames" not in meta or "landmarks" not in meta:
            self.status["track"] = "damaged (format), rebuilt"
            return None
        frames, L = int(meta["frames"]), int(meta["landmarks"])
        if path.stat().st_size != frames * L * 2 * 4:
            self.status["track"] = "damaged (size), rebuilt"
            return None
        return open(path, "rb"), frames, L

    def landmark_writer(self, key: str):
        """A temporary raw file for a track's landmarks, renamed into place by :meth:`commit_landmarks`."""
        if self.directory is None:
            return None
        self.directory.mkdir(parents=True, exist_ok=True)
        return open(self.directory / f".track-{key}.f32.{os.getpid()}.partial", "wb")

    def commit_landmarks(self, key: str, fh, frames: int, L: int) -> None:
        fh.close()
        os.replace(fh.name, self.directory / f"track-{key}.f32")
        self.save("track", key, frames=np.int64(frames), landmarks=np.int64(L))

    def save(self, kind: str, key: str, **arrays) -> None:
        if self.directory is None:
            return
        from physrig.io import atomic_output

        self.directory.mkdir(parents=True, exist_ok=True)
        with atomic_output(self.directory / f"{kind}-{key}.npz", "cache entry") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


# --------------------------------------------------------------------------- the character


def load_character(spec: str | None, source, cache: _Cache, options=None):
    """The rig the performance drives: the default head, the canonical face, a rig with
    the 52 shapes, or any mesh (cloned from the head, cached)."""
    from pipeline._clone import auto_correspondences, check_target, load_target
    from rig import CloneOptions, Rig, clone_rig

    if spec is None or spec == "default":
        return source
    if spec == "canonical-face":
        from physrig.paths import face_model_dir
        from tracking import canonical_face

        V, F = canonical_face(face_model_dir())
        target, digest = Rig(V * 0.01, np.zeros((0, len(V), 3)), [], F), "canonical-face"
    else:
        path = Path(spec)
        if not path.exists():
            raise InputNotFoundError(f"character not found: {path} (give a mesh or rig file, or one of: "
                                     f"{', '.join(CHARACTERS)})")
        target = load_target(path)
        check_target(target, path)
        if set(source.names) <= set(target.names):  # a rig already: reorder its shapes to the head's
            order = [target.names.index(n) for n in source.names]
            return replace(target, deltas=target.deltas[order], names=list(source.names))
        digest = _hash_file(path)
    options = options or CloneOptions()
    key = _key("clone", __version__, digest, asdict(options))
    hit = cache.load("clone", key)
    if hit is not None:
        return replace(target, deltas=hit["deltas"], names=[str(n) for n in hit["names"]])
    src, tgt, _ = auto_correspondences(source, target)
    rig = clone_rig(source, target, src, tgt, options).rig
    cache.save("clone", key, deltas=rig.deltas, names=np.asarray(rig.names))
    return rig


class PhysicsLayer:
    """The spring mesh under the character's skin and the seed's energy, frame by frame.

    Parameters
    ----------
    rig : Rig
        The character.
    beta : float, str or ndarray
        The energy's β (:func:`rig.beta_map`).
    physics : bool
        False: the output is the blendshape animation itself.
    """

    #: Shell thicknesses tried in turn when none is given: a coarse or folded mesh (a face
    #: with fused lips) cannot take the thickest without inverting.
    THICKNESSES = (0.01, 0.005, 0.0025)

    def __init__(self, rig, beta=1.0, stiffness=10.0, damping=0.02, density=1050.0, thickness=None, physics=True):
        from rig import PhysicalRigging

        self.rig = rig
        self.skin = rig.vertices_of_part(rig.skin_part)
        self.energy = PhysicalRigging(rig, beta)
        self.sim = None
        self.thickness = None
        self.left_out = 0
        if physics:
            F = rig.faces[rig.face_part == rig.part_names.index(rig.skin_part)]
            tries = (thickness,) if thickness is not None else self.THICKNESSES
            self.sim, self.thickness, self.left_out = self._build(rig, F, tries, density, stiffness, damping)

    def _build(self, rig, F, tries, density, stiffness, damping):
        """The shell under the skin triangles ``F``, at the first thickness of ``tries`` that
        works. Triangles that fold too sharply to extrude at any thickness (fused lips, the
        seam of a closed eye: at most a tenth of them) are left out, their vertices then
        following the animation. Returns the simulation, its thickness, the count left out."""
        from rig import SecondaryMotion

        left_out, error = 0, None
        for h in tries:
            for _ in range(3):
                skin = np.unique(F)
                remap = np.full(rig.n_vertices, -1, dtype=np.int64)
                remap[skin] = np.arange(len(skin))
                try:
                    sim = SecondaryMotion.for_surface(rig.neutral[skin], remap[F], thickness=h, density=density,
                                                      stiffness=stiffness, damping=damping)
                except TetrahedralizationError as exc:
                    error, bad = exc, getattr(exc, "faces", None)
                    if bad is None or left_out + len(bad) > 0.1 * len(rig.faces):
                        break
                    F = np.delete(F, bad, axis=0)
                    left_out += len(bad)
                    continue
                self.skin = skin
                return sim, h, left_out
        raise TetrahedralizationError(f"{error}; or run without physics (--no-physics)")

    def reset(self) -> None:
        if self.sim is not None:
            self.sim.state = None

    def step(self, weights: np.ndarray, world_pose: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The output surface (n, 3, rig space) and the simulated one, for one frame's weights
        and head pose (4, 4, rig to an inertial world, metres)."""
        animated = self.rig.evaluate(weights)
        if self.sim is None:
            return animated, animated
        simulated = animated.copy()
        simulated[self.skin] = self.sim.advance(animated[self.skin], world_pose, dt)
        M, _ = self.energy.combine(simulated)
        return M, simulated


# --------------------------------------------------------------------------- the run


@dataclass
class _Frame:
    index: int
    time: float
    rgb: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    weights: np.ndarray | None = None
    pose: np.ndarray | None = None  # camera from rig (OpenCV)
    residual: float = math.nan
    surface: np.ndarray | None = None
    image: np.ndarray | None = None
    shot: object = None  # the picture end's view of the frame (pipeline._present.Shot)


def _ranges(indices: list[int]) -> list[list[int]]:
    out: list[list[int]] = []
    for i in indices:
        if out and out[-1][1] == i - 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


def _has_audio(path: Path) -> bool:
    import av

    if path.is_dir():
        return False
    with av.open(str(path)) as container:
        return bool(container.streams.audio)


def _mux_audio(video: Path, source: Path, output: Path, start: float, end: float | None) -> None:
    """``video``'s picture with ``source``'s audio from ``start`` to ``end`` seconds, into ``output``."""
    import av

    from physrig.io import atomic_output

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


@contextlib.contextmanager
def _stage(name: str):
    """Errors raised in the block name the stage (work done before the pipeline starts)."""
    from pipeline._stages import StageError, named_error

    try:
        yield
    except PhysrigError as exc:
        raise named_error(StageError(name, exc)) from None


def run_animate(config: AnimateConfig, progress=None, sequential: bool = False, started: float | None = None) -> dict:
    """Run the whole command; returns the report (also written as JSON).

    ``sequential``: every stage in one thread, one frame at a time through all of them
    (the baseline of benchmarks/animate.py; the output is the same). ``started``: the
    ``time.perf_counter()`` the wall time and the real-time factor count from (the
    command's start, its imports included); default: this call."""
    import cv2

    from physrig.io import check_writable
    from physrig.paths import cache_home, face_models_fingerprint
    from physrig.usage import usage as process_usage
    from pipeline._assets import default_rig_path
    from export import Take, write_exports, write_report
    from pipeline._embed import default_embedded_rig
    from pipeline._stages import Pipeline, Stage, StageError, named_error
    from pipeline._present import Presenter, PresenterProcess, PresentSpec, Shot
    from render import RenderOptions, even_size
    from rig import OnlineSolver, Performance, primitive_vertices
    from threadpoolctl import threadpool_limits
    from pipeline._embed import EMBEDDING_RECIPE
    from tracking import FaceTracker, FaceTrackerOptions, VideoSource
    from tracking import TRACKER_REVISION

    t_start = time.perf_counter() if started is None else started
    video = Path(config.video)
    if not video.exists():
        raise InputNotFoundError(f"video not found: {video}")
    for path, what in ((config.output, "video output"), (config.csv, "CSV file"), (config.glb, "GLB file"),
                       (config.pc2, "point cache"), (config.report_path, "report")):
        if path is not None:
            check_writable(path, what)
    cache = _Cache(cache_home() / "animate" if config.cache else None)
    timings: dict[str, float] = {}

    # The picture end's process starts first: its imports (most of a second) come up while
    # the video is probed, the character loaded and the tracker started; it gets its spec below.
    child = None if sequential else PresenterProcess()
    try:  # until the pipeline owns the child (its encode stage closes it), a failure here aborts it
        clock = time.perf_counter()
        with _stage("decode"):
            with VideoSource(video) as probe:
                frames_hint = probe.frame_count_hint
                fps = float(probe.fps)
                first = next(iter(probe))  # the upright size (a phone video's rotation applied)
                height, width = first.rgb.shape[:2]
            audio = _has_audio(video)
        source = default_embedded_rig()
        with _stage("character"):
            character = load_character(config.character, source, cache)

        # Output geometry: the input (scaled to at most MAX_HEIGHT) beside a 4:3 render of the same height.
        out_h = min(height, MAX_HEIGHT)
        scale = out_h / height
        left_w = int(round(width * scale))
        render_w, render_h = even_size(int(round(out_h * 4 / 3)), out_h)
        out_w = render_w + (left_w if config.layout == "side-by-side" else 0)
        video_target = config.output.with_name(f".{config.output.name}.video.mp4") if audio else config.output
        start_t = config.start or 0.0
        spec = PresentSpec(character.neutral, character.faces, character.face_part, list(character.part_names),
                           RenderOptions(render_w, render_h, samples=config.samples, shading="fast"), config.layout, (out_w, out_h), fps,
                           video_target, config.pc2, primitive_vertices(character), start_t)
        if child is not None:
            child.start(spec)
        with _stage("simulate"):
            physics = PhysicsLayer(character, config.beta, config.stiffness, config.damping, config.density,
                                   config.thickness, config.physics)
        timings["setup_s"] = time.perf_counter() - clock

        # The track and the solve, from the cache when this video was seen with these settings.
        models = face_models_fingerprint()
        # One thread, not spinning, for the models and the encoder: the stages run side by side
        # and fill the cores themselves; one thread apiece costs the least CPU time per frame.
        tracker_options = FaceTrackerOptions(threads=1, spin=False)
        track_key = _key("track", __version__, TRACKER_REVISION, _hash_file(video), config.start, config.end,
                         repr(replace(tracker_options, model_dir=None)), models)
        solve_key = _key("solve", track_key, _hash_file(default_rig_path()), EMBEDDING_RECIPE, config.focal,
                         config.neutral, config.calibrate)
        cached_track = cache.landmarks(track_key)
        cached_solve = cache.load("solve", solve_key) if cached_track is not None else None
        if cached_track is None:
            cache.status.setdefault("solve", "miss")
        solver = OnlineSolver(source, (width, height), config.focal, config.neutral, config.calibrate)
    except BaseException:
        if child is not None:
            child.close(keep=False)
        raise

    L_count = len(source.embedding.triangle)
    track_out = {"fh": None, "frames": 0}
    perf_rows: dict[int, tuple] = {}
    held: dict[int, _Frame] = {}
    end_t = config.end

    def decode(_):
        with VideoSource(video) as src:
            for frame in src:
                if frame.time < start_t - 1e-9:
                    continue
                if end_t is not None and frame.time >= end_t - 1e-9:
                    break
                yield _Frame(frame.index, frame.time - start_t, frame.rgb)

    state = {"tracker": None, "count": 0}

    def track_setup():
        if cached_track is None:
            state["tracker"] = FaceTracker(tracker_options)
            track_out["fh"] = cache.landmark_writer(track_key)

    def track(item: _Frame):
        k = state["count"]
        state["count"] += 1
        if cached_track is not None:
            fh, frames, L_cached = cached_track
            if k >= frames or L_cached != L_count:
                raise RigFormatError("the cached track does not match the video; remove $PHYSRIG_HOME/animate")
            L = np.frombuffer(fh.read(L_count * 8), dtype="<f4").reshape(L_count, 2)
            item.landmarks = None if not np.isfinite(L).all() else L.astype(np.float64)
        else:
            result = state["tracker"].detect_for_video(item.rgb, item.time * 1000.0 + k * 1e-6)
            item.landmarks = result.landmarks
            if track_out["fh"] is not None:
                row = np.full((L_count, 2), np.nan, "<f4") if result.landmarks is None else result.landmarks
                track_out["fh"].write(np.asarray(row, dtype="<f4").tobytes())
                track_out["frames"] += 1
        # What the render needs of the picture: the left panel at its output size (or
        # nothing), so that the frames held during the solve's warm-up stay small.
        if config.layout != "side-by-side":
            item.rgb = None
        elif scale != 1.0:
            item.rgb = cv2.resize(item.rgb, (left_w, out_h), interpolation=cv2.INTER_AREA)
        yield item

    def track_close(ok):
        if state["tracker"] is not None:
            state["tracker"].close()
        if cached_track is not None:
            cached_track[0].close()
        if not ok and track_out["fh"] is not None:  # nothing half-written is kept
            track_out["fh"].close()
            Path(track_out["fh"].name).unlink(missing_ok=True)
            track_out["fh"] = None

    def solve(item: _Frame):
        k = item.index
        if cached_solve is not None:
            j = len(perf_rows)
            present = np.isfinite(cached_solve["residual"][j])
            item.weights = cached_solve["weights"][j] if present else None
            item.pose = cached_solve["pose"][j] if present else None
            item.residual = float(cached_solve["residual"][j])
            perf_rows[k] = (item.time, item.weights, item.pose, item.residual)
            yield item
            return
        held[k] = item
        L = item.landmarks if item.landmarks is not None else np.full((len(source.embedding.triangle), 2), np.nan)
        for index, fit in solver.push(k, item.time, L):
            yield _finish_fit(held.pop(index), fit)

    def _finish_fit(item: _Frame, fit):
        if fit is not None:
            item.weights = fit.weights
            item.pose = np.eye(4)
            item.pose[:3, :3], item.pose[:3, 3] = fit.R, fit.t
            item.residual = float(fit.residual)
        perf_rows[item.index] = (item.time, item.weights, item.pose, item.residual)
        return item

    def solve_flush():
        if cached_solve is None:
            for index, fit in solver.finish():
                yield _finish_fit(held.pop(index), fit)
        if not any(np.isfinite(r[3]) for r in perf_rows.values()):
            raise NoFaceError(f"no face found in the {len(perf_rows)} frames of {video}; check the video "
                              "(a face, lit, facing the camera) and --start/--end")

    sim_state = {"last": None}

    def simulate(item: _Frame):
        if item.weights is None:
            physics.reset()
            item.surface = character.neutral
            sim_state["last"] = None
            yield item
            return
        world = np.eye(4)
        world[:3] = CV_TO_GL @ item.pose[:3]
        dt = 1.0 / fps if sim_state["last"] is None else max(item.time - sim_state["last"], 1e-4)
        sim_state["last"] = item.time
        item.surface, _ = physics.step(item.weights, world, dt)
        yield item

    def shot(item: _Frame) -> Shot:
        rotation = None if item.pose is None else CV_TO_GL @ item.pose[:3, :3]  # the head's turn as the camera sees it
        landmarks = None if item.landmarks is None or item.rgb is None else (item.landmarks * scale).astype(np.float32)
        return Shot(item.index, item.time, item.rgb, landmarks, item.surface.astype(np.float32), rotation,
                    item.weights is not None)

    if sequential:  # the baseline: the picture end in this thread too
        presenter = Presenter(spec)

        def render(item: _Frame):
            item.shot = shot(item)
            item.image = presenter.render(item.shot)
            yield item

        def encode(item: _Frame):
            presenter.encode(item.shot, item.image)
            item.image = item.rgb = item.shot = None
            yield item

        stages_end = [Stage("render", render, setup=presenter.open_render, close=lambda ok: presenter.close_render()),
                      Stage("encode", encode, setup=presenter.open_encode, close=presenter.close_encode)]
    else:  # the picture end in its own process (started during the set-up above)
        def render(item: _Frame):
            child.send(shot(item))
            item.rgb = item.surface = None
            yield item

        def encode(item: _Frame):
            child.acknowledged(item.index)
            yield item

        stages_end = [Stage("render", render), Stage("encode", encode, close=lambda ok: child.close(keep=ok))]

    stages = [Stage("decode", decode), Stage("track", track, setup=track_setup, close=track_close),
              Stage("solve", solve, flush=solve_flush), Stage("simulate", simulate)] + stages_end
    total = None
    if frames_hint:
        span = (end_t if end_t is not None else frames_hint / fps) - start_t
        total = max(1, int(round(span * fps)))
    # The solve holds its warm-up's frames back (seconds of them) while it estimates the
    # focal length and calibrates: a queue that deep lets the tracker run on meanwhile.
    warmup_frames = min(int(math.ceil(fps * solver.until)) + 1, 150)
    # The solve and the simulation share a thread: both hold the GIL most of their time,
    # and two threads of them only added the switching between them.
    pipeline = Pipeline(stages, on_item=(lambda name: progress(name)) if progress else None,
                        depths={"solve": max(6, warmup_frames)}, together=("simulate",))
    if child is not None:
        child.stop = pipeline.stopping  # a stage waiting on the child gives up when the pipeline stops
    if progress is not None:
        progress.start([s.name for s in stages], total)
    try:
        # OpenBLAS's threads spin-wait after every small matrix product (the fit, the
        # energy), taking the cores the renderer and tracker need: one BLAS thread here.
        with threadpool_limits(limits=1, user_api="blas"):
            pipeline.run_sequential() if sequential else pipeline.run()
    except BaseException as exc:
        if child is not None:
            child.close(keep=False)
        if track_out["fh"] is not None:  # the run failed: its track is not kept
            track_out["fh"].close()
            Path(track_out["fh"].name).unlink(missing_ok=True)
        if isinstance(exc, StageError):
            raise named_error(exc) from None
        raise
    finally:
        if progress is not None:
            progress.stop()
    frames = pipeline.stats["encode"].items
    if frames == 0:
        raise InputNotFoundError(f"no frames of {video} between {start_t} s and {end_t} s")

    # Exports and caches: the run succeeded.
    rows = [perf_rows[k] for k in sorted(perf_rows)]
    times = np.array([r[0] for r in rows])
    K = len(source.names)
    weights = np.array([r[1] if r[1] is not None else np.full(K, np.nan) for r in rows])
    poses = np.array([r[2] if r[2] is not None else np.full((4, 4), np.nan) for r in rows])
    residual = np.array([r[3] for r in rows])
    present = np.isfinite(residual)
    if audio:
        try:
            _mux_audio(video_target, video, config.output, start_t, end_t)
        finally:
            video_target.unlink(missing_ok=True)
    if track_out["fh"] is not None:
        cache.commit_landmarks(track_key, track_out["fh"], track_out["frames"], L_count)
    if cached_solve is None:
        cache.save("solve", solve_key, weights=weights, pose=poses, residual=residual)
    K_cam = solver.K if solver.K is not None else None
    perf = Performance(weights, list(source.names), poses, K_cam if K_cam is not None else np.eye(3), residual, times,
                       solver.offsets)
    write_exports(Take(perf, fps, character), {".csv": config.csv, ".glb": config.glb})
    wall = time.perf_counter() - t_start
    duration = frames / fps
    stage_report = {}
    busy_total = 0.0
    for name, st in pipeline.stats.items():
        # The picture end's own busy time, measured in its process (here its stages only hand over).
        remote = child is not None and name in child.busy
        busy = float(child.busy[name] if remote else st.busy)
        busy_total += busy
        first, last = child.times.get(name, (None, None)) if remote else (st.first, st.last)
        stage_report[name] = {"ms_per_frame": 1000 * busy / max(frames, 1), "busy_s": busy, "frames": st.items,
                              # when its first and last frames came out, seconds from the command's start
                              "first_s": None if first is None else first - t_start,
                              "last_s": None if last is None else last - t_start}
    report = {
        "physrig": __version__,
        "video": str(video),
        "frames": frames,
        "fps": fps,
        "duration_s": duration,
        "wall_s": wall,
        "pipeline_s": pipeline.wall,
        "realtime_factor": duration / wall,
        "frames_per_second": frames / wall,
        "cores": os.cpu_count(),
        "stages": stage_report,
        "overlap": busy_total / max(pipeline.wall, 1e-9),
        "sequential": sequential,
        "processes": {"main": process_usage(),
                      "render": child.usage if child is not None else None},
        "setup": timings,
        "cache": cache.status,
        "fit": {
            "focal_px": float(solver.focal) if solver.focal is not None else None,
            "residual_px_median": float(np.nanmedian(residual)) if present.any() else None,
            "residual_px_max": float(np.nanmax(residual)) if present.any() else None,
            "calibration_frames": [int(k) for k in solver.calibration_frames],
        },
        "no_face_frames": _ranges([int(k) for k in np.flatnonzero(~present)]),
        "physics": {"on": config.physics, "repaired_tetrahedra": physics.sim.repaired if physics.sim else 0, "beta": config.beta if not isinstance(config.beta, Path) else str(config.beta),
                    "stiffness": config.stiffness, "damping": config.damping, "density": config.density,
                    "thickness": physics.thickness, "triangles_left_out": physics.left_out},
        "character": config.character or "default",
        "outputs": {k: str(v) for k, v in (("video", config.output), ("csv", config.csv), ("glb", config.glb),
                                           ("pc2", config.pc2)) if v is not None},
    }
    write_report(config.report_path, report)
    return report


def clear_cache() -> int:
    """Remove the animate cache; returns the number of entries removed."""
    from physrig.paths import cache_home

    directory = cache_home() / "animate"
    n = len(list(directory.glob("*.npz"))) if directory.is_dir() else 0
    shutil.rmtree(directory, ignore_errors=True)
    return n
