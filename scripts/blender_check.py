"""Import physrig's exports into Blender and report what it sees (run inside Blender).

    blender -b --factory-startup --python scripts/blender_check.py -- anim.glb [anim.pc2]

Imports the GLB with Blender's own glTF importer, then prints one JSON line: the meshes,
their vertex counts, shape keys (names and count), the actions and their frame range,
the animated shape-key values at a few frames; and with a PC2, adds a Mesh Cache
modifier reading it and compares the evaluated vertex count and first-frame positions
with the mesh's own.
"""

import json
import sys

import bpy
import numpy

# Debian's Blender 3.4 importer still says np.bool, which numpy 1.24 (Debian's) removed.
if not hasattr(numpy, "bool"):
    numpy.bool = bool

args = sys.argv[sys.argv.index("--") + 1:]
glb = args[0]
pc2 = args[1] if len(args) > 1 else None
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
out = {"blender": bpy.app.version_string, "objects": []}
for obj in bpy.data.objects:
    if obj.type != "MESH":
        continue
    mesh = obj.data
    keys = mesh.shape_keys.key_blocks if mesh.shape_keys else []
    entry = {"name": obj.name, "vertices": len(mesh.vertices), "shape_keys": len(keys) - 1 if keys else 0,
             "first_keys": [k.name for k in keys][1:6]}
    action = mesh.shape_keys.animation_data.action if mesh.shape_keys and mesh.shape_keys.animation_data else None
    entry["shape_key_action"] = None if action is None else {"name": action.name, "fcurves": len(action.fcurves),
                                                             "frame_range": list(action.frame_range)}
    if action is not None:
        jaw = keys.get("jawOpen")
        values = []
        for frame in (1, int(action.frame_range[1] // 2), int(action.frame_range[1])):
            bpy.context.scene.frame_set(frame)
            values.append(round(jaw.value, 4) if jaw else None)
        entry["jawOpen_at_frames"] = values
    obj_action = obj.animation_data.action if obj.animation_data else None
    entry["object_action"] = None if obj_action is None else {"fcurves": len(obj_action.fcurves),
                                                              "paths": sorted({f.data_path for f in obj_action.fcurves})}
    if pc2:
        mod = obj.modifiers.new("physrig", "MESH_CACHE")
        mod.cache_format = "PC2"
        mod.filepath = pc2
        bpy.context.scene.frame_set(1)
        deps = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(deps).to_mesh()
        entry["pc2_vertices"] = len(evaluated.vertices)
        entry["pc2_first_vertex"] = [round(c, 5) for c in evaluated.vertices[0].co]
        entry["mesh_first_vertex"] = [round(c, 5) for c in mesh.vertices[0].co]
        obj.evaluated_get(deps).to_mesh_clear()
    out["objects"].append(entry)
print("PHYSRIG_CHECK " + json.dumps(out))
