"""The animated GLB: the character with its morph targets, and a glTF animation of the
performance's weights and the head's rotation and translation (what Blender's glTF
importer and three.js play)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from physrig import NoFaceError
from physrig.axes import CV_TO_GL
from rig import Animation, Rig, write_glb


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (T, 4) of rotation matrices (T, 3, 3), sign
    chosen so consecutive ones agree (no flips for the GLB's interpolation)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()  # scipy's order is (x, y, z, w)
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return q


def write_animated_glb(path: str | Path, rig: Rig, times: np.ndarray, weights: np.ndarray, pose: np.ndarray,
                       fps: float | None = None) -> None:
    """Write ``rig`` and its performance as a GLB (atomically), the frames with a face only.
    The animation's ``extras`` say the video's frame rate and frame count (``physrig``:
    ``{"fps", "frames"}``), which an importer needs to set its scene (glTF has only times).

    Parameters
    ----------
    rig : Rig
        The character; its K shapes are the morph targets.
    times : ndarray, float, (T,)
        Seconds from the clip's start.
    weights : ndarray, float, (T, K)
        The character's weights; a row of NaN is a frame with no face.
    pose : ndarray, float, (T, 4, 4)
        Camera from rig, OpenCV axes, metres. The GLB's head turns as the camera saw it
        (OpenGL axes) and moves relative to its first present frame.
    fps : float or None
        The video's frame rate.

    Raises
    ------
    NoFaceError
        If no frame has a face (there is nothing to animate).
    """
    present = np.isfinite(weights).all(axis=1) & np.isfinite(pose).all(axis=(1, 2))
    if not present.any():
        raise NoFaceError(f"no frame has a face: nothing to animate in {path}")
    R = np.einsum("ij,tjk->tik", CV_TO_GL, pose[present, :3, :3])
    t = (pose[present, :3, 3] - pose[present, :3, 3][0]) @ CV_TO_GL.T
    extras = {"physrig": {"fps": float(fps), "frames": int(len(times))}} if fps else None
    write_glb(path, rig, name=Path(path).stem,
              animation=Animation(times[present], weights[present], quaternion_xyzw(R), t, extras))
