"""Wavefront OBJ reading: positions, polygons (triangulated), their groups and materials."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, MeshFormatError
from rig._mesh import Mesh, check_mesh, pieces, triangulate

#: The largest mesh file read (a few million triangles; the soft body takes far fewer).
MAX_BYTES = 1 << 30


@dataclass(frozen=True)
class ObjData:
    """What an OBJ file holds that physrig uses.

    Attributes
    ----------
    V : ndarray, float64, (n, 3)
        Vertex positions in the file's units.
    F : ndarray, int64, (m, 3)
        Triangles (polygons fan-triangulated).
    groups : list of str
        The group names (``g``/``o`` lines) in order of first appearance.
    face_group : ndarray, int64, (m,)
        Index into ``groups`` for each triangle (-1 before any group line).
    materials : list of str
        The material names (``usemtl`` lines) in order of first appearance.
    face_material : ndarray, int64, (m,)
        Index into ``materials`` for each triangle (-1 before any ``usemtl``).
    """

    V: np.ndarray
    F: np.ndarray
    groups: list[str]
    face_group: np.ndarray
    materials: list[str] = None  # type: ignore[assignment]
    face_material: np.ndarray = None  # type: ignore[assignment]

    def mesh(self) -> Mesh:
        return Mesh(self.V, self.F)

    def parts(self) -> tuple[np.ndarray, list[str]]:
        """The mesh's parts: ``(face_part (m,), names)``. By its groups/objects where it has
        two or more, else by its materials, else by connected pieces (the largest named
        ``skin``, the others ``piece_2`` ...; the smallest merged into ``skin`` beyond
        :data:`MAX_PIECES`); one ``skin`` part for a single piece."""
        for labels, names in ((self.face_group, self.groups), (self.face_material, self.materials or [])):
            if labels is not None and len(np.unique(labels)) >= 2:
                used, index = np.unique(labels, return_inverse=True)
                out = [names[u] if u >= 0 else "default" for u in used]
                return index.astype(np.int64), _unique_names(out)
        return _pieces(self.V, self.F)


#: Connected pieces of a mesh with neither groups nor materials kept as parts of their own.
MAX_PIECES = 32


def _unique_names(names: list[str]) -> list[str]:
    out: list[str] = []
    for name in names:
        base, k = name, 2
        while name in out:
            name, k = f"{base}_{k}", k + 1
        out.append(name)
    return out


def _pieces(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Parts from the connected pieces (triangles sharing vertices), largest first."""
    m = len(F)
    _, vertex_piece = pieces(F, len(V))
    _, label = np.unique(vertex_piece[F[:, 0]], return_inverse=True)  # numbered over triangles only
    count = int(label.max()) + 1
    if count == 1:
        return np.zeros(m, dtype=np.int64), ["skin"]
    order = np.argsort(-np.bincount(label, minlength=count), kind="stable")
    rank = np.empty(count, dtype=np.int64)
    rank[order] = np.arange(count)
    part = rank[label]
    part[part >= MAX_PIECES] = 0
    names = ["skin"] + [f"piece_{k + 1}" for k in range(1, min(count, MAX_PIECES))]
    return part, names


def parse_obj(text: str, source: str = "OBJ") -> ObjData:
    """Parse OBJ text (``v`` and ``f`` lines, ``g``/``o`` groups, ``usemtl`` materials;
    negative indices allowed).

    Raises
    ------
    MeshFormatError
        If a line cannot be parsed, an index is out of range, or there are no faces.
    """
    verts: list[list[float]] = []
    polys: list[list[int]] = []
    poly_group: list[int] = []
    poly_material: list[int] = []
    groups: list[str] = []
    materials: list[str] = []
    current, material = -1, -1
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        tag = parts[0]
        try:
            if tag == "v":
                verts.append([float(x) for x in parts[1:4]])
                if len(verts[-1]) != 3:
                    raise ValueError("a vertex needs three coordinates")
            elif tag == "f":
                idx = [int(p.split("/")[0]) for p in parts[1:]]
                if len(idx) < 3:
                    raise ValueError("a face needs at least three corners")
                if any(i == 0 or abs(i) >= 2 ** 31 for i in idx):
                    raise ValueError("a vertex index is 0 or out of range")
                n = len(verts)
                polys.append([i - 1 if i > 0 else n + i for i in idx])
                poly_group.append(current)
                poly_material.append(material)
            elif tag in ("g", "o"):
                name = " ".join(parts[1:]) or "default"
                if name not in groups:
                    groups.append(name)
                current = groups.index(name)
            elif tag == "usemtl":
                name = " ".join(parts[1:]) or "default"
                if name not in materials:
                    materials.append(name)
                material = materials.index(name)
        except ValueError as exc:
            raise MeshFormatError(f"{source}, line {lineno}: cannot read {line.strip()!r} ({exc})") from None
    if not polys:
        raise MeshFormatError(
            f"{source}: no faces found ({len(verts)} vertices); physrig needs a surface "
            "mesh, export it with faces"
        )
    V = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    F = triangulate(polys)
    counts = np.fromiter((len(p) - 2 for p in polys), dtype=np.int64, count=len(polys))
    face_group = np.repeat(np.asarray(poly_group, dtype=np.int64), counts)
    face_material = np.repeat(np.asarray(poly_material, dtype=np.int64), counts)
    check_mesh(V, F, source)
    return ObjData(V, F, groups, face_group, materials, face_material)


def check_file_size(path: Path) -> None:
    """Refuse a mesh file over :data:`MAX_BYTES` before reading it."""
    if path.stat().st_size > MAX_BYTES:
        raise MeshFormatError(f"{path} is {path.stat().st_size >> 20} MB, more than the {MAX_BYTES >> 20} MB physrig "
                              "reads as a mesh; decimate it first")


def read_obj(path: str | Path) -> ObjData:
    """Read an OBJ file; see :func:`parse_obj`."""
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"mesh file not found: {path}")
    check_file_size(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise MeshFormatError(f"cannot read {path}: {exc.strerror}") from None
    return parse_obj(text, str(path))
