"""The neck's clean edge (render._trim): clipping checked analytically, the cut's place on
the default head and where none is made."""

import math

import numpy as np

from render._trim import NECK_CLEARANCE, clip_below, neck_cut
from rig import boundary_loops, icosphere


def _area(P, F):
    return 0.5 * np.linalg.norm(np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]), axis=1).sum()


def test_clipped_sphere_keeps_the_cap_archimedes_gives():
    # A unit sphere cut at y = c keeps a cap of area 2 pi (1 - c); a fine icosphere's
    # clipped triangles hold it within 0.5% (the polyhedron's own area error), and every
    # new vertex lies on the plane.
    V, F = icosphere(5)
    for c in (-0.6, 0.0, 0.37):
        a, b, t, local = clip_below(V, F, c)
        P = V[a] + t[:, None] * (V[b] - V[a])
        assert P[:, 1].min() >= c - 1e-12
        assert abs(_area(P, local) / (2 * math.pi * (1 - c)) - 1) < 0.005
        new = a != b
        assert np.allclose(P[new, 1], c, atol=1e-12)
        # Winding kept: the clipped surface's normals still point outward.
        n = np.cross(P[local[:, 1]] - P[local[:, 0]], P[local[:, 2]] - P[local[:, 0]])
        centres = P[local].mean(axis=1)
        assert ((n * centres).sum(axis=1) > 0).all()


def test_default_heads_neck_is_cut_just_above_its_ragged_end(default_rig):
    V, F = default_rig.neutral, default_rig.faces
    skin = F[default_rig.face_part == default_rig.part_names.index("skin")]
    (loop,) = boundary_loops(skin)
    cut = neck_cut(V, F)
    assert cut is not None
    assert V[loop, 1].max() < cut <= V[loop, 1].max() + NECK_CLEARANCE + 1e-5
    a, b, t, local = clip_below(V, skin, cut)
    P = V[a] + t[:, None] * (V[b] - V[a])
    (edge,) = boundary_loops(local)  # one clean edge, every point of it on the plane
    assert np.allclose(P[edge, 1], cut, atol=1e-12)


def test_no_cut_for_a_closed_mesh_or_a_face_mask(tmp_path):
    from physrig.paths import face_model_dir
    from tracking import canonical_face

    V, F = icosphere(3)
    assert neck_cut(V, F) is None
    V, F = canonical_face(face_model_dir())
    assert neck_cut(V, F) is None
