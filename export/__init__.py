"""Export: the files other tools read — Live Link Face CSV, the animated GLB, the PC2 point
cache and the run's JSON report.

Each format is a module with a function of documented arrays (``write_live_link_csv``,
``write_animated_glb``, ``write_pc2``, ``write_report``); :data:`EXPORTERS` registers each
by its suffix, as a writer of a :class:`Take` (one performance on one character), which is
what ``physrig animate`` and ``physrig solve`` hand over. A new exporter is a module here
and one :class:`Exporter` in the registry.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from export._glb import quaternion_xyzw, write_animated_glb
from export._livelink import ANGLE_COLUMNS, LIVE_LINK_FPS, eye_angles, head_angles, timecode, write_live_link_csv
from export._pc2 import GLTF_TO_BLENDER, Pc2Writer, read_pc2, rig_to_blender, write_pc2
from export._report import write_report
from physrig import UsageError


@dataclass(frozen=True)
class Take:
    """One performance on one character: what the exporters write.

    Attributes
    ----------
    performance : rig.Performance
        Weights (T, K) and head pose (T, 4, 4, camera from rig, OpenCV axes) per frame,
        NaN where a frame has no face; timestamps (T,) in seconds from the clip's start.
    fps : float
        The video's frame rate.
    character : rig.Rig or None
        The animated character (its K shapes named as the performance's); the GLB's and
        the PC2's mesh.
    surfaces : ndarray, float, (T, n, 3) or None
        The character's output surface per frame (rig space, metres): the PC2's points.
    report : dict or None
        The run's report.
    csv_fps : float or None
        The Live Link CSV's frame rate (resampled to it); None: the video's own frames.
    """

    performance: object
    fps: float
    character: object = None
    surfaces: np.ndarray | None = None
    report: dict | None = None
    csv_fps: float | None = LIVE_LINK_FPS

    @property
    def weights(self) -> np.ndarray:
        """(T, K): rows of NaN where the frame has no face."""
        perf = self.performance
        return np.where(perf.present[:, None], perf.weights, np.nan)


def _needs(take: Take, field: str, what: str):
    value = getattr(take, field)
    if value is None:
        raise UsageError(f"a {what} needs the take's {field}, which this command does not produce")
    return value


@dataclass(frozen=True)
class Exporter:
    """A format: its ``suffix``, what it is (for messages) and ``write(path, take)``."""

    suffix: str
    what: str
    write: Callable[[Path, Take], None]


def _csv(path: Path, take: Take) -> None:
    perf = take.performance
    write_live_link_csv(path, perf.timestamps, take.weights, perf.names, perf.pose, take.fps, perf.gaze, take.csv_fps)


def _glb(path: Path, take: Take) -> None:
    perf = take.performance
    write_animated_glb(path, _needs(take, "character", "GLB"), perf.timestamps, take.weights, perf.pose, take.fps)


def _pc2(path: Path, take: Take) -> None:
    from rig import primitive_vertices

    order = primitive_vertices(_needs(take, "character", "point cache"))
    write_pc2(path, _needs(take, "surfaces", "point cache"), order)


def _json(path: Path, take: Take) -> None:
    write_report(path, _needs(take, "report", "report"))


#: The exporters by suffix.
EXPORTERS: dict[str, Exporter] = {e.suffix: e for e in (
    Exporter(".csv", "CSV file", _csv),
    Exporter(".glb", "GLB file", _glb),
    Exporter(".pc2", "point cache", _pc2),
    Exporter(".json", "report", _json),
)}


def write_exports(take: Take, paths: dict[str, Path | None]) -> list[Path]:
    """Write ``take`` to each path of ``paths`` (suffix of the format -> path, or None for
    none): the format is the key's, whatever the path's own suffix. Returns the paths written."""
    written = []
    for suffix, path in paths.items():
        if path is not None:
            EXPORTERS[suffix].write(Path(path), take)
            written.append(Path(path))
    return written


__all__ = [
    "ANGLE_COLUMNS",
    "EXPORTERS",
    "Exporter",
    "GLTF_TO_BLENDER",
    "LIVE_LINK_FPS",
    "Pc2Writer",
    "Take",
    "eye_angles",
    "head_angles",
    "quaternion_xyzw",
    "read_pc2",
    "rig_to_blender",
    "timecode",
    "write_animated_glb",
    "write_exports",
    "write_live_link_csv",
    "write_pc2",
    "write_report",
]
