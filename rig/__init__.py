"""Rig: meshes, blendshape rigs, their files (npz, OBJ, GLB), and the default head."""

from rig._gltf import read_glb, rig_to_gltf, write_glb
from rig._makehuman import build_head_rig, parse_target
from rig._mesh import Mesh, boundary_loops, face_normals, triangulate, vertex_normals
from rig._obj import ObjData, parse_obj, read_obj
from rig._rig import LandmarkEmbedding, Rig, arkit_names, load_rig, part_material, save_rig

__all__ = [
    "Mesh",
    "ObjData",
    "Rig",
    "LandmarkEmbedding",
    "arkit_names",
    "boundary_loops",
    "build_head_rig",
    "face_normals",
    "load_rig",
    "parse_obj",
    "parse_target",
    "part_material",
    "read_glb",
    "read_obj",
    "rig_to_gltf",
    "save_rig",
    "triangulate",
    "vertex_normals",
    "write_glb",
]
