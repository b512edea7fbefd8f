"""The structure of a glTF file checked before it is read: every section physrig reads is
of the type the glTF 2.0 schema gives it, every index in range, every accessor within
its buffer view and the binary chunk (so no count makes an allocation the file cannot
back), and no external buffer (a URI is never opened)."""

from __future__ import annotations

from physrig import MeshFormatError

_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def _index(value, length: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < length


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def check_gltf(gltf, binary: bytes, source: str) -> None:
    """Raise :class:`MeshFormatError` naming the first part of ``gltf`` (the JSON chunk) that
    breaks the schema or points outside the ``binary`` chunk."""
    def bad(problem: str) -> MeshFormatError:
        return MeshFormatError(f"{source}: {problem}; re-export the model as glTF 2.0 binary (.glb)")

    if not isinstance(gltf, dict):
        raise bad(f"the JSON chunk is a {type(gltf).__name__}, not an object")
    sections = {}
    for key in ("meshes", "accessors", "bufferViews", "buffers", "materials"):
        value = gltf.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise bad(f"'{key}' is not a list of objects")
        sections[key] = value
    buffers, views, accessors = sections["buffers"], sections["bufferViews"], sections["accessors"]
    for i, buffer in enumerate(buffers):
        if "uri" in buffer:
            raise MeshFormatError(f"{source}: buffer {i} is an external file ({str(buffer['uri'])[:60]!r}); physrig "
                                  "reads only self-contained .glb files and opens no other file: export with the "
                                  "buffers embedded")
    for i, view in enumerate(views):
        start, length = view.get("byteOffset", 0), view.get("byteLength")
        if not (_index(view.get("buffer"), max(len(buffers), 1)) and _count(start) and _count(length)
                and start + length <= len(binary) and (view.get("byteStride") is None or
                                                       (_count(view["byteStride"]) and view["byteStride"] >= 1))):
            raise bad(f"buffer view {i} is malformed or runs past the binary chunk ({len(binary)} bytes)")
    for i, acc in enumerate(accessors):
        kind, ctype, count = acc.get("type"), acc.get("componentType"), acc.get("count")
        if not (isinstance(kind, str) and kind in _TYPE_SIZES and _count(ctype) and ctype in _COMPONENT_BYTES
                and _count(count) and _count(acc.get("byteOffset", 0))):
            raise bad(f"accessor {i} has no valid type, componentType and count")
        if "bufferView" in acc:
            if not _index(acc["bufferView"], len(views)):
                raise bad(f"accessor {i} names buffer view {acc['bufferView']!r} of {len(views)}")
            view = views[acc["bufferView"]]
            element = _COMPONENT_BYTES[ctype] * _TYPE_SIZES[kind]
            stride = view.get("byteStride") or element
            need = acc.get("byteOffset", 0) + (stride * (count - 1) + element if count else 0)
            if need > view["byteLength"]:
                raise bad(f"accessor {i} needs {need} bytes, its buffer view holds {view['byteLength']}")
        elif count > 16 * len(binary) + 65536:  # zeros (or sparse values) the file cannot plausibly mean
            raise bad(f"accessor {i} has {count} elements with no data behind them")
        if "sparse" in acc:
            sp = acc["sparse"]
            if not (isinstance(sp, dict) and _count(sp.get("count")) and sp["count"] <= count
                    and all(isinstance(sp.get(k), dict) and _index(sp[k].get("bufferView"), len(views))
                            for k in ("indices", "values"))):
                raise bad(f"accessor {i}'s sparse part is malformed")
    for m, mesh in enumerate(sections["meshes"]):
        prims = mesh.get("primitives", [])
        if not isinstance(prims, list) or not all(isinstance(p, dict) for p in prims):
            raise bad(f"mesh {m}'s primitives are not a list of objects")
        if not isinstance(mesh.get("extras", {}), dict):
            raise bad(f"mesh {m}'s extras are not an object")
        for p, prim in enumerate(prims):
            attributes, targets = prim.get("attributes", {}), prim.get("targets", [])
            if not isinstance(attributes, dict) or not isinstance(targets, list) \
                    or not all(isinstance(t, dict) for t in targets) or not isinstance(prim.get("extras", {}), dict):
                raise bad(f"primitive {p} of mesh {m} is malformed (attributes, targets or extras)")
            refs = list(attributes.values()) + [v for t in targets for v in t.values()]
            refs += [prim["indices"]] if "indices" in prim else []
            if not all(_index(r, len(accessors)) for r in refs):
                raise bad(f"primitive {p} of mesh {m} names an accessor that is not there")
            if "material" in prim and not _index(prim["material"], len(sections["materials"])):
                raise bad(f"primitive {p} of mesh {m} names material {prim['material']!r} of {len(sections['materials'])}")
            if not _count(prim.get("mode", 4)):
                raise bad(f"primitive {p} of mesh {m} has mode {prim.get('mode')!r}")
