"""``physrig solve``: a track file to a performance file (head pose and the 52 weights per
frame, :func:`rig.solve_track`), and optionally its Live Link Face CSV."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class SolveConfig:
    """Options of ``physrig solve``.

    Attributes
    ----------
    track : Path
        The track file (``physrig track``).
    output : Path
        The performance file (.npz) to write.
    rig : Path or None
        A rig with a landmark embedding; None: the default head (embedded, cached).
    csv : Path or None
        Also the weights as Live Link Face CSV.
    csv_fps : float or None
        The CSV's frame rate (resampled to it); None: the track's own frames.
    focal : float or None
        Focal length, pixels; None estimates it.
    neutral : (float, float) or None
        Seconds of neutral face for the actor calibration; None: the least expressive second's worth of frames.
    calibrate : bool
        Calibrate the performer against the rig.
    network_prior : float
        The fit's pull towards the blendshape network's scores (:class:`rig.FitOptions`'
        ``learned``); None its default, 0 fits the landmarks alone.
    """

    track: Path
    output: Path = Path("out/performance.npz")
    rig: Path | None = None
    csv: Path | None = None
    csv_fps: float | None = 60.0
    focal: float | None = None
    neutral: tuple[float, float] | None = None
    calibrate: bool = True
    network_prior: float | None = None


def run_solve(config: SolveConfig):
    """Solve the track and write the outputs; returns the :class:`rig.Performance`."""
    from export import EXPORTERS, Take, write_exports
    from physrig.io import check_writable
    from pipeline._embed import default_embedded_rig
    from rig import fit_options, load_rig, save_performance, solve_track
    from tracking import load_track

    check_writable(config.output, "performance file")
    if config.csv is not None:
        check_writable(config.csv, EXPORTERS[".csv"].what)
    track = load_track(config.track)
    rig = load_rig(config.rig) if config.rig is not None else default_embedded_rig()
    perf = solve_track(track, rig, focal=config.focal, neutral=config.neutral, calibrate_actor=config.calibrate,
                       options=fit_options(config.network_prior))
    save_performance(config.output, perf)
    if len(track) > 1:
        fps = (len(track) - 1) / max(float(track.timestamps[-1] - track.timestamps[0]), 1e-9)
    else:
        fps = 30.0
    write_exports(Take(perf, fps, csv_fps=config.csv_fps), {".csv": config.csv})
    return perf
