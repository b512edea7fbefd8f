"""physrig's own rig file (``.npz``): every array of a :class:`Rig`, its landmark
embedding included, readable with ``allow_pickle=False``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from physrig import PhysrigError, RigFormatError
from physrig.files import read_npz, require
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
    hint = "rebuild it (the default: `physrig assets --force`) or export it again"
    z = read_npz(path, RigFormatError, "rig file", hint)
    where = f"cannot read rig file {path}"
    version = require(z, "format_version", RigFormatError, where, "iu", 0)
    if int(version) != RIG_FORMAT_VERSION:
        raise RigFormatError(f"{path}: rig format version {int(version)}, this physrig reads {RIG_FORMAT_VERSION}")
    arrays = {"neutral": ("f", 2), "deltas": ("f", 3), "names": ("U", 1), "faces": ("iu", 2), "face_part": ("iu", 1),
              "part_names": ("U", 1), "landmark_triangle": ("iu", 1), "landmark_bary": ("f", 2),
              "landmark_mask": ("b", 1), "landmark_contour": ("b", 1), "landmark_view_yaw": ("f", 1),
              "landmark_view_pitch": ("f", 1), "landmark_view_offsets": ("f", 4), "landmark_motion": ("f", 3)}
    # (score_response and view_scores hold NaN for a shape the network does not score)
    for key, (kinds, ndim) in arrays.items():
        if key in z or not key.startswith("landmark_") or (key in ("landmark_bary", "landmark_mask") and "landmark_triangle" in z):
            require(z, key, RigFormatError, where, kinds, ndim, finite=True)
    if not z["part_names"].size:
        raise RigFormatError(f"{where}: it names no parts; {hint}")
    try:
        embedding = LandmarkEmbedding.from_arrays(z)
        return Rig(neutral=z["neutral"], deltas=z["deltas"], names=list(z["names"]), faces=z["faces"],
                   face_part=z["face_part"], part_names=list(z["part_names"]), embedding=embedding)
    except PhysrigError as exc:  # said with the file's name, like any other damage
        raise RigFormatError(f"cannot read rig file {path}: {exc}; {hint}") from None
