"""Wavefront OBJ reading: positions, polygons (triangulated) and their groups."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, MeshFormatError
from rig._mesh import Mesh, check_mesh, triangulate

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
    """

    V: np.ndarray
    F: np.ndarray
    groups: list[str]
    face_group: np.ndarray

    def mesh(self) -> Mesh:
        return Mesh(self.V, self.F)


def parse_obj(text: str, source: str = "OBJ") -> ObjData:
    """Parse OBJ text (``v`` and ``f`` lines, ``g``/``o`` groups; negative indices allowed).

    Raises
    ------
    MeshFormatError
        If a line cannot be parsed, an index is out of range, or there are no faces.
    """
    verts: list[list[float]] = []
    polys: list[list[int]] = []
    poly_group: list[int] = []
    groups: list[str] = []
    current = -1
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
            elif tag in ("g", "o"):
                name = " ".join(parts[1:]) or "default"
                if name not in groups:
                    groups.append(name)
                current = groups.index(name)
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
    check_mesh(V, F, source)
    return ObjData(V, F, groups, face_group)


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
