"""Blendshape rigs: the data type, evaluation, and the rig file (``.npz``).

A rig is a neutral mesh ``M0`` and ``K`` blendshape deltas ``B_i``; the shape for
weights ``a`` is ``M0 + sum_i a_i B_i`` (the first term of the seed's energy).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, RigFormatError, UnknownExpressionError
from physrig._io import atomic_output
from rig._mesh import check_mesh

RIG_FORMAT_VERSION = 1


def arkit_names() -> list[str]:
    """The 52 ARKit blendshape names, in Live Link Face's column order."""
    text = resources.files("rig").joinpath("data/arkit_names.json").read_text()
    return list(json.loads(text)["names"])


def part_material(part: str) -> tuple[tuple[float, float, float], float]:
    """Base colour (linear RGB) and roughness of a rig part (``eye_left`` looks up ``eye``)."""
    table = json.loads(resources.files("rig").joinpath("data/part_materials.json").read_text())
    key = "eye" if part.startswith("eye") else part if part in table else "skin"
    return tuple(table[key]["color"]), float(table[key]["roughness"])


@dataclass(frozen=True)
class LandmarkEmbedding:
    """Where each tracker landmark lies on the rig surface.

    Attributes
    ----------
    triangle : ndarray, int64, (L,)
        Index into the rig's faces.
    bary : ndarray, float64, (L, 3)
        Barycentric coordinates in that triangle (rows sum to 1).
    mask : ndarray, bool, (L,)
        Landmarks the fit uses.
    contour : ndarray, bool, (L,) or None
        Landmarks that slide along the silhouette (the face oval): the fit down-weights them.
    """

    triangle: np.ndarray
    bary: np.ndarray
    mask: np.ndarray
    contour: np.ndarray | None = None

    def points(self, V: np.ndarray, F: np.ndarray) -> np.ndarray:
        """The landmarks' positions (L, 3) on the mesh ``V`` (n, 3) / ``F`` (m, 3)."""
        return np.einsum("ij,ijk->ik", self.bary, V[F[self.triangle]])


@dataclass(frozen=True)
class Rig:
    """A blendshape rig.

    Attributes
    ----------
    neutral : ndarray, float64, (n, 3)
        Rest shape ``M0`` in metres, +Y up, facing +Z.
    deltas : ndarray, float64, (K, n, 3)
        Blendshape offsets ``B_i`` from the neutral, metres.
    names : list of str
        K blendshape names (ARKit names for the default rig).
    faces : ndarray, int64, (m, 3)
        Triangles over the rig's vertices.
    face_part : ndarray, int64, (m,)
        Index into ``part_names`` for each triangle (skin, eyes, teeth, ...).
    part_names : list of str
        Names of the rig's parts; ``"skin"`` is the deforming face surface.
    embedding : LandmarkEmbedding or None
        Tracker landmarks on the surface, once built.
    """

    neutral: np.ndarray
    deltas: np.ndarray
    names: list[str]
    faces: np.ndarray
    face_part: np.ndarray = field(default=None)  # type: ignore[assignment]
    part_names: list[str] = field(default_factory=lambda: ["skin"])
    embedding: LandmarkEmbedding | None = None

    def __post_init__(self) -> None:
        neutral = np.asarray(self.neutral, dtype=np.float64)
        faces = np.asarray(self.faces, dtype=np.int64)
        deltas = np.asarray(self.deltas, dtype=np.float64)
        check_mesh(neutral, faces, "rig")
        if deltas.ndim != 3 or deltas.shape[1:] != neutral.shape:
            raise RigFormatError(
                f"rig deltas must have shape (K, {len(neutral)}, 3) to match the neutral, found {deltas.shape}"
            )
        if len(self.names) != len(deltas):
            raise RigFormatError(f"rig has {len(deltas)} blendshapes but {len(self.names)} names")
        face_part = (
            np.zeros(len(faces), dtype=np.int64)
            if self.face_part is None
            else np.asarray(self.face_part, dtype=np.int64)
        )
        if face_part.shape != (len(faces),) or face_part.min() < 0 or face_part.max() >= len(self.part_names):
            raise RigFormatError("rig face_part must give a part index for every triangle")
        object.__setattr__(self, "neutral", neutral)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "deltas", deltas)
        object.__setattr__(self, "names", [str(n) for n in self.names])
        object.__setattr__(self, "face_part", face_part)
        object.__setattr__(self, "part_names", [str(n) for n in self.part_names])

    @property
    def n_vertices(self) -> int:
        return len(self.neutral)

    def index(self, name: str) -> int:
        """Index of blendshape ``name``; raises :class:`UnknownExpressionError`."""
        try:
            return self.names.index(name)
        except ValueError:
            raise UnknownExpressionError(
                f"unknown expression {name!r}; the rig has: {', '.join(self.names)}"
            ) from None

    def evaluate(self, weights: np.ndarray) -> np.ndarray:
        """The rig's shape ``M0 + sum_i a_i B_i``.

        Parameters
        ----------
        weights : ndarray, float, (K,) or (T, K)

        Returns
        -------
        ndarray, float64, (n, 3) or (T, n, 3)
            Vertex positions in the rig's space, metres.
        """
        a = np.asarray(weights, dtype=np.float64)
        if a.shape[-1] != len(self.names):
            raise ValueError(f"expected {len(self.names)} weights, found {a.shape[-1]}")
        return self.neutral + np.tensordot(a, self.deltas, axes=([-1], [0]))

    @property
    def skin_part(self) -> str:
        """The deforming face surface's part: ``"skin"``, or the first part of a rig without one."""
        return "skin" if "skin" in self.part_names else self.part_names[0]

    def vertices_of_part(self, part: str) -> np.ndarray:
        """Sorted indices of the vertices used by the triangles of ``part``."""
        k = self.part_names.index(part)
        return np.unique(self.faces[self.face_part == k])


def save_rig(path: str | Path, rig: Rig) -> None:
    """Write ``rig`` as a compressed ``.npz`` (atomically; readable with ``allow_pickle=False``)."""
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
        arrays["landmark_triangle"] = rig.embedding.triangle
        arrays["landmark_bary"] = rig.embedding.bary
        arrays["landmark_mask"] = rig.embedding.mask
        if rig.embedding.contour is not None:
            arrays["landmark_contour"] = rig.embedding.contour
    with atomic_output(path, "rig file") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def load_rig(path: str | Path) -> Rig:
    """Read a rig file: physrig's ``.npz``, a ``.glb`` with morph targets, or an ``.obj`` (no shapes).

    Raises
    ------
    InputNotFoundError
        If there is no such file.
    RigFormatError
        If the file is not a rig or is damaged.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"rig file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".glb":
        from rig._gltf import read_glb

        return read_glb(path)
    if suffix == ".obj":  # a mesh with no blendshapes yet
        from rig._obj import read_obj

        obj = read_obj(path)
        return Rig(obj.V, np.zeros((0, len(obj.V), 3)), [], obj.F)
    try:
        with np.load(path, allow_pickle=False) as z:
            version = int(z["format_version"])
            if version != RIG_FORMAT_VERSION:
                raise RigFormatError(
                    f"{path}: rig format version {version}, this physrig reads {RIG_FORMAT_VERSION}"
                )
            embedding = None
            if "landmark_triangle" in z:
                embedding = LandmarkEmbedding(
                    z["landmark_triangle"], z["landmark_bary"], z["landmark_mask"],
                    z["landmark_contour"] if "landmark_contour" in z else None,
                )
            return Rig(
                neutral=z["neutral"],
                deltas=z["deltas"],
                names=list(z["names"]),
                faces=z["faces"],
                face_part=z["face_part"],
                part_names=list(z["part_names"]),
                embedding=embedding,
            )
    except RigFormatError:
        raise
    except (zipfile.BadZipFile, ValueError, KeyError, OSError, EOFError) as exc:
        raise RigFormatError(
            f"cannot read rig file {path}: not a physrig rig (.npz) or damaged ({type(exc).__name__}: {exc}); "
            "rebuild it (the default: `physrig assets --force`) or export it again"
        ) from None
