"""physrig's own rig file (``.npz``): every array of a :class:`Rig`, its landmark
embedding included, readable with ``allow_pickle=False``."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from physrig import RigFormatError
from physrig.io import atomic_output
from rig._rig import LandmarkEmbedding, Rig

#: Bumped when the file's arrays change meaning; a file of another version is refused.
RIG_FORMAT_VERSION = 1


def write_npz_rig(path: str | Path, rig: Rig) -> None:
    """Write ``rig`` as a compressed ``.npz`` (atomically)."""
    arrays = {
        "format_version": np.int64(RIG_FORMAT_VERSION),
        "neutral": rig.neutral,
        "deltas": rig.deltas,
        "names": np.asarray(rig.names, dtype=str),
        "faces": rig.faces,
        "face_part": rig.face_part,
        "part_names": np.asarray(rig.part_names, dtype=str),
    }
    if rig.embedding is not None:
        arrays.update(rig.embedding.arrays())
    with atomic_output(path, "rig file") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def read_npz_rig(path: str | Path) -> Rig:
    """Read a rig written by :func:`write_npz_rig`.

    Raises
    ------
    RigFormatError
        If the file is not a physrig rig, is of another format version, or is damaged.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            version = int(z["format_version"])
            if version != RIG_FORMAT_VERSION:
                raise RigFormatError(f"{path}: rig format version {version}, this physrig reads {RIG_FORMAT_VERSION}")
            try:
                embedding = LandmarkEmbedding.from_arrays(z)
            except RigFormatError as exc:  # said with the file's name, like any other damage
                raise ValueError(str(exc)) from None
            return Rig(neutral=z["neutral"], deltas=z["deltas"], names=list(z["names"]), faces=z["faces"],
                       face_part=z["face_part"], part_names=list(z["part_names"]), embedding=embedding)
    except RigFormatError:
        raise
    except (zipfile.BadZipFile, ValueError, KeyError, OSError, EOFError) as exc:
        raise RigFormatError(
            f"cannot read rig file {path}: not a physrig rig (.npz) or damaged ({type(exc).__name__}: {exc}); "
            "rebuild it (the default: `physrig assets --force`) or export it again"
        ) from None
