"""Live Link Face's CSV (Epic's iPhone app; Unreal's Live Link Face importer, Maya and
FaceIt read it): one row per frame, ``Timecode``, ``BlendShapeCount`` (61), the 52 ARKit
shapes in PascalCase, then the head's and both eyes' yaw, pitch and roll in radians.

The timecode is ``hh:mm:ss:ff.zzz``: the second, then the frame within it with its
fraction in thousandths (``14.578`` is frame 14 and 0.578 of the next). Unreal's importer
reads it as ``s + ff.zzz / R``, with ``R`` inferred as 60 when any frame number is above
30 and as 30 otherwise (an older one fixes 60): the app records at 60 fps, and a CSV at
another rate plays at the wrong speed. So the rows are resampled to 60 fps by default,
each at an exact frame of that rate, and timecodes are made from integer frame counts.
"""

from __future__ import annotations

import csv
import math
from fractions import Fraction
from pathlib import Path

import numpy as np

from physrig.axes import CV_TO_GL
from physrig.io import atomic_output

#: The angle columns after the shapes, as the app writes them.
ANGLE_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                 "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
#: The app's own frame rate, the rate the CSV is resampled to by default.
LIVE_LINK_FPS = 60


def angles(R: np.ndarray) -> np.ndarray:
    """Yaw, pitch, roll (radians), (n, 3), of camera-from-rig rotations ``R`` (n, 3, 3,
    OpenCV axes), relative to facing the camera."""
    # Facing the camera, the rig's +Z points to the camera's -z: undo that half-turn about x.
    M = np.asarray(R, dtype=np.float64) @ CV_TO_GL
    yaw = np.arctan2(M[:, 0, 2], M[:, 2, 2])
    pitch = np.arcsin(np.clip(-M[:, 1, 2], -1.0, 1.0))
    roll = np.arctan2(M[:, 1, 0], M[:, 1, 1])
    return np.stack([yaw, pitch, roll], axis=1)


def head_angles(R: np.ndarray) -> tuple[float, float, float]:
    """Yaw, pitch, roll (radians) of one camera-from-rig rotation (3, 3): :func:`angles`."""
    return tuple(float(v) for v in angles(np.asarray(R)[None])[0])


def eye_angles(rotvec: np.ndarray) -> np.ndarray:
    """Yaw, pitch, roll (radians), (n, 3), of eyes turned by ``rotvec`` (n, 3) in the head's
    frame (rig space), in the head columns' convention: the head's angles, were it turned so."""
    from scipy.spatial.transform import Rotation

    rotvec = np.asarray(rotvec, dtype=np.float64).reshape(-1, 3)
    if len(rotvec) == 0:
        return np.zeros((0, 3))
    return angles(CV_TO_GL @ Rotation.from_rotvec(rotvec).as_matrix())


def timecode(frame_thousandths: int, rate: Fraction) -> str:
    """``hh:mm:ss:ff.zzz`` of the instant ``frame_thousandths / 1000`` frames at ``rate``
    frames per second from 0: the whole second, then the frame within it, the fraction
    rounded down (so a timecode never reads later than its instant)."""
    q = int(frame_thousandths)
    seconds = (q * rate.denominator) // (1000 * rate.numerator)
    within = math.floor(Fraction(q) - seconds * 1000 * rate)  # thousandths of a frame into the second
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{within // 1000:02d}.{within % 1000:03d}"


def _slerp(R: np.ndarray, k: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Rotations (n, 3, 3) a fraction ``u`` (n,) of the way from ``R[k]`` to ``R[k + 1]``."""
    from scipy.spatial.transform import Rotation

    a, b = Rotation.from_matrix(R[k]), Rotation.from_matrix(R[k + 1])
    return (a * Rotation.from_rotvec(u[:, None] * (a.inv() * b).as_rotvec())).as_matrix()


def resample(times: np.ndarray, present: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frames of a ``rate``-fps grid over the span of ``times`` (T,) seconds that lie
    between two source frames with a face (or on one): the grid's frame numbers (n,) (at
    ``n / rate`` s), the source frame before each (n,) and the fraction of the way to the
    one after (n,); with a single source frame, the grid frame on it (fraction 0)."""
    t = np.asarray(times, dtype=np.float64)
    T = len(t)
    if T == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    n = np.arange(math.ceil(t[0] * rate - 1e-6), math.floor(t[-1] * rate + 1e-6) + 1, dtype=np.int64)
    g = n / rate
    if T == 1:
        keep = bool(present[0]) & (np.abs(g - t[0]) <= 1e-6)
        return n[keep], np.zeros(int(keep.sum()), np.int64), np.zeros(int(keep.sum()))
    k = np.clip(np.searchsorted(t, g, side="right") - 1, 0, T - 2)
    u = np.clip((g - t[k]) / (t[k + 1] - t[k]), 0.0, 1.0)
    uses_before, uses_after = u < 1 - 1e-9, u > 1e-9
    keep = (~uses_before | present[k]) & (~uses_after | present[k + 1])
    return n[keep], k[keep], u[keep]


def write_live_link_csv(path: str | Path, times: np.ndarray, weights: np.ndarray, names: list[str],
                        pose: np.ndarray, fps: float, gaze: np.ndarray | None = None,
                        rate: float | None = LIVE_LINK_FPS) -> int:
    """Write Live Link Face's CSV (atomically). Returns the number of rows.

    Parameters
    ----------
    times : ndarray, float, (T,)
        Seconds from the clip's start, increasing.
    weights : ndarray, float, (T, K)
        In [0, 1]; a row of NaN is a frame with no face (no row is written there).
    names : list of str
        The K shapes' ARKit names (camelCase; written in PascalCase).
    pose : ndarray, float, (T, 4, 4)
        Camera from rig, OpenCV axes: the head's angles.
    fps : float
        The source's frame rate (the timecode's rate when ``rate`` is None).
    gaze : ndarray, float, (T, 2, 3) or None
        Each eye's rotation vector in the head's frame (:func:`rig.gaze`); None: the eye
        columns are 0.
    rate : float or None
        The CSV's frame rate: the weights and pose are resampled to it (linearly, the head's
        rotation along the shortest arc), a row at each frame of that rate between two
        frames with a face. None: one row per source frame with a face, at ``fps``.
    """
    t = np.asarray(times, dtype=np.float64)
    W = np.asarray(weights, dtype=np.float64)
    present = np.isfinite(W).all(axis=1) & np.isfinite(pose).all(axis=(1, 2))
    R = np.where(present[:, None, None], np.asarray(pose, dtype=np.float64)[:, :3, :3], np.eye(3))
    G = np.zeros((len(t), 2, 3)) if gaze is None else np.nan_to_num(np.asarray(gaze, dtype=np.float64))
    if rate is None:
        code_rate = Fraction(float(fps)).limit_denominator(1001)
        rows = np.flatnonzero(present)
        marks = [int(round(t[k] * float(code_rate) * 1000)) for k in rows]
        W_out, R_out, G_out = W[rows], R[rows], G[rows]
    else:
        code_rate = Fraction(rate).limit_denominator(1001)
        n, k, u = resample(t, present, float(code_rate))
        marks = [int(v) * 1000 for v in n]
        if len(t) > 1:
            W0 = np.nan_to_num(W)  # a frame with no face is kept out by resample, at weight 0 here
            W_out = (1 - u[:, None]) * W0[k] + u[:, None] * W0[k + 1]
            G_out = (1 - u[:, None, None]) * G[k] + u[:, None, None] * G[k + 1]
            R_out = _slerp(R, k, u) if len(k) else np.zeros((0, 3, 3))
        else:
            W_out, R_out, G_out = W[k], R[k], G[k]
    columns = [n_[0].upper() + n_[1:] for n_ in names]
    values = np.hstack([W_out, angles(R_out) if len(R_out) else np.zeros((0, 3)), eye_angles(G_out[:, 0]),
                        eye_angles(G_out[:, 1])])
    count = len(columns) + len(ANGLE_COLUMNS)
    with atomic_output(path, "CSV file") as tmp, open(tmp, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["Timecode", "BlendShapeCount", *columns, *ANGLE_COLUMNS])
        for mark, row in zip(marks, values):
            out.writerow([timecode(mark, code_rate), count, *(f"{v:.6f}" for v in row)])
    return len(marks)
