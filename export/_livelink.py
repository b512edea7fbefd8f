"""Live Link Face's CSV (Epic's iPhone app; Unreal's Live Link Face importer, Maya and
FaceIt read it): one row per frame, ``Timecode`` (``hh:mm:ss:ff.mmm``), ``BlendShapeCount``,
the 52 ARKit shapes in PascalCase, then the head's and both eyes' yaw, pitch and roll
in radians."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from physrig.axes import CV_TO_GL
from physrig.io import atomic_output

#: The angle columns after the shapes, as the app writes them.
ANGLE_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                 "RightEyeYaw", "RightEyePitch", "RightEyeRoll")


def head_angles(R: np.ndarray) -> tuple[float, float, float]:
    """Yaw, pitch, roll (radians) of a camera-from-rig rotation (3, 3, OpenCV axes),
    relative to facing the camera."""
    # Facing the camera, the rig's +Z points to the camera's -z: undo that half-turn about x.
    M = R @ CV_TO_GL
    yaw = math.atan2(M[0, 2], M[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, -M[1, 2])))
    roll = math.atan2(M[1, 0], M[1, 1])
    return yaw, pitch, roll


def write_live_link_csv(path: str | Path, times: np.ndarray, weights: np.ndarray, names: list[str],
                        pose: np.ndarray, fps: float) -> None:
    """Write Live Link Face's CSV (atomically): one row per frame with a face.

    Parameters
    ----------
    times : ndarray, float, (T,)
        Seconds from the clip's start.
    weights : ndarray, float, (T, K)
        In [0, 1]; a row of NaN is a frame with no face (left out).
    names : list of str
        The K shapes' ARKit names (camelCase; written in PascalCase).
    pose : ndarray, float, (T, 4, 4)
        Camera from rig, OpenCV axes (the head's angles; the eyes are not estimated: 0).
    fps : float
        The timecode's frame rate.
    """
    columns = [n[0].upper() + n[1:] for n in names]
    present = np.isfinite(weights).all(axis=1)
    with atomic_output(path, "CSV file") as tmp, open(tmp, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["Timecode", "BlendShapeCount", *columns, *ANGLE_COLUMNS])
        for k in np.flatnonzero(present):
            t = float(times[k])
            h, rem = divmod(t, 3600)
            m, s = divmod(rem, 60)
            frame = (s - int(s)) * fps
            code = f"{int(h):02d}:{int(m):02d}:{int(s):02d}:{int(frame):02d}.{int(round((frame % 1) * 1000)) % 1000:03d}"
            yaw, pitch, roll = head_angles(pose[k, :3, :3])
            out.writerow([code, len(columns), *(f"{w:.6f}" for w in weights[k]),
                          f"{yaw:.6f}", f"{pitch:.6f}", f"{roll:.6f}", *(["0.000000"] * 6)])
