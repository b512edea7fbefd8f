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
from physrig.io import atomic_output, check_writable
from rig._gltf import read_glb, write_glb
from rig._npz import read_npz_rig, write_npz_rig
from rig._obj import read_obj
from rig._rig import Rig
from rig._solve import Performance


def _read_obj_rig(path: Path) -> Rig:
    obj = read_obj(path)
    return Rig(obj.V, np.zeros((0, len(obj.V), 3)), [], obj.F)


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
    """Read a file written by :func:`save_performance`."""
    with np.load(path, allow_pickle=False) as z:
        return Performance(z["weights"], [str(n) for n in z["names"]], z["pose"], z["K"], z["residual"],
                           z["timestamps"], z["offsets"], z["gaze"] if "gaze" in z.files else None)
