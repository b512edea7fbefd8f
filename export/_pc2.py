"""The PC2 point cache (3ds Max's Point Cache 2; Blender's Mesh Cache modifier, Maya and
Max read it), written frame by frame.

The file: a 32-byte header — ``"POINTCACHE2\\0"``, version 1, the point count, the start
frame, the sampling (frames per sample), the sample count (little-endian int32/float32) —
then ``samples x points x 3`` float32. physrig writes it as Blender's own PC2 exporter
does: the start as a frame (0, the animation's first frame) and one frame per sample, one
sample a video frame; and the character's surface in the GLB's vertex order (the order
Blender gives the imported mesh) and Blender's axes.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from physrig import MeshFormatError, OutputPathError, UsageError, VideoWriteError
from physrig.io import check_writable, partial_path

_PC2_HEADER = struct.Struct("<12siiffi")

#: glTF's axes (+Y up, facing +Z) to Blender's (+Z up, facing -Y), as its glTF importer turns them.
GLTF_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def rig_to_blender(surface: np.ndarray, order: np.ndarray) -> np.ndarray:
    """A PC2 frame (p, 3) of a rig's ``surface`` (n, 3, rig space, metres): the vertices
    ``order`` (p,) (:func:`rig.primitive_vertices`, the GLB's order) in Blender's axes."""
    return surface[order] @ GLTF_TO_BLENDER.T


class Pc2Writer:
    """A PC2 file written one frame at a time (the sample count is patched in at the end);
    a temporary name until :meth:`close` succeeds. Use as a context manager.

    Parameters
    ----------
    path : Path
    points : int
        Points per frame.
    start_frame : float
        The frame of the first sample.
    frames_per_sample : float
        The sampling: 1 for a sample every frame.
    """

    def __init__(self, path: str | Path, points: int, start_frame: float = 0.0, frames_per_sample: float = 1.0):
        self.path = check_writable(Path(path), "point cache")
        self.points = int(points)
        self.samples = 0
        self._tmp = partial_path(self.path)
        try:
            self._fh = open(self._tmp, "wb")
        except OSError as exc:
            raise OutputPathError(f"cannot write point cache {self.path}: {exc.strerror}; choose another path") from None
        self._header = (b"POINTCACHE2\0", 1, self.points, float(start_frame), float(frames_per_sample))
        self._fh.write(_PC2_HEADER.pack(*self._header, 0))

    def write(self, points: np.ndarray) -> None:
        """Append one frame, ``(points, 3)``."""
        data = np.asarray(points, dtype="<f4")
        if data.shape != (self.points, 3):
            raise UsageError(f"a point cache frame must be ({self.points}, 3) points, found {data.shape}")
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


def write_pc2(path: str | Path, surfaces: np.ndarray, order: np.ndarray | None = None) -> None:
    """Write every frame of ``surfaces`` (T, n, 3, rig space) as a PC2 file, a sample a frame
    from frame 0: with ``order`` (:func:`rig_to_blender`), the GLB's vertices in Blender's
    axes; without, as given."""
    surfaces = np.asarray(surfaces)
    points = surfaces.shape[1] if order is None else len(order)
    with Pc2Writer(path, points) as out:
        for frame in surfaces:
            out.write(frame if order is None else rig_to_blender(frame, order))


def read_pc2(path: str | Path) -> tuple[np.ndarray, float, float]:
    """A PC2 file's points ``(samples, points, 3)``, start frame and frames per sample.

    Raises
    ------
    MeshFormatError
        If the file is not a PC2 file or its size disagrees with its header.
    """
    data = Path(path).read_bytes()
    if len(data) < _PC2_HEADER.size:
        raise MeshFormatError(f"{path} is not a PC2 file (too short)")
    sig, version, points, start, rate, samples = _PC2_HEADER.unpack_from(data)
    if sig != b"POINTCACHE2\0" or version != 1:
        raise MeshFormatError(f"{path} is not a PC2 file")
    body = np.frombuffer(data, dtype="<f4", offset=_PC2_HEADER.size)
    if body.size != samples * points * 3:
        raise MeshFormatError(f"{path}: header says {samples} x {points} points, the file holds {body.size // 3}")
    return body.reshape(samples, points, 3), start, rate
