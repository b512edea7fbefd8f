"""Tetrahedralization: conforming, positively oriented, no gaps or overlaps, bad input refused."""

import numpy as np
import pytest
import trimesh

from physrig import TetrahedralizationError
from rig._spring import node_masses
from rig._tetra import boundary_faces, enclosed_volume, extrude_shell, fill_closed, tet_volumes


def sphere(radius=0.1, subdivisions=3):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def head_surface(default_rig):
    skin = default_rig.vertices_of_part("skin")
    F = default_rig.faces[default_rig.face_part == default_rig.part_names.index("skin")]
    return default_rig.neutral[skin], np.searchsorted(skin, F)


def test_single_tetrahedron_mass_is_rho_times_volume():
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    m = node_masses(X, np.array([[0, 1, 2, 3]]), density=600.0)
    np.testing.assert_allclose(m, np.full(4, 600.0 / 6 / 4))  # V = 1/6, a quarter each


def test_filled_sphere_conforms_and_weighs_rho_v():
    V, F = sphere()
    mesh = fill_closed(V, F, layers=3)
    vol = tet_volumes(mesh.X, mesh.T)
    assert (vol > 0).all()
    # The surface is the mesh's boundary, unchanged, so the volumes agree to round-off.
    surface_volume = enclosed_volume(V, F)
    np.testing.assert_allclose(vol.sum(), surface_volume, rtol=1e-12)
    mass = node_masses(mesh.X, mesh.T, 1050.0)
    np.testing.assert_allclose(mass.sum(), 1050.0 * surface_volume, rtol=1e-9)
    assert len(boundary_faces(mesh.T)) == len(F)
    # An icosphere of 1,280 triangles holds 99% of the true sphere's volume.
    assert 0.98 < surface_volume / (4 / 3 * np.pi * 0.1 ** 3) < 1.0


def test_head_shell_has_no_inverted_tetrahedra_and_no_gaps(head_surface):
    V, F = head_surface
    for layers in (1, 2):
        mesh = extrude_shell(V, F, thickness=0.01, layers=layers)
        vol = tet_volumes(mesh.X, mesh.T)
        assert (vol > 0).all()
        assert len(mesh.T) == 3 * layers * len(F)
        # No gaps or overlaps: the tets' boundary bounds exactly the tets' volume. A quad
        # split two ways by neighbouring prisms would leave unmatched inner faces.
        np.testing.assert_allclose(enclosed_volume(mesh.X, boundary_faces(mesh.T)), vol.sum(), rtol=1e-9)
        assert len(boundary_faces(mesh.T)) == 2 * len(F) + 2 * layers * 48  # outer, inner, the neck's side wall
        np.testing.assert_allclose(node_masses(mesh.X, mesh.T, 1000.0).sum(), 1000.0 * vol.sum(), rtol=1e-12)
    # Each surface vertex is offset inward by at most the thickness.
    depth = np.linalg.norm(mesh.X[-len(V):] - V, axis=1)
    assert depth.max() <= 0.01 + 1e-12 and np.median(depth) > 0.009


def test_open_surface_cannot_be_filled(head_surface):
    with pytest.raises(TetrahedralizationError, match="not closed"):
        fill_closed(*head_surface)


def test_non_manifold_surface_is_refused():
    V, F = sphere(subdivisions=1)
    fin = np.vstack([V, [[0.3, 0.3, 0.3]]])
    F2 = np.vstack([F, [[F[0, 0], F[0, 1], len(V)]]])  # a third triangle on one edge
    with pytest.raises(TetrahedralizationError, match="non-manifold"):
        fill_closed(fin, F2)


def test_self_intersecting_surface_is_refused():
    V1, F1 = sphere(0.1, 2)
    V2, F2 = sphere(0.1, 2)
    V = np.vstack([V1, V2 + [0.05, 0, 0]])  # two overlapping spheres as one "closed" mesh
    F = np.vstack([F1, F2 + len(V1)])
    with pytest.raises(TetrahedralizationError, match="intersects itself"):
        fill_closed(V, F)


def test_inward_oriented_surface_is_refused():
    V, F = sphere()
    with pytest.raises(TetrahedralizationError, match="oriented inward"):
        fill_closed(V, F[:, ::-1])


def test_non_star_shaped_body_is_refused():
    torus = trimesh.creation.torus(major_radius=0.1, minor_radius=0.03)
    with pytest.raises(TetrahedralizationError, match="star-shaped"):
        fill_closed(np.asarray(torus.vertices), np.asarray(torus.faces, dtype=np.int64), layers=1, thickness=0.01)


def test_unique_rows_is_numpys_unique_over_rows():
    # The edge and face bookkeeping's fast path must return exactly what np.unique(axis=0)
    # does: the rows in lexicographic order, the inverse and the counts.
    from rig._mesh import unique_rows

    rng = np.random.default_rng(3)
    for columns, high in ((2, 40), (3, 12), (2, 3_000_000)):
        a = rng.integers(0, high, (4000, columns))
        rows, inverse, counts = np.unique(a, axis=0, return_inverse=True, return_counts=True)
        fast_rows, fast_inverse, fast_counts = unique_rows(a, return_inverse=True, return_counts=True)
        np.testing.assert_array_equal(fast_rows, rows)
        np.testing.assert_array_equal(fast_inverse, inverse.ravel())
        np.testing.assert_array_equal(fast_counts, counts)
        np.testing.assert_array_equal(unique_rows(a), rows)
