"""Exports for other tools: the PC2 point cache (Blender's Mesh Cache modifier, Maya, Max),
written frame by frame, and the helpers the animated GLB needs.

PC2 (the format of 3ds Max's Point Cache 2, read by Blender): a 32-byte header —
``"POINTCACHE2\\0"``, version 1, the point count, start frame, sample rate, sample count
(little-endian int32/float32) — then ``samples x points x 3`` float32.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from physrig import OutputPathError, VideoWriteError
from physrig.io import check_writable

_PC2_HEADER = struct.Struct("<12siiffi")

#: glTF's axes (+Y up, facing +Z) to Blender's (+Z up, facing -Y), as its glTF importer turns them.
GLTF_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class Pc2Writer:
    """A PC2 file written one frame at a time (the sample count is patched in at the end);
    a temporary name until :meth:`close` succeeds. Use as a context manager.

    Parameters
    ----------
    path : Path
    points : int
        Points per frame.
    fps : float
        Sample rate, frames per second.
    start_frame : float
    """

    def __init__(self, path: str | Path, points: int, fps: float, start_frame: float = 0.0):
        self.path = check_writable(Path(path), "point cache")
        self.points = int(points)
        self.samples = 0
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.partial")
        try:
            self._fh = open(self._tmp, "wb")
        except OSError as exc:
            raise OutputPathError(f"cannot write point cache {self.path}: {exc.strerror}; choose another path") from None
        self._header = (b"POINTCACHE2\0", 1, self.points, float(start_frame), 1.0 / float(fps))
        self._fh.write(_PC2_HEADER.pack(*self._header, 0))

    def write(self, points: np.ndarray) -> None:
        """Append one frame, ``(points, 3)``."""
        data = np.asarray(points, dtype="<f4")
        if data.shape != (self.points, 3):
            raise ValueError(f"expected ({self.points}, 3) points, found {data.shape}")
        self._fh.write(data.tobytes())
        self.samples += 1

    def close(self, keep: bool = True) -> None:
        if self._fh is None:
            return
        try:
            if keep:
                self._fh.seek(0)
                self._fh.write(_PC2_HEADER.pack(*self._header, self.samples))
            self._fh.close()
            self._fh = None
            if keep:
                os.replace(self._tmp, self.path)
        except OSError as exc:
            raise VideoWriteError(f"finishing point cache {self.path} failed: {exc}") from None
        finally:
            if self._fh is not None:
                self._fh.close()
                self._fh = None
            if self._tmp.exists():
                self._tmp.unlink()

    def __enter__(self) -> "Pc2Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep=exc_type is None)


def read_pc2(path: str | Path) -> tuple[np.ndarray, float, float]:
    """A PC2 file's points ``(samples, points, 3)``, start frame and sample rate."""
    data = Path(path).read_bytes()
    sig, version, points, start, rate, samples = _PC2_HEADER.unpack_from(data)
    if sig != b"POINTCACHE2\0" or version != 1:
        raise ValueError(f"{path} is not a PC2 file")
    body = np.frombuffer(data, dtype="<f4", offset=_PC2_HEADER.size)
    if body.size != samples * points * 3:
        raise ValueError(f"{path}: header says {samples} x {points} points, the file holds {body.size // 3}")
    return body.reshape(samples, points, 3), start, rate


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (T, 4) of rotation matrices (T, 3, 3), sign
    chosen so consecutive ones agree (no flips for the GLB's interpolation)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()  # scipy's order is (x, y, z, w)
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return q
