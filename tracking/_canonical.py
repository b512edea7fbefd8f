"""MediaPipe's canonical face: the 468-vertex mean face the landmark model's points index.

The bundle's ``geometry_pipeline_metadata_landmarks.binarypb`` is a protocol buffer
(``GeometryPipelineMetadata``: field 1 the canonical ``Mesh3d`` with ``vertex_buffer`` =
field 3, five floats per vertex — x, y, z, u, v — and ``index_buffer`` = field 4). It is
read here with a few lines of wire-format decoding, so protobuf is not a dependency.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, ModelConversionError

GEOMETRY_FILE = "geometry_pipeline_metadata_landmarks.binarypb"


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if i >= len(data):
            raise ModelConversionError("truncated protocol buffer")
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _fields(data: bytes):
    """(field number, wire type, value) of a protocol-buffer message; value is an int or bytes."""
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 2:
            n, i = _varint(data, i)
            value, i = data[i:i + n], i + n
        elif wire == 5:
            value, i = data[i:i + 4], i + 4
        elif wire == 1:
            value, i = data[i:i + 8], i + 8
        else:
            raise ModelConversionError(f"unsupported protocol-buffer wire type {wire}")
        yield number, wire, value


def _repeated_floats(wire: int, value) -> list[float]:
    if wire == 5:
        return [struct.unpack("<f", value)[0]]
    return list(np.frombuffer(value, "<f4"))  # packed


def _repeated_uints(wire: int, value) -> list[int]:
    if wire == 0:
        return [value]
    out, i = [], 0
    while i < len(value):  # packed
        v, i = _varint(value, i)
        out.append(v)
    return out


def canonical_face(model_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The canonical face mesh of the landmark bundle in ``model_dir``.

    Returns
    -------
    V : ndarray, float64, (468, 3)
        Vertices in centimetres, +Y up, facing +Z; vertex ``i`` is landmark ``i``.
    F : ndarray, int64, (898, 3)
        Triangles, counter-clockwise seen from outside.
    """
    path = Path(model_dir) / GEOMETRY_FILE
    if not path.is_file():
        raise InputNotFoundError(f"canonical face geometry not found: {path}; run `physrig assets`")
    floats: list[float] = []
    indices: list[int] = []
    for number, _, mesh in _fields(path.read_bytes()):
        if number != 1:
            continue
        for field, wire, value in _fields(mesh):
            if field == 3:
                floats.extend(_repeated_floats(wire, value))
            elif field == 4:
                indices.extend(_repeated_uints(wire, value))
    if not floats or len(floats) % 5 or len(indices) % 3:
        raise ModelConversionError(f"{path}: no canonical mesh (vertex_buffer of x, y, z, u, v) found")
    V = np.asarray(floats, dtype=np.float64).reshape(-1, 5)[:, :3]
    F = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    if F.max() >= len(V):
        raise ModelConversionError(f"{path}: the canonical mesh's indices exceed its {len(V)} vertices")
    return V, F
