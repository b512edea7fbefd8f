"""Import a physrig animation into Blender with its scene set: a Blender add-on and a script.

    blender --python scripts/physrig_blender.py -- anim.glb [--pc2 anim.pc2] [--time-mode FRAME|TIME] [--save scene.blend]

or install this file as an add-on (Edit > Preferences > Add-ons > Install) and use
File > Import > physrig animation (.glb); a ``.pc2`` of the same name beside the GLB is
found by itself.

What it does, in order: sets the scene's frame rate to the video's (from the GLB's
animation extras, ``physrig: {fps, frames}``; 23.976 and 29.97 as 24 and 30 with
``fps_base`` 1.001), so that Blender's glTF importer keys the video's frame k at scene
frame k; imports the GLB (the character, its 52 shape keys, their animation and the
head's); sets the frame range to the video's, 0 to frames - 1; and with a PC2, adds a Mesh
Cache modifier that plays its sample k at scene frame k. In FRAME mode that is a frame
scale of 1; in TIME mode Blender's PC2 reader divides the scene time by the frame rate
twice (``((time / fps) - start) / sampling``, ``time`` already in seconds), so the frame
scale is fps² there.
"""

import json
import struct
import sys
from pathlib import Path

import bpy

bl_info = {
    "name": "physrig animation",
    "author": "physrig",
    "version": (1, 0, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > physrig animation (.glb)",
    "description": "Import a physrig GLB (and its PC2 point cache) with the scene's frame rate and range set",
    "category": "Import-Export",
}


def glb_json(path) -> dict:
    """The JSON chunk of a GLB file."""
    data = Path(path).read_bytes()
    magic, version, _ = struct.unpack_from("<III", data, 0)
    length, kind = struct.unpack_from("<II", data, 12)
    if magic != 0x46546C67 or version != 2 or kind != 0x4E4F534A:
        raise ValueError(f"{path} is not a glTF 2.0 binary file")
    return json.loads(data[20:20 + length].decode("utf-8"))


def animation_timing(gltf: dict) -> tuple[float, int]:
    """The video's frame rate and frame count that physrig wrote with the animation."""
    for animation in gltf.get("animations", []):
        info = (animation.get("extras") or {}).get("physrig")
        if info:
            return float(info["fps"]), int(info["frames"])
    raise ValueError("the GLB's animation does not say its frame rate (write it with physrig animate --glb)")


def set_frame_rate(scene, fps: float) -> None:
    """``scene.render.fps`` and ``fps_base`` for ``fps`` (an NTSC rate as N / 1.001)."""
    whole = round(fps)
    scene.render.fps = int(whole)
    scene.render.fps_base = whole / fps


def configure_mesh_cache(modifier, scene, time_mode: str = "FRAME") -> None:
    """Make ``modifier`` play sample k of a physrig PC2 (start 0, one frame a sample) at scene
    frame k. FRAME mode follows the scene's frame. In TIME mode Blender's PC2 reader takes
    ``((time / fps) - start) / sampling`` of a ``time`` already in seconds (and the frame
    scale that could undo it stops at 100), so the modifier reads a custom time that a
    driver keeps at ``frame * fps``."""
    obj = modifier.id_data
    path = f'modifiers["{modifier.name}"].eval_time'
    obj.driver_remove(path)
    modifier.cache_format = "PC2"
    modifier.time_mode = time_mode
    modifier.frame_start, modifier.frame_scale = 0.0, 1.0
    if time_mode == "FRAME":
        modifier.play_mode = "SCENE"
        return
    modifier.play_mode = "CUSTOM"
    driver = obj.driver_add(path).driver
    driver.type = "SCRIPTED"
    driver.expression = f"frame * {scene.render.fps / scene.render.fps_base!r}"  # a simple expression: no Python needed


def _retime(actions, factor: float) -> None:
    """Every key of ``actions`` (and its handles) at ``factor`` times its frame."""
    for action in actions:
        for fcurve in action.fcurves:
            for key in fcurve.keyframe_points:
                key.co.x *= factor
                key.handle_left.x *= factor
                key.handle_right.x *= factor
            fcurve.update()


def import_physrig(glb, pc2=None, time_mode: str = "FRAME"):
    """Import ``glb`` (and ``pc2``) into the current scene; returns the character's mesh object."""
    import numpy

    if not hasattr(numpy, "bool"):  # Blender 3.4's glTF importer says np.bool, which numpy 1.24 removed
        numpy.bool = bool
    scene = bpy.context.scene
    fps, frames = animation_timing(glb_json(glb))
    set_frame_rate(scene, fps)
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=str(glb))
    meshes = [o for o in bpy.data.objects if o not in before and o.type == "MESH"]
    if not meshes:
        raise ValueError(f"{glb} holds no mesh")
    if scene.render.fps_base != 1.0:  # the importer keys time t at t * fps, not at t * fps / fps_base
        new = [o for o in bpy.data.objects if o not in before]
        datas = [o for o in new] + [o.data.shape_keys for o in new if o.type == "MESH" and o.data.shape_keys]
        _retime({d.animation_data.action for d in datas if d.animation_data and d.animation_data.action},
                1.0 / scene.render.fps_base)
    scene.frame_start, scene.frame_end = 0, max(frames - 1, 0)
    scene.frame_set(0)
    obj = meshes[0]
    if pc2 is not None:
        modifier = obj.modifiers.new("physrig physics", "MESH_CACHE")
        modifier.filepath = str(pc2)
        configure_mesh_cache(modifier, scene, time_mode)
    return obj


class ImportPhysrig(bpy.types.Operator):
    """Import a physrig animation (GLB, and the PC2 beside it) with the scene's frame rate and range"""

    bl_idname = "import_scene.physrig"
    bl_label = "Import physrig animation"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")
    filter_glob: bpy.props.StringProperty(default="*.glb", options={"HIDDEN"})

    def execute(self, context):
        glb = Path(self.filepath)
        pc2 = glb.with_suffix(".pc2")
        try:
            import_physrig(glb, pc2 if pc2.is_file() else None)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}


def _menu(self, context):
    self.layout.operator(ImportPhysrig.bl_idname, text="physrig animation (.glb)")


def register():
    bpy.utils.register_class(ImportPhysrig)
    bpy.types.TOPBAR_MT_file_import.append(_menu)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_menu)
    bpy.utils.unregister_class(ImportPhysrig)


def _main(argv) -> None:
    import argparse

    ap = argparse.ArgumentParser(prog="blender --python scripts/physrig_blender.py --",
                                 description="Import a physrig GLB (and PC2) with the scene set.")
    ap.add_argument("glb")
    ap.add_argument("--pc2", default=None)
    ap.add_argument("--time-mode", choices=("FRAME", "TIME"), default="FRAME")
    ap.add_argument("--save", default=None, help="save the scene as this .blend")
    args = ap.parse_args(argv)
    import_physrig(args.glb, args.pc2, args.time_mode)
    if args.save:
        bpy.ops.wm.save_as_mainfile(filepath=args.save)


if __name__ == "__main__" and "--" in sys.argv:
    _main(sys.argv[sys.argv.index("--") + 1:])
