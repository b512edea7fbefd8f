"""Import physrig's exports into Blender as a user would, and report what Blender plays.

    blender -b --factory-startup --python scripts/blender_check.py -- anim.glb [--pc2 anim.pc2] [--frames 1 200 400]

Imports with ``scripts/physrig_blender.py`` (the scene's frame rate and range set, a Mesh
Cache modifier for the PC2), then prints one JSON line: the scene's fps and frame range,
the mesh, its shape keys, their action's frame range and values at the frames asked for; and with
a PC2, for each of the modifier's FRAME and TIME modes, how far the evaluated mesh is from
the PC2's sample k at each scene frame k asked for (metres, the largest over the vertices).
"""

import argparse
import json
import struct
import sys
from pathlib import Path

import bpy
import numpy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from physrig_blender import configure_mesh_cache, import_physrig  # noqa: E402


def read_pc2(path):
    data = Path(path).read_bytes()
    sig, version, points, start, sampling, samples = struct.unpack_from("<12siiffi", data)
    body = numpy.frombuffer(data, dtype="<f4", offset=32).reshape(samples, points, 3)
    return body, start, sampling


def evaluated_positions(obj):
    deps = bpy.context.evaluated_depsgraph_get()
    mesh = obj.evaluated_get(deps).to_mesh()
    co = numpy.array([v.co[:] for v in mesh.vertices])
    obj.evaluated_get(deps).to_mesh_clear()
    return co


ap = argparse.ArgumentParser()
ap.add_argument("glb")
ap.add_argument("--pc2", default=None)
ap.add_argument("--frames", type=int, nargs="*", default=[1, 200, 400])
args = ap.parse_args(sys.argv[sys.argv.index("--") + 1:])
bpy.ops.wm.read_factory_settings(use_empty=True)
obj = import_physrig(args.glb, args.pc2)
scene = bpy.context.scene
mesh = obj.data
keys = mesh.shape_keys.key_blocks if mesh.shape_keys else []
action = mesh.shape_keys.animation_data.action if mesh.shape_keys and mesh.shape_keys.animation_data else None
out = {"blender": bpy.app.version_string, "fps": scene.render.fps, "fps_base": scene.render.fps_base,
       "frame_range": [scene.frame_start, scene.frame_end], "vertices": len(mesh.vertices),
       "shape_keys": len(keys) - 1 if keys else 0,
       "shape_key_action_range": list(action.frame_range) if action else None}
if keys:  # each shape key's value at the frames asked for
    values = {}
    for frame in args.frames:
        scene.frame_set(frame)
        values[frame] = {k.name: k.value for k in list(keys)[1:]}
    out["shape_key_values"] = values
if args.pc2:
    samples, start, sampling = read_pc2(args.pc2)
    out["pc2"] = {"samples": len(samples), "start": start, "sampling": sampling}
    modifier = obj.modifiers["physrig physics"]
    for mode in ("FRAME", "TIME"):
        configure_mesh_cache(modifier, scene, mode)
        errors = {}
        for frame in args.frames:
            scene.frame_set(frame)
            errors[frame] = float(numpy.abs(evaluated_positions(obj) - samples[frame]).max())
        out["pc2"][mode] = errors
print("PHYSRIG_CHECK " + json.dumps(out))
