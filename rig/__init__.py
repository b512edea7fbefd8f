"""Rig: meshes, blendshape rigs, their files (npz, OBJ, GLB), and the default head."""

from rig._closest import closest_points
from rig._cloning import CloneOptions, CloneResult, SurfaceMap, clone_rig
from rig._fit import FitOptions, FrameFit, SubspaceFitter, bounded_qp
from rig._gltf import Animation, primitive_vertices, read_glb, rig_to_gltf, write_glb
from rig._makehuman import build_head_rig, parse_target
from rig._physics import PhysicsLayer
from rig._physrig import PhysicalRigging, beta_map
from rig._mesh import Mesh, VertexNormals, boundary_loops, face_normals, triangulate, vertex_normals
from rig._obj import ObjData, parse_obj, read_obj
from rig._secondary import SecondaryMotion, face_boundary
from rig._shapes import belly, icosphere
from rig._solve import (
    OnlineSolver,
    Performance,
    calibrate,
    estimate_focal,
    intrinsics,
    least_expressive,
    observable_shapes,
    solve_track,
)
from rig._spring import SpringIntegrator, SpringModel, SpringState, build_spring_model, node_masses
from rig._tetra import TetMesh, boundary_faces, enclosed_volume, extrude_shell, fill_closed, is_closed, tet_edges, tet_volumes
from rig._files import check_rig_output, load_performance, load_rig, save_performance, save_rig
from rig._rig import LandmarkEmbedding, Rig, arkit_names, part_material

__all__ = [
    "Animation",
    "arkit_names",
    "belly",
    "beta_map",
    "boundary_faces",
    "boundary_loops",
    "bounded_qp",
    "build_head_rig",
    "build_spring_model",
    "calibrate",
    "check_rig_output",
    "clone_rig",
    "CloneOptions",
    "CloneResult",
    "closest_points",
    "enclosed_volume",
    "estimate_focal",
    "extrude_shell",
    "face_boundary",
    "face_normals",
    "fill_closed",
    "FitOptions",
    "FrameFit",
    "icosphere",
    "intrinsics",
    "is_closed",
    "LandmarkEmbedding",
    "least_expressive",
    "load_performance",
    "load_rig",
    "Mesh",
    "node_masses",
    "ObjData",
    "observable_shapes",
    "OnlineSolver",
    "parse_obj",
    "parse_target",
    "part_material",
    "Performance",
    "PhysicalRigging",
    "PhysicsLayer",
    "primitive_vertices",
    "read_glb",
    "read_obj",
    "Rig",
    "rig_to_gltf",
    "save_performance",
    "save_rig",
    "SecondaryMotion",
    "solve_track",
    "SpringIntegrator",
    "SpringModel",
    "SpringState",
    "SubspaceFitter",
    "SurfaceMap",
    "tet_edges",
    "tet_volumes",
    "TetMesh",
    "triangulate",
    "vertex_normals",
    "VertexNormals",
    "write_glb",
]
