"""The rig package's files: rigs, one entry point each way (:func:`load_rig` and
:func:`save_rig` choose the format by the file's suffix), and performances
(:func:`save_performance`, :func:`load_performance`: physrig's ``.npz`` of a solve).

=========  ============================================  =====  =====
suffix     format                                        read   write
=========  ============================================  =====  =====
``.npz``   physrig's rig (``rig._npz``): every array      yes    yes
``.glb``   glTF 2.0 binary with morph targets             yes    yes
           (``rig._gltf``); the embedding's surface
           points only
``.obj``   Wavefront OBJ (``rig._obj``): a mesh, no       yes    no
           shapes
=========  ============================================  =====  =====

A new rig format is a module beside those, with a reader and a writer of :class:`Rig`,
and a row in ``_READERS`` / ``_WRITERS``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, RigFormatError
from physrig.files import read_npz, require
from physrig.io import atomic_output, check_writable
from rig._gltf import read_glb, write_glb
from rig._npz import read_npz_rig, write_npz_rig
from rig._obj import read_obj
from rig._rig import Rig
from rig._solve import Performance


def _read_obj_rig(path: Path) -> Rig:
    obj = read_obj(path)
    face_part, names = obj.parts()
    return Rig(obj.V, np.zeros((0, len(obj.V), 3)), [], obj.F, face_part, names)


def _write_glb_rig(path: Path, rig: Rig) -> None:
    write_glb(path, rig, name=Path(path).stem)


_READERS = {".npz": read_npz_rig, ".glb": read_glb, ".obj": _read_obj_rig}
_WRITERS = {".npz": write_npz_rig, ".glb": _write_glb_rig}


def load_rig(path: str | Path) -> Rig:
    """Read a rig file: physrig's ``.npz``, a ``.glb`` with morph targets, or an ``.obj``
    (a mesh with no shapes yet). A file of another suffix is read as ``.npz``.

    Raises
    ------
    InputNotFoundError
        If there is no such file.
    RigFormatError, MeshFormatError
        If the file is not a rig or is damaged.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"rig file not found: {path}")
    return _READERS.get(path.suffix.lower(), read_npz_rig)(path)


def check_rig_output(path: str | Path) -> Path:
    """``path``, once it is known to take a rig: a suffix :func:`save_rig` writes and a
    place that can be written (checked before any work).

    Raises
    ------
    RigFormatError
        For a suffix physrig does not write rigs as.
    OutputPathError
        If nothing can be written there.
    """
    path = Path(path)
    if path.suffix.lower() not in _WRITERS:
        raise RigFormatError(f"a rig is written as {' or '.join(_WRITERS)}, found {path}; choose one of those suffixes")
    return check_writable(path, "rig file")


def save_rig(path: str | Path, rig: Rig) -> None:
    """Write ``rig`` (atomically) as ``.npz`` or ``.glb``, by the path's suffix.

    Raises
    ------
    RigFormatError
        For a suffix physrig does not write rigs as.
    """
    path = check_rig_output(path)
    _WRITERS[path.suffix.lower()](path, rig)


def save_performance(path: str | Path, perf: Performance) -> None:
    """Write a solve's result as a compressed ``.npz`` (atomically)."""
    optional = {} if perf.gaze is None else {"gaze": perf.gaze}
    with atomic_output(path, "performance file") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, weights=perf.weights, names=np.asarray(perf.names), pose=perf.pose, K=perf.K,
                            residual=perf.residual, timestamps=perf.timestamps, offsets=perf.offsets, **optional)


def load_performance(path: str | Path) -> Performance:
    """Read a file written by :func:`save_performance`, its arrays checked against each other.

    Raises
    ------
    InputNotFoundError, RigFormatError
    """
    hint = "run `physrig solve` again"
    z = read_npz(path, RigFormatError, "performance file", hint)
    where = f"cannot read performance file {path}"
    weights = require(z, "weights", RigFormatError, where, "f", 2)
    names = require(z, "names", RigFormatError, where, "U", 1)
    pose = require(z, "pose", RigFormatError, where, "f", 3)
    K = require(z, "K", RigFormatError, where, "f", 2, finite=True)
    residual = require(z, "residual", RigFormatError, where, "f", 1)
    times = require(z, "timestamps", RigFormatError, where, "f", 1, finite=True)
    offsets = require(z, "offsets", RigFormatError, where, "f", 2, finite=True)
    gaze = require(z, "gaze", RigFormatError, where, "f", 3) if "gaze" in z else None
    T = len(times)
    if weights.shape != (T, len(names)) or pose.shape != (T, 4, 4) or residual.shape != (T,) or K.shape != (3, 3) \
            or (gaze is not None and len(gaze) != T) or (T > 1 and (np.diff(times) <= 0).any()) \
            or np.isinf(weights).any() or np.isinf(pose).any():
        raise RigFormatError(f"{where}: its arrays disagree or hold infinities (weights {weights.shape}, {len(names)} "
                             f"names, pose {pose.shape}, {T} increasing timestamps expected); {hint}")
    return Performance(weights, [str(n) for n in names], pose, K, residual, times, offsets, gaze)
