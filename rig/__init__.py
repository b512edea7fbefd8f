"""Rig: meshes, blendshape rigs and their files, the default head, solving a performance,
expression cloning, the spring mesh and the physical-rigging energy.

Rooms: ``_mesh``, ``_obj``, ``_gltf``, ``_npz`` and ``_files`` (meshes and their formats;
``load_rig``/``save_rig`` by suffix); ``_rig`` (the rig and its landmark embedding);
``_makehuman`` (the default head); ``_fit`` and ``_solve`` (landmarks to pose and weights);
``_warp``, ``_correspondence``, ``_transfer`` and ``_cloning`` (expression cloning);
``_tetra``, ``_spring``, ``_secondary``, ``_physrig``, ``_physics`` and ``_physics_file`` (the physics);
``_closest`` and ``_shapes`` (closest points, built-in shapes); ``_paint`` (lips and brows).
"""

from rig._closest import closest_points
from rig._cloning import CloneOptions, CloneResult, clone_rig
from rig._corrections import correction_table_bytes
from rig._correspondence import SurfaceMap
from rig._files import check_rig_output, load_performance, load_rig, save_performance, save_rig
from rig._fit import FitOptions, FrameFit, SubspaceFitter, bounded_qp, fit_options
from rig._gaze import eye_rotations, gaze
from rig._gltf import Animation, primitive_vertices, read_glb, rig_to_gltf, write_glb
from rig._makehuman import build_head_rig, parse_target
from rig._mesh import Mesh, VertexNormals, boundary_loops, face_normals, triangulate, vertex_normals
from rig._obj import ObjData, parse_obj, read_obj
from rig._online import OnlineSolver
from rig._paint import eye_texcoords, face_paint, iris_texture
from rig._modes import natural, tune
from rig._physics import PhysicsLayer
from rig._physics_file import PhysicsSettings, read_physics, settings_from_json, write_physics
from rig._physrig import PhysicalRigging, beta_map
from rig._rig import ROLES, LandmarkEmbedding, Rig, arkit_names, mirror_index, part_material, part_role
from rig._secondary import SecondaryMotion, face_boundary, paint_boundary
from rig._shapes import belly, icosphere
from rig._solve import (
    SOLVER_REVISION,
    Performance,
    calibrate,
    estimate_focal,
    intrinsics,
    least_expressive,
    observable_shapes,
    solve_track,
)
from rig._integrator import SpringIntegrator
from rig._lips import inner_lips_on_their_lips
from rig._spring import SpringModel, SpringState, build_spring_model, fem_weights, node_masses
from rig._tetra import (
    TetMesh,
    boundary_faces,
    enclosed_volume,
    extrude_shell,
    fill_closed,
    is_closed,
    tet_edges,
    tet_volumes,
)

__all__ = [
    "ROLES",
    "SOLVER_REVISION",
    "Animation",
    "CloneOptions",
    "CloneResult",
    "FitOptions",
    "fit_options",
    "FrameFit",
    "LandmarkEmbedding",
    "Mesh",
    "ObjData",
    "OnlineSolver",
    "Performance",
    "PhysicalRigging",
    "PhysicsLayer",
    "PhysicsSettings",
    "read_physics",
    "settings_from_json",
    "write_physics",
    "Rig",
    "SecondaryMotion",
    "paint_boundary",
    "SpringIntegrator",
    "SpringModel",
    "SpringState",
    "SubspaceFitter",
    "SurfaceMap",
    "TetMesh",
    "VertexNormals",
    "arkit_names",
    "mirror_index",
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
    "closest_points",
    "correction_table_bytes",
    "enclosed_volume",
    "eye_texcoords",
    "face_paint",
    "inner_lips_on_their_lips",
    "iris_texture",
    "estimate_focal",
    "eye_rotations",
    "extrude_shell",
    "face_boundary",
    "face_normals",
    "fem_weights",
    "fill_closed",
    "gaze",
    "icosphere",
    "intrinsics",
    "is_closed",
    "least_expressive",
    "load_performance",
    "load_rig",
    "natural",
    "node_masses",
    "observable_shapes",
    "parse_obj",
    "parse_target",
    "part_material",
    "part_role",
    "primitive_vertices",
    "read_glb",
    "read_obj",
    "rig_to_gltf",
    "save_performance",
    "save_rig",
    "solve_track",
    "tet_edges",
    "tet_volumes",
    "triangulate",
    "tune",
    "vertex_normals",
    "write_glb",
]
