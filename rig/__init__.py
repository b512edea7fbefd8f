"""Rig: meshes, blendshape rigs, their files (npz, OBJ, GLB), and the default head."""

from rig._closest import closest_points
from rig._cloning import CloneOptions, CloneResult, SurfaceMap, clone_rig
from rig._fit import FitOptions, FrameFit, SubspaceFitter, bounded_qp
from rig._gltf import Animation, primitive_vertices, read_glb, rig_to_gltf, write_glb
from rig._makehuman import build_head_rig, parse_target
from rig._physrig import PhysicalRigging, beta_map
from rig._mesh import Mesh, VertexNormals, boundary_loops, face_normals, triangulate, vertex_normals
from rig._obj import ObjData, parse_obj, read_obj
from rig._secondary import SecondaryMotion, face_boundary
from rig._shapes import belly, icosphere
from rig._spring import SpringIntegrator, SpringModel, SpringState, build_spring_model, node_masses
from rig._tetra import TetMesh, boundary_faces, enclosed_volume, extrude_shell, fill_closed, is_closed, tet_edges, tet_volumes
from rig._files import check_rig_output, load_rig, save_rig
from rig._rig import LandmarkEmbedding, Rig, arkit_names, part_material

__all__ = [
    "Animation",
    "primitive_vertices",
    "PhysicalRigging",
    "beta_map",
    "CloneOptions",
    "CloneResult",
    "SurfaceMap",
    "clone_rig",
    "FitOptions",
    "FrameFit",
    "SubspaceFitter",
    "bounded_qp",
    "SecondaryMotion",
    "SpringIntegrator",
    "SpringModel",
    "SpringState",
    "TetMesh",
    "boundary_faces",
    "closest_points",
    "build_spring_model",
    "enclosed_volume",
    "extrude_shell",
    "face_boundary",
    "fill_closed",
    "icosphere",
    "is_closed",
    "node_masses",
    "tet_edges",
    "tet_volumes",
    "Mesh",
    "ObjData",
    "Rig",
    "LandmarkEmbedding",
    "arkit_names",
    "belly",
    "boundary_loops",
    "build_head_rig",
    "face_normals",
    "check_rig_output",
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
    "VertexNormals",
    "write_glb",
]
