"""glTF 2.0 binary (GLB) with morph targets: the rig as Blender, three.js and engines read it.

Morph target names go in ``mesh.extras.targetNames``, the convention Blender's importer
and three.js follow. Each rig part (skin, eyes, teeth, ...) is a primitive of its own
with a material named after it; an application-specific attribute ``_PHYSRIG_VERTEX``
(glTF 2.0 §3.7.2.1: names starting with an underscore) records each vertex's index in
the rig, so a round trip restores the rig's vertex order exactly. The landmark
embedding, when the rig has one, rides in ``mesh.extras.physrigLandmarks``.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, MeshFormatError, PhysrigError, UsageError
from physrig.files import DATA_ERRORS
from physrig.io import atomic_output
from rig._gltf_check import check_gltf
from rig._mesh import vertex_normals
from rig._obj import check_file_size
from rig._paint import eye_texcoords, face_paint, iris_texture
from rig._rig import LandmarkEmbedding, Rig, part_material, part_role

_GLB_MAGIC = 0x46546C67
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_FLOAT, _UNSIGNED_INT = 5126, 5125
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_VERTEX_ID = "_PHYSRIG_VERTEX"
_LANDMARKS = "physrigLandmarks"

class _BinBuilder:
    """Accumulates accessors and buffer views into one binary buffer."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.offset = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, target: int | None, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array)
        view = self.add_bytes(data.tobytes())
        if target is not None:
            self.views[view]["target"] = target
        comp = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint32): _UNSIGNED_INT}[data.dtype]
        acc = {
            "bufferView": view,
            "componentType": comp,
            "count": len(data),
            "type": kind,
        }
        if minmax:
            flat = data.reshape(len(data), -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def add_bytes(self, raw: bytes) -> int:
        """A buffer view of ``raw`` (an accessor's data, an image), 4-byte aligned; returns
        the view's index."""
        self.views.append({"buffer": 0, "byteOffset": self.offset, "byteLength": len(raw)})
        pad = (-len(raw)) % 4
        self.chunks.append(raw + b"\0" * pad)
        self.offset += len(raw) + pad
        return len(self.views) - 1

    def blob(self) -> bytes:
        return b"".join(self.chunks)


def _png(image: np.ndarray) -> bytes:
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(image).save(out, format="PNG")
    return out.getvalue()


def _glb_bytes(gltf: dict, binary: bytes) -> bytes:
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * ((-len(js)) % 4)
    binary += b"\0" * ((-len(binary)) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return b"".join([
        struct.pack("<III", _GLB_MAGIC, 2, total),
        struct.pack("<II", len(js), _CHUNK_JSON), js,
        struct.pack("<II", len(binary), _CHUNK_BIN), binary,
    ])


@dataclass(frozen=True)
class Animation:
    """A performance for the GLB: morph-target weights and the head's rigid motion over time.

    Attributes
    ----------
    times : ndarray, float, (T,)
        Seconds, increasing.
    weights : ndarray, float, (T, K)
        One row per time, the rig's K shapes.
    rotation : ndarray, float, (T, 4) or None
        Unit quaternions ``(x, y, z, w)`` (glTF's order) of the head, rig to world.
    translation : ndarray, float, (T, 3) or None
        Metres, world (+Y up).
    extras : dict or None
        JSON the animation carries for the application (glTF's ``extras``).
    """

    times: np.ndarray
    weights: np.ndarray
    rotation: np.ndarray | None = None
    translation: np.ndarray | None = None
    extras: dict | None = None


def primitive_vertices(rig: Rig) -> np.ndarray:
    """The rig vertex behind each vertex of the GLB, in file order (a primitive per part,
    each with its sorted vertices): the order an importer that merges the primitives
    (Blender) gives the mesh, and so the order of a point cache that goes with it."""
    return np.concatenate([np.unique(rig.faces[rig.face_part == k]) for k in range(len(rig.part_names))
                           if (rig.face_part == k).any()])


def _add_animation(gltf: dict, bins: _BinBuilder, animation: Animation, K: int) -> None:
    times = np.asarray(animation.times, dtype=np.float32)
    if times.ndim != 1 or len(times) == 0 or (len(times) > 1 and not (np.diff(times) > 0).all()):
        raise UsageError("animation times must be a non-empty, increasing (T,) array")
    weights = np.asarray(animation.weights, dtype=np.float32)
    if weights.shape != (len(times), K):
        raise UsageError(f"animation weights must be (T, {K}) = ({len(times)}, {K}), found {weights.shape}")
    t = bins.add(times, "SCALAR", None, minmax=True)
    samplers = [{"input": t, "output": bins.add(weights.reshape(-1), "SCALAR", None), "interpolation": "LINEAR"}]
    channels = [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
    for path, values, kind in (("rotation", animation.rotation, "VEC4"), ("translation", animation.translation, "VEC3")):
        if values is None:
            continue
        values = np.asarray(values, dtype=np.float32)
        channels.append({"sampler": len(samplers), "target": {"node": 0, "path": path}})
        samplers.append({"input": t, "output": bins.add(values, kind, None), "interpolation": "LINEAR"})
    gltf["animations"] = [{"name": "performance", "samplers": samplers, "channels": channels}]
    if animation.extras:
        gltf["animations"][0]["extras"] = dict(animation.extras)


def rig_to_gltf(rig: Rig, name: str = "physrig_head", animation: Animation | None = None) -> tuple[dict, bytes]:
    """The glTF JSON and binary buffer of ``rig``: one mesh, a primitive per part, and the
    ``animation`` if given.

    Returns
    -------
    gltf : dict
        The glTF document (``buffers[0]`` is the returned binary).
    binary : bytes
    """
    bins = _BinBuilder()
    normals, _ = vertex_normals(rig.neutral, rig.faces)
    paint = face_paint(rig)
    primitives, materials, textures = [], [], {}
    for k, part in enumerate(rig.part_names):
        tris = rig.faces[rig.face_part == k]
        if len(tris) == 0:
            continue
        ids = np.unique(tris)
        local = np.searchsorted(ids, tris).astype(np.uint32)
        attributes = {
            "POSITION": bins.add(rig.neutral[ids].astype(np.float32), "VEC3", _ARRAY_BUFFER, minmax=True),
            "NORMAL": bins.add(normals[ids].astype(np.float32), "VEC3", _ARRAY_BUFFER),
            _VERTEX_ID: bins.add(ids.astype(np.float32), "SCALAR", _ARRAY_BUFFER),
        }
        if paint is not None and not np.allclose(paint[ids], 1.0):  # lips, brows, the mouth's shade
            attributes["COLOR_0"] = bins.add(paint[ids].astype(np.float32), "VEC3", _ARRAY_BUFFER)
        eye = part_role(part) == "eye"
        if eye:  # sclera, iris and pupil, as the renderer draws them
            attributes["TEXCOORD_0"] = bins.add(eye_texcoords(rig.neutral[ids]).astype(np.float32), "VEC2",
                                                _ARRAY_BUFFER)
            if "iris" not in textures:
                textures["iris"] = bins.add_bytes(_png(iris_texture()))
        targets = [
            {"POSITION": bins.add(rig.deltas[i, ids].astype(np.float32), "VEC3", _ARRAY_BUFFER, minmax=True)}
            for i in range(len(rig.names))
        ]
        prim = {
            "attributes": attributes,
            "indices": bins.add(local.reshape(-1), "SCALAR", _ELEMENT_ARRAY_BUFFER),
            "material": len(materials),
            "mode": 4,
            "extras": {"part": part},
        }
        if targets:
            prim["targets"] = targets
        primitives.append(prim)
        color, roughness = part_material(part)
        pbr = {"baseColorFactor": [*color, 1.0], "metallicFactor": 0.0, "roughnessFactor": roughness}
        if eye:
            pbr["baseColorTexture"] = {"index": 0}
        materials.append({"name": part, "pbrMetallicRoughness": pbr})
    mesh = {"name": name, "primitives": primitives, "extras": {"targetNames": list(rig.names)}}
    if rig.embedding is not None:
        mesh["extras"][_LANDMARKS] = _embedding_extras(rig)
    if rig.names:
        mesh["weights"] = [0.0] * len(rig.names)
    extra: dict = {}
    if animation is not None:
        _add_animation(extra, bins, animation, len(rig.names))
    binary = bins.blob()
    gltf = {
        "asset": {"version": "2.0", "generator": "physrig"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [mesh],
        "materials": materials,
        "accessors": bins.accessors,
        "bufferViews": bins.views,
        "buffers": [{"byteLength": len(binary)}],
        **extra,
    }
    if textures:
        gltf["images"] = [{"bufferView": textures["iris"], "mimeType": "image/png", "name": "iris"}]
        gltf["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]
        gltf["textures"] = [{"sampler": 0, "source": 0}]
    return gltf, binary


def _embedding_extras(rig: Rig) -> dict:
    """The landmark embedding as JSON: each landmark's triangle by its three vertex ids
    (face order is not kept by a GLB round trip), its barycentric coordinates and flags."""
    e = rig.embedding
    out = {
        "vertices": rig.faces[e.triangle].tolist(),
        "bary": np.round(e.bary, 9).tolist(),
        "mask": e.mask.astype(bool).tolist(),
    }
    if e.contour is not None:
        out["contour"] = e.contour.astype(bool).tolist()
    return out


def _embedding_from_extras(spec: dict, faces: np.ndarray, source: str) -> LandmarkEmbedding:
    try:
        corners = np.asarray(spec["vertices"], dtype=np.int64).reshape(-1, 3)
        bary = np.asarray(spec["bary"], dtype=np.float64).reshape(-1, 3)
        mask = np.asarray(spec["mask"], dtype=bool)
        contour = np.asarray(spec["contour"], dtype=bool) if "contour" in spec else None
    except (KeyError, TypeError, ValueError) as exc:
        raise MeshFormatError(f"{source}: damaged landmark embedding in the mesh's extras ({exc})") from None
    lookup = {tuple(f): i for i, f in enumerate(faces.tolist())}
    try:
        triangle = np.array([lookup[tuple(c)] for c in corners.tolist()], dtype=np.int64)
    except KeyError:
        raise MeshFormatError(f"{source}: the landmark embedding names a triangle the mesh lacks") from None
    if not (len(bary) == len(mask) == len(triangle)) or (contour is not None and len(contour) != len(mask)):
        raise MeshFormatError(f"{source}: the landmark embedding's arrays differ in length")
    return LandmarkEmbedding(triangle, bary, mask, contour)


def write_glb(path: str | Path, rig: Rig, name: str = "physrig_head", animation: Animation | None = None) -> None:
    """Write ``rig`` as a GLB file with its blendshapes as named morph targets, and the
    ``animation`` if given (atomically)."""
    gltf, binary = rig_to_gltf(rig, name, animation)
    data = _glb_bytes(gltf, binary)
    with atomic_output(path, "GLB file") as tmp:
        tmp.write_bytes(data)


def _parse_glb(data: bytes, source: str) -> tuple[dict, bytes]:
    if len(data) < 20:
        raise MeshFormatError(f"{source}: too short to be a GLB file ({len(data)} bytes)")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC:
        raise MeshFormatError(f"{source}: not a GLB file (bad magic); physrig reads binary glTF (.glb)")
    if version != 2:
        raise MeshFormatError(f"{source}: glTF version {version}; physrig reads glTF 2.0")
    if length > len(data):
        raise MeshFormatError(f"{source}: truncated GLB ({len(data)} of {length} bytes)")
    offset, gltf, binary = 12, None, b""
    while offset + 8 <= length:
        clen, ctype = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8: offset + 8 + clen]
        if len(chunk) != clen:
            raise MeshFormatError(f"{source}: truncated GLB chunk")
        if ctype == _CHUNK_JSON:
            try:
                gltf = json.loads(chunk.decode("utf-8"))
            except (UnicodeDecodeError, RecursionError, json.JSONDecodeError) as exc:
                raise MeshFormatError(f"{source}: the GLB's JSON chunk is invalid ({exc})") from None
        elif ctype == _CHUNK_BIN and not binary:
            binary = chunk
        offset += 8 + clen
    if gltf is None:
        raise MeshFormatError(f"{source}: GLB has no JSON chunk")
    return gltf, binary


def _read_accessor(gltf: dict, binary: bytes, index: int, source: str) -> np.ndarray:
    try:
        acc = gltf["accessors"][index]
        dtype = np.dtype(_DTYPES[acc["componentType"]])
        ncomp = _COMPONENTS[acc["type"]]
        count = int(acc["count"])
        out = np.zeros((count, ncomp), dtype=dtype)
        if "bufferView" in acc:
            view = gltf["bufferViews"][acc["bufferView"]]
            if view.get("buffer", 0) != 0:
                raise MeshFormatError(f"{source}: external buffers are not supported; export a self-contained .glb")
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
            stride = view.get("byteStride") or dtype.itemsize * ncomp
            end = start + stride * (count - 1) + dtype.itemsize * ncomp if count else start
            if end > len(binary) or end - view.get("byteOffset", 0) > view["byteLength"]:
                raise MeshFormatError(f"{source}: accessor {index} runs past its buffer")
            raw = np.frombuffer(binary, dtype=np.uint8, count=end - start, offset=start)
            if count:
                rows = np.lib.stride_tricks.as_strided(raw, shape=(count, dtype.itemsize * ncomp), strides=(stride, 1))
                out = np.ascontiguousarray(rows).view(dtype).reshape(count, ncomp)
        if "sparse" in acc:
            sp = acc["sparse"]
            n = int(sp["count"])
            idx_view = gltf["bufferViews"][sp["indices"]["bufferView"]]
            idx_dtype = np.dtype(_DTYPES[sp["indices"]["componentType"]])
            i0 = idx_view.get("byteOffset", 0) + sp["indices"].get("byteOffset", 0)
            ids = np.frombuffer(binary, dtype=idx_dtype, count=n, offset=i0)
            val_view = gltf["bufferViews"][sp["values"]["bufferView"]]
            v0 = val_view.get("byteOffset", 0) + sp["values"].get("byteOffset", 0)
            vals = np.frombuffer(binary, dtype=dtype, count=n * ncomp, offset=v0).reshape(n, ncomp)
            out = out.copy()
            out[ids] = vals
        return out
    except MeshFormatError:
        raise
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise MeshFormatError(f"{source}: accessor {index} is malformed ({type(exc).__name__}: {exc})") from None


def read_glb(path: str | Path) -> Rig:
    """Read the first mesh of a GLB file, with its morph targets, as a :class:`Rig`.

    All triangle primitives of the mesh are merged; each becomes a part (named by its
    material, or ``extras.part``). Node transforms are not applied: the mesh is read in
    its own space.

    Raises
    ------
    InputNotFoundError, MeshFormatError
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"GLB file not found: {path}")
    source = str(path)
    check_file_size(path)
    gltf, binary = _parse_glb(path.read_bytes(), source)
    check_gltf(gltf, binary, source)
    try:
        with np.errstate(all="ignore"):  # damaged numbers become NaN or out-of-range indices, which Rig refuses
            return _rig_of_glb(gltf, binary, source)
    except PhysrigError:
        raise
    except DATA_ERRORS as exc:
        raise MeshFormatError(f"{source}: malformed ({type(exc).__name__}: {exc}); re-export the model") from None


def _rig_of_glb(gltf: dict, binary: bytes, source: str) -> Rig:
    meshes = gltf.get("meshes") or []
    if not meshes:
        raise MeshFormatError(f"{source}: the GLB holds no mesh")
    mesh = meshes[0]
    names = list((mesh.get("extras") or {}).get("targetNames") or [])
    materials = gltf.get("materials") or []
    Vs, Fs, Ds, parts, face_part, ids_all = [], [], [], [], [], []
    n_targets = None
    offset = 0
    for p, prim in enumerate(mesh.get("primitives") or []):
        if prim.get("mode", 4) != 4 or "POSITION" not in prim.get("attributes", {}):
            continue
        V = _read_accessor(gltf, binary, prim["attributes"]["POSITION"], source).astype(np.float64)
        if "indices" in prim:
            F = _read_accessor(gltf, binary, prim["indices"], source).astype(np.int64).reshape(-1, 3)
        else:
            F = np.arange(len(V), dtype=np.int64).reshape(-1, 3)
        targets = prim.get("targets") or []
        if n_targets is None:
            n_targets = len(targets)
        elif len(targets) != n_targets:
            raise MeshFormatError(
                f"{source}: primitive {p} has {len(targets)} morph targets, the first had {n_targets}"
            )
        D = np.zeros((len(targets), len(V), 3))
        for t, target in enumerate(targets):
            if "POSITION" not in target:
                continue
            d = _read_accessor(gltf, binary, target["POSITION"], source)
            if d.shape != (len(V), 3):
                label = names[t] if t < len(names) else f"#{t}"
                raise MeshFormatError(
                    f"{source}: morph target {label!r} of primitive {p} has {d.shape[0]} positions, "
                    f"the mesh has {len(V)} vertices; re-export the model"
                )
            D[t] = d
        if _VERTEX_ID in prim["attributes"]:
            raw = _read_accessor(gltf, binary, prim["attributes"][_VERTEX_ID], source)[:, 0].astype(np.float64)
            ids = np.rint(raw).astype(np.int64) if np.isfinite(raw).all() and np.abs(raw).max(initial=0) < 2 ** 31 else None
        else:
            ids = None
        part = (prim.get("extras") or {}).get("part")
        if part is None and "material" in prim and prim["material"] < len(materials):
            part = materials[prim["material"]].get("name")
        part = part or f"part{p}"
        if part not in parts:
            parts.append(part)
        Vs.append(V)
        Fs.append(F + offset)
        Ds.append(D)
        face_part.append(np.full(len(F), parts.index(part), dtype=np.int64))
        ids_all.append(ids)
        offset += len(V)
    if not Vs:
        raise MeshFormatError(f"{source}: the GLB's first mesh has no triangle primitives")
    V = np.concatenate(Vs)
    F = np.concatenate(Fs)
    D = np.concatenate(Ds, axis=1)
    if len(names) != D.shape[0]:
        names = names[: D.shape[0]] + [f"target{i}" for i in range(len(names), D.shape[0])]
    if all(i is not None for i in ids_all):
        ids = np.concatenate(ids_all)
        n = int(ids.max()) + 1 if len(ids) else 0
        if ids.min(initial=0) >= 0 and n <= len(ids) and np.array_equal(np.unique(ids), np.arange(n)):
            # Rig order restored; a vertex two parts share was written once per part.
            order = np.empty(n, dtype=np.int64)
            order[ids] = np.arange(len(ids))  # a file position of each rig vertex
            V, D, F = V[order], D[:, order], ids[F]
    embedding = None
    spec = (mesh.get("extras") or {}).get(_LANDMARKS)
    if spec is not None:
        embedding = _embedding_from_extras(spec, F, source)
    return Rig(V, D, names, F, np.concatenate(face_part), parts, embedding)
