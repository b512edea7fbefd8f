"""The ``physrig`` command line: flags become a typed config, the library does the work."""

from __future__ import annotations

import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from physrig import PhysrigError, UsageError, __version__

#: When this command started (its imports included): ``animate``'s real-time factor counts from here.
_STARTED = time.perf_counter()


def _cmd_track(args) -> int:
    from pipeline._track import TrackConfig, run_track

    config = TrackConfig(video=args.video, output=args.output, overlay=args.overlay, allow_empty=args.allow_empty,
                         face_index=args.face, smoothing=not args.no_smoothing, min_cutoff=args.min_cutoff,
                         filter_beta=args.filter_beta)
    track = run_track(config)
    present = int(track.present.sum())
    print(f"wrote {config.output}: {len(track)} frames, face in {present} ({100 * present / max(len(track), 1):.1f}%)")
    return 0


def _cmd_solve(args) -> int:
    from pipeline._solve import SolveConfig, run_solve

    config = SolveConfig(track=args.track, output=args.output, rig=args.rig, csv=args.csv, csv_fps=args.csv_fps,
                         focal=args.focal, neutral=args.neutral, calibrate=not args.no_calibration,
                         network_prior=args.network_prior)
    perf = run_solve(config)
    n = int(perf.present.sum())
    print(f"wrote {config.output}: {n} of {len(perf.present)} frames fitted, focal {perf.K[0, 0]:.0f} px, "
          f"median residual {float(np.nanmedian(perf.residual)):.2f} px")
    return 0


def _cmd_synth(args) -> int:
    from pipeline._synth import SynthConfig, run_synth

    config = SynthConfig(output=args.output, rig=args.rig, seconds=args.seconds, fps=args.fps, width=args.size[0],
                         height=args.size[1], seed=args.seed, yaw_deg=args.yaw, pitch_deg=args.pitch,
                         noise=args.noise, neutral_seconds=args.neutral_seconds)
    out = run_synth(config)
    print(f"wrote {out / 'video.mp4'} and {out / 'truth.npz'}")
    return 0


def _cmd_embed(args) -> int:
    from pipeline._embed import EmbedConfig, run_embed

    config = EmbedConfig(output=args.output, rig=args.rig, override=args.override)
    rig, report = run_embed(config)
    embedding = rig.embedding
    model = ""
    if embedding.view_offsets is not None:
        model = (f"; the tracker's sliding measured from {embedding.view_offsets.shape[0] * embedding.view_offsets.shape[1]}"
                 f" directions and its motion for {len(rig.names)} shapes")
    print(f"wrote {config.output}: {int(embedding.mask.sum())} of {len(embedding.mask)} landmarks embedded from "
          f"{report.views} views (median spread between views {1000 * float(np.nanmedian(report.spread)):.2f} mm){model}")
    return 0


def _cmd_clone(args) -> int:
    from pipeline._clone import CloneConfig, run_clone

    config = CloneConfig(
        target=args.target, output=args.output, rig=args.rig, correspondences=args.correspondences,
        preview=args.preview, method=args.method, frames=args.frames, kernel=args.kernel, scale=args.scale,
        up=args.up, forward=args.forward, max_distance=args.max_distance, fade=args.fade,
        open_mouth=not args.keep_fused_mouth,
    )
    result, pairs = run_clone(config, say=lambda line: print(f"physrig clone: {line}", flush=True))
    rig, uncovered = result.rig, result.uncovered
    steps = ", ".join(f"{k} {v:.2f}" for k, v in result.seconds.items())
    print(f"wrote {config.output}: {len(rig.names)} shapes on {rig.n_vertices} vertices by {config.method} from "
          f"{pairs} correspondences; landmarks {1000 * result.warp_residual:.1f} mm from the surface (RMS); "
          f"seconds: {steps}")
    if len(result.curtain):
        print(f"cut open a fused mouth: {len(result.curtain)} triangles from lip to lip removed "
              "(--keep-fused-mouth keeps them)")
    if result.plan is not None and len(rig.part_names) > 1:
        print("parts: " + ", ".join(f"{name} ({role})" for name, role in zip(rig.part_names, result.plan.role)))
    if len(uncovered):
        shown = ", ".join(map(str, uncovered[:12])) + (" ..." if len(uncovered) > 12 else "")
        print(f"physrig clone: warning: {len(uncovered)} target vertices are farther than {config.max_distance} m from "
              f"the source; their motion fades out over {config.fade} m from their moving neighbours: {shown}",
              file=sys.stderr)
    if config.preview is not None:
        print(f"wrote {config.preview}")
    return 0


def _cmd_animate(args) -> int:
    from pipeline._animate import AnimateConfig, run_animate
    from pipeline._progress import StageProgress

    config = AnimateConfig(video=args.video, output=args.output, csv=args.csv, glb=args.glb, pc2=args.pc2,
                           report=args.report, **_animate_options(args))
    report = run_animate(config, StageProgress(), sequential=args.sequential, started=_STARTED)
    slowest = max(report["stages"].items(), key=lambda kv: kv[1]["ms_per_frame"])
    print(f"wrote {config.output} ({report['frames']} frames, {report['duration_s']:.2f} s) in {report['wall_s']:.1f} s: "
          f"real-time factor {report['realtime_factor']:.2f}, slowest stage {slowest[0]} "
          f"{slowest[1]['ms_per_frame']:.1f} ms/frame; report {config.report_path}")
    for key in ("csv", "glb", "pc2"):
        if key in report["outputs"]:
            print(f"wrote {report['outputs'][key]}")
    if report["no_face_frames"]:
        n = sum(b - a + 1 for a, b in report["no_face_frames"])
        print(f"physrig animate: warning: no face in {n} of {report['frames']} frames (see the report)", file=sys.stderr)
    return 0


def _animate_options(args) -> dict:
    """``physrig animate``'s shared options from the parsed flags, as AnimateConfig's fields."""
    return dict(character=args.character, beta=args.beta, stiffness=args.stiffness, damping=args.damping,
                frequency=args.frequency, damping_ratio=args.damping_ratio, density=args.density,
                thickness=args.thickness, physics=not args.no_physics, layout=args.layout, csv_fps=args.csv_fps,
                start=args.start, end=args.end, focal=args.focal, neutral=args.neutral,
                calibrate=not args.no_calibration, network_prior=args.network_prior, cache=not args.no_cache,
                samples=args.samples,
                physics_file=args.physics_file)


def _cmd_batch(args) -> int:
    from pipeline._animate import AnimateConfig
    from pipeline._batch import BatchConfig, collect_takes
    from pipeline._batch_pool import BatchProgress, run_batch

    options = _animate_options(args)
    AnimateConfig(video=Path("."), **options)  # the options' ranges, checked before any take starts
    config = BatchConfig(tuple(args.inputs), args.output, options, args.workers, args.ray)
    progress = BatchProgress(len(collect_takes(config.inputs, options)))
    try:
        rows = run_batch(config, progress)
    finally:
        progress.stop()
    for row in rows:
        detail = row["error"] if row["status"] == "failed" else (
            f"{row['frames']} frames, real-time factor {row['realtime_factor']}" if row["frames"] != "" else "")
        print(f"{row['take']}: {row['status']}" + (f" ({detail})" if detail else ""))
    failed = sum(r["status"] == "failed" for r in rows)
    print(f"wrote {config.output}/summary.csv, summary.json and index.html: {len(rows)} takes, {failed} failed")
    return 1 if failed else 0


def _cmd_jiggle(args) -> int:
    from pipeline._jiggle import JiggleConfig, run_jiggle

    config = JiggleConfig(
        output=args.output, mesh=args.mesh, density=args.density, stiffness=args.stiffness, damping=args.damping,
        layers=args.layers, thickness=args.thickness, boundary=args.boundary, seconds=args.seconds, fps=args.fps,
        width=args.size[0], height=args.size[1], amplitude=args.amplitude, frequency=args.frequency,
        substeps=args.substeps, iterations=args.iterations, show_nodes=args.show_nodes, springs=args.springs,
        physics_file=args.physics_file,
    )
    frames, inverted = run_jiggle(config)
    print(f"wrote {config.output} ({frames} frames, {frames / config.fps:.2f} s; "
          f"{inverted} tetrahedra inside out over them)")
    return 0


def _cmd_studio(args) -> int:
    from pipeline._studio import StudioConfig
    from pipeline._studio_app import serve

    config = StudioConfig(character=args.character, video=args.video, physics=args.physics, save_dir=args.save_dir,
                          port=args.port, open_browser=not args.no_browser)

    def ready(url: str) -> None:
        print(f"physrig studio: open {url} (Ctrl-C stops it)", flush=True)
        if config.open_browser and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            import webbrowser

            webbrowser.open(url)

    try:
        serve(config, ready)
    except KeyboardInterrupt:  # Ctrl-C is how the app is stopped; what the page saved stays
        print("physrig studio: stopped", file=sys.stderr)
    return 0


def _cmd_assets(args) -> int:
    from pipeline._assets import ensure_assets

    ensure_assets(force=args.force, wheelhouse=args.wheels, report=print)
    return 0


def _cmd_info(args) -> int:
    from importlib import metadata

    from pipeline._assets import cache_home, status
    from render import choose_platform

    print(f"physrig {__version__} (Python {platform.python_version()}, {platform.machine()})")
    for dist in ("numpy", "scipy", "onnxruntime", "opencv-contrib-python-headless", "av", "pyrender-maintained", "PyOpenGL", "rich"):
        try:
            print(f"  {dist:32s} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            print(f"  {dist:32s} not installed")
    try:
        gl = choose_platform()
    except PhysrigError as exc:
        gl = f"unavailable ({exc})"
    print(f"OpenGL platform: {gl}")
    home = cache_home()
    problem = " (a file, not a folder: point PHYSRIG_HOME at a folder)" if home.exists() and not home.is_dir() else ""
    print(f"cache directory: {home}{problem}")
    for st in status():
        print(f"  asset {st.name:16s} {'ok' if st.ok else 'MISSING'}: {st.detail}")
    return 0


def _cmd_preview(args) -> int:
    from pipeline._preview import PreviewConfig, run_preview

    steps = tuple(s.strip() for s in args.expressions.split(",") if s.strip())
    if not steps:
        raise UsageError("--expressions names no expression; give names such as jawOpen,mouthSmileLeft")
    config = PreviewConfig(
        output=args.output, rig=args.rig, expressions=steps, width=args.size[0], height=args.size[1],
        fps=args.fps, seconds_per_expression=args.seconds, head_turn_deg=args.head_turn, samples=args.samples,
    )
    frames = run_preview(config)
    print(f"wrote {config.output} ({frames} frames, {frames / config.fps:.2f} s)")
    return 0


_COMMANDS = {"assets": _cmd_assets, "info": _cmd_info, "preview": _cmd_preview, "track": _cmd_track, "embed": _cmd_embed,
             "solve": _cmd_solve, "synth": _cmd_synth,
             "clone": _cmd_clone, "animate": _cmd_animate, "batch": _cmd_batch, "jiggle": _cmd_jiggle,
             "studio": _cmd_studio}


def _files(args) -> tuple[dict, dict, tuple[str, ...]]:
    """A command's input files and output files, each by the flag that names it, and the
    inputs that may be folders (of images)."""
    from pipeline._character import CHARACTERS

    a, cmd = args, args.command
    character = getattr(a, "character", None)  # a file, unless a built-in character's name
    character = Path(character) if character is not None and character not in CHARACTERS else None
    if cmd == "track":
        return {"VIDEO": a.video}, {"-o": a.output, "--overlay": a.overlay}, ("VIDEO",)
    if cmd == "solve":
        return {"TRACK": a.track, "--rig": a.rig}, {"-o": a.output, "--csv": a.csv}, ()
    if cmd == "synth":
        return {"--rig": a.rig}, {"-o (its video.mp4)": a.output / "video.mp4",
                                  "-o (its truth.npz)": a.output / "truth.npz"}, ()
    if cmd == "embed":
        return {"--rig": a.rig, "--override": a.override}, {"-o": a.output}, ()
    if cmd == "clone":
        return ({"--target": a.target, "--rig": a.rig, "--correspondences": a.correspondences},
                {"-o": a.output, "--preview": a.preview}, ())
    if cmd == "animate":
        report = a.report if a.report is not None else a.output.with_suffix(".report.json")
        return ({"VIDEO": a.video, "--character": character, "--beta": a.beta if isinstance(a.beta, Path) else None,
                 "--physics": a.physics_file},
                {"-o": a.output, "--csv": a.csv, "--glb": a.glb, "--pc2": a.pc2, "--report": report}, ("VIDEO",))
    if cmd == "preview":
        return {"--rig": a.rig}, {"-o": a.output}, ()
    if cmd == "studio":
        # (--physics is read and saved to from the page: never taken back when the app stops)
        return {"--character": character, "--video": a.video, "--physics": a.physics}, {}, ()
    if cmd == "jiggle":
        return {"MESH": a.mesh, "--boundary": a.boundary, "--physics": a.physics_file}, {"-o": a.output}, ()
    return {}, {}, ()


def _check_files(args) -> None:
    """Inputs that exist must be regular files (a FIFO or a device would block or never
    end); no output may be an input or another output. Before any work."""
    from physrig.files import check_input
    from physrig.io import check_distinct

    inputs, outputs, folders = _files(args)
    for flag, path in inputs.items():
        if path is not None and os.path.lexists(path):
            check_input(path, flag if flag.isupper() else f"{flag} file", folder=flag in folders)
    check_distinct(inputs, outputs)


def _os_message(exc: OSError) -> str:
    """An I/O error at the command's boundary as one line: what happened, where, what to do."""
    import errno

    from physrig.io import partial_target

    where = ""
    if exc.filename:
        name = Path(str(exc.filename))
        where = f" ({name.parent / partial_target(name.name)})"
    if exc.errno == errno.ENOSPC:
        return f"no space left on the device{where}; free some space or choose an output folder on another disk"
    if exc.errno == errno.EROFS:
        return f"the file system is read-only{where}; choose an output folder you can write"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"permission denied{where}; choose a path you can write, or change its permissions"
    return f"{exc.strerror or exc}{where}"


def _one_line(text: str) -> str:
    """An error message as the user should see it: one line, our temporary names replaced
    by the files they stand for."""
    import re

    from physrig.io import partial_target

    text = re.sub(r"[^\s'\"]*\.\d+(?:@[\w.-]*)?(?:\.[a-z]+)?\.partial",
                  lambda m: str(Path(m.group(0)).parent / partial_target(Path(m.group(0)).name)), text)
    return " ".join(text.split())


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: the work stops, partial outputs are removed."""


def _terminate(signum, frame):
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``physrig`` command; returns the exit status."""
    import signal
    import threading

    from physrig import io
    from pipeline._parser import build_parser

    args = build_parser().parse_args(argv)
    io.guard = io.OutputGuard()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    code, kind, message = 1, "error", None
    with warnings.catch_warnings():  # library warnings (a body with no boundary, ...) as one line each
        warnings.showwarning = lambda message, category, *rest: print(
            f"physrig {args.command}: warning: {_one_line(str(message))}", file=sys.stderr)
        try:
            if args.command != "info":
                from physrig.paths import check_home

                check_home()
            _check_files(args)
            code = _COMMANDS[args.command](args)
        except PhysrigError as exc:
            message = str(exc)
        except Terminated:
            code, kind, message = 143, "terminated", "no partial output was kept"
        except KeyboardInterrupt:
            code, kind, message = 130, "interrupted", "no partial output was kept"
        except MemoryError:
            message = "not enough memory for this input; give a smaller one (fewer triangles, frames or pixels)"
        except OSError as exc:
            message = _os_message(exc)
        except Exception as exc:  # a bug of ours: said in one line; PHYSRIG_DEBUG=1 shows where
            if os.environ.get("PHYSRIG_DEBUG"):
                raise
            message = (f"internal error ({type(exc).__name__}: {exc}); please report it with the command line "
                       "(PHYSRIG_DEBUG=1 shows the traceback)")
        finally:
            if code != 0:
                io.guard.rollback()
        if message is not None:
            print(f"physrig {args.command}: {kind}{':' if kind == 'error' else ';'} {_one_line(message)}", file=sys.stderr)
    return code


def entry() -> None:
    """The ``physrig`` executable (and ``python -m pipeline``): :func:`main`, then exit at once.

    When main returns, every output is written and closed and every thread of ours has
    ended; what remains is the interpreter's teardown of the native libraries (onnxruntime,
    OpenCV, FFmpeg, OpenBLAS: a noticeable part of a short command), which has nothing left
    to write. It is skipped, after flushing what was printed. (An exception
    out of main, ``--help`` included, exits the ordinary way.)
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


if __name__ == "__main__":
    entry()
