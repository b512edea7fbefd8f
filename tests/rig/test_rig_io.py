"""Rig files (npz), OBJ reading, GLB with morph targets, and mesh normals."""

import json
import struct

import numpy as np
import pytest

from physrig import InputNotFoundError, MeshFormatError, RigFormatError, UnknownExpressionError
from rig import Rig, VertexNormals, load_rig, parse_obj, read_glb, rig_to_gltf, save_rig, vertex_normals, write_glb


def tetra_rig() -> Rig:
    """A tetrahedron with two shapes, in two parts: a tiny rig whose every number is known."""
    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) * 0.1
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    D = np.zeros((2, 4, 3))
    D[0, 3] = (0.0, 0.0, 0.01)
    D[1, 1] = (0.003, -0.002, 0.001)
    return Rig(V, D, ["up", "side"], F, np.array([0, 0, 1, 1]), ["skin", "eye_left"])


def test_evaluate_is_linear_in_the_weights():
    rig = tetra_rig()
    np.testing.assert_allclose(rig.evaluate([0.0, 0.0]), rig.neutral)
    np.testing.assert_allclose(rig.evaluate([0.5, 2.0]), rig.neutral + 0.5 * rig.deltas[0] + 2.0 * rig.deltas[1])
    batch = rig.evaluate(np.array([[1.0, 0.0], [0.0, 1.0]]))
    assert batch.shape == (2, 4, 3)
    np.testing.assert_allclose(batch[1], rig.neutral + rig.deltas[1])


def test_unknown_expression_is_named():
    with pytest.raises(UnknownExpressionError, match="'smile'.*up, side"):
        tetra_rig().index("smile")


def test_npz_round_trip_is_exact(tmp_path):
    rig = tetra_rig()
    save_rig(tmp_path / "r.npz", rig)
    back = load_rig(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.neutral, rig.neutral)
    np.testing.assert_array_equal(back.deltas, rig.deltas)
    np.testing.assert_array_equal(back.faces, rig.faces)
    np.testing.assert_array_equal(back.face_part, rig.face_part)
    assert back.names == rig.names and back.part_names == rig.part_names
    assert list(tmp_path.iterdir()) == [tmp_path / "r.npz"]  # no temporary file left
    with np.load(tmp_path / "r.npz", allow_pickle=False) as z:  # plain arrays only
        assert set(z.files) >= {"neutral", "deltas", "names", "faces"}


def test_missing_and_corrupt_rig_files(tmp_path):
    with pytest.raises(InputNotFoundError, match="not found"):
        load_rig(tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(RigFormatError, match="cannot read rig file"):
        load_rig(bad)
    save_rig(tmp_path / "ok.npz", tetra_rig())
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes((tmp_path / "ok.npz").read_bytes()[:300])
    with pytest.raises(RigFormatError):
        load_rig(truncated)


def test_a_damaged_landmark_model_in_a_rig_file_is_refused(tmp_path):
    from dataclasses import replace

    from rig import LandmarkEmbedding

    rig = tetra_rig()
    L = 3
    embedding = LandmarkEmbedding(np.zeros(L, np.int64), np.full((L, 3), 1 / 3), np.ones(L, bool),
                                  view_yaw=np.array([-20.0, 0.0, 20.0]), view_pitch=np.array([-10.0, 10.0]),
                                  view_offsets=np.zeros((3, 2, L, 3)),
                                  view_scores=np.arange(6.0).reshape(3, 2, 1))
    save_rig(tmp_path / "r.npz", replace(rig, embedding=embedding))
    with np.load(tmp_path / "r.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    back = load_rig(tmp_path / "r.npz").embedding
    np.testing.assert_array_equal(back.view_offsets, embedding.view_offsets)
    np.testing.assert_array_equal(back.view_scores, embedding.view_scores)
    bad = dict(arrays, landmark_view_offsets=np.zeros((3, 3, L, 3)))  # a grid of 3 x 2 directions, offsets for 3 x 3
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(RigFormatError, match="cannot read rig file.*view grid is damaged"):
        load_rig(tmp_path / "bad.npz")
    bad = dict(arrays, landmark_view_scores=np.zeros((2, 2, 1)))  # scores for 2 x 2 directions
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(RigFormatError, match="cannot read rig file.*view scores do not match"):
        load_rig(tmp_path / "bad.npz")


def test_rig_rejects_mismatched_arrays():
    rig = tetra_rig()
    with pytest.raises(RigFormatError, match="shape"):
        Rig(rig.neutral, rig.deltas[:, :3], rig.names, rig.faces)
    with pytest.raises(RigFormatError, match="names"):
        Rig(rig.neutral, rig.deltas, ["up"], rig.faces)


def test_obj_quads_are_triangulated_and_groups_kept():
    obj = parse_obj("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\ng a\nf 1/1 2/2 3/3 4/4\ng b\nf -4 5 -3\n")
    np.testing.assert_array_equal(obj.F, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    assert obj.groups == ["a", "b"]
    np.testing.assert_array_equal(obj.face_group, [0, 0, 1])


def test_obj_parts_come_from_objects_then_materials_then_pieces(tmp_path):
    """A DCC export's objects become the rig's parts; without objects its materials; without
    either its connected pieces, the largest as skin."""
    V = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 0 0\nv 6 0 0\nv 5 1 0\nv 5 2 0\n"
    named = parse_obj(V + "o Head\nusemtl skin\nf 1 2 3\no Eyeball_L\nusemtl eye\nf 4 5 6\nf 4 6 7\n")
    part, names = named.parts()
    assert names == ["Head", "Eyeball_L"] and part.tolist() == [0, 1, 1]
    by_material = parse_obj(V + "usemtl skin\nf 1 2 3\nusemtl iris\nf 4 5 6\nf 4 6 7\n")
    assert by_material.parts()[1] == ["skin", "iris"]
    pieces = parse_obj(V + "f 1 2 3\nf 4 5 6\nf 4 6 7\n")
    part, names = pieces.parts()
    assert names == ["skin", "piece_2"] and part.tolist() == [1, 0, 0]  # the two-triangle piece is larger
    assert parse_obj(V + "f 1 2 3\n").parts()[1] == ["skin"]
    path = tmp_path / "head.obj"
    path.write_text(V + "o Head\nf 1 2 3\no Eyeball_L\nf 4 5 6\nf 4 6 7\n")
    rig = load_rig(path)
    assert rig.part_names == ["Head", "Eyeball_L"] and rig.skin_part == "Head"


@pytest.mark.parametrize("name, role", [
    ("Eyeball_L", "eye"), ("cornea_R", "eye"), ("upperTeeth", "teeth"), ("Gums", "teeth"), ("Tongue_geo", "tongue"),
    ("Eyelashes", "lash"), ("brows", "lash"), ("EyeLid_wet", "attach"), ("Head", "skin"), ("Mesh.003", None),
])
def test_part_roles_from_names(name, role):
    from rig import part_material, part_role

    assert part_role(name) == role
    if role == "lash":
        assert max(part_material(name)[0]) < 0.1  # dark, not skin-coloured


def test_obj_without_faces_is_an_error(tmp_path):
    p = tmp_path / "cloud.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(MeshFormatError, match="no faces"):
        load_rig(p)
    with pytest.raises(MeshFormatError, match="line 2"):
        parse_obj("v 0 0 0\nv 1 x 0\n")


def test_vertex_normals_of_a_sphere_point_outward():
    # An icosphere: every vertex normal points along its position (within 2.6°).
    import trimesh  # a pyrender dependency

    sphere = trimesh.creation.icosphere(subdivisions=3)
    N, valid = vertex_normals(np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64))
    assert valid.all()
    cos = np.einsum("ij,ij->i", N, sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True))
    assert cos.min() > 0.999


def test_one_normals_operator_follows_a_deforming_mesh():
    # The renderer's per-frame normals: one VertexNormals, the sphere stretched into
    # ellipsoids frame after frame; each time the normals are the ellipsoid's own,
    # (x/a², y/b², z/c²) normalized (within 3°: the mesh is a polyhedron).
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    unit = np.asarray(sphere.vertices)
    normals = VertexNormals(np.asarray(sphere.faces, dtype=np.int64), len(unit))
    for axes in ((1.0, 1.0, 1.0), (2.0, 1.0, 0.5), (0.7, 1.5, 1.0)):
        V = unit * axes
        N, valid = normals(V)
        exact = V / np.square(axes)
        exact /= np.linalg.norm(exact, axis=1, keepdims=True)
        assert valid.all()
        assert np.einsum("ij,ij->i", N, exact).min() > np.cos(np.radians(3.0)), axes


def test_vertex_normals_report_isolated_vertices():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]])
    N, valid = vertex_normals(V, np.array([[0, 1, 2]]))
    np.testing.assert_array_equal(valid, [True, True, True, False])
    np.testing.assert_allclose(N[:3], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(N[3], 0.0)


def test_glb_round_trip_of_the_default_rig(default_rig, tmp_path):
    write_glb(tmp_path / "head.glb", default_rig)
    back = read_glb(tmp_path / "head.glb")
    assert back.names == default_rig.names
    assert back.part_names == default_rig.part_names
    np.testing.assert_allclose(back.neutral, default_rig.neutral, atol=1e-6)
    np.testing.assert_allclose(back.deltas, default_rig.deltas, atol=1e-6)
    np.testing.assert_array_equal(back.faces, default_rig.faces)


def test_glb_follows_the_gltf_conventions(tmp_path):
    gltf, binary = rig_to_gltf(tetra_rig())
    mesh = gltf["meshes"][0]
    assert mesh["extras"]["targetNames"] == ["up", "side"]  # what Blender and three.js read
    assert gltf["asset"]["version"] == "2.0"
    for prim in mesh["primitives"]:
        assert len(prim["targets"]) == 2
        pos = gltf["accessors"][prim["attributes"]["POSITION"]]
        assert "min" in pos and "max" in pos  # required for POSITION (glTF 2.0 §5.1.1)
    for view in gltf["bufferViews"]:
        assert view["byteOffset"] % 4 == 0
    assert len(binary) == gltf["buffers"][0]["byteLength"]


def _rewrite_glb(src, dst, edit):
    data = src.read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    gltf = json.loads(data[20:20 + jlen])
    edit(gltf)
    js = json.dumps(gltf).encode()
    js += b" " * ((-len(js)) % 4)
    rest = data[20 + jlen:]
    dst.write_bytes(struct.pack("<III", 0x46546C67, 2, 20 + len(js) + len(rest)) + struct.pack("<II", len(js), 0x4E4F534A) + js + rest)


def test_glb_with_a_short_morph_target_is_an_error(tmp_path):
    write_glb(tmp_path / "ok.glb", tetra_rig())

    def shorten(gltf):
        acc = gltf["meshes"][0]["primitives"][0]["targets"][1]["POSITION"]
        gltf["accessors"][acc]["count"] -= 1

    _rewrite_glb(tmp_path / "ok.glb", tmp_path / "bad.glb", shorten)
    with pytest.raises(MeshFormatError, match="morph target 'side'.*positions"):
        read_glb(tmp_path / "bad.glb")


def test_not_a_glb_is_an_error(tmp_path):
    p = tmp_path / "fake.glb"
    p.write_bytes(b"GIF89a" + b"\0" * 40)
    with pytest.raises(MeshFormatError, match="not a GLB"):
        read_glb(p)


def test_glb_carries_the_landmark_embedding(tmp_path):
    """The embedding rides in the mesh's extras and survives the GLB's reordering of the
    triangles by part (the triangles here are interleaved: skin, eye, skin, eye)."""
    from dataclasses import replace

    from rig import LandmarkEmbedding

    rig = tetra_rig()
    rig = replace(rig, face_part=np.array([0, 1, 0, 1]))
    embedding = LandmarkEmbedding(np.array([3, 1, 2]), np.array([[0.2, 0.3, 0.5], [1.0, 0.0, 0.0], [0.1, 0.1, 0.8]]),
                                  np.array([True, False, True]), np.array([False, False, True]))
    write_glb(tmp_path / "r.glb", replace(rig, embedding=embedding))
    back = read_glb(tmp_path / "r.glb")
    assert back.embedding is not None
    np.testing.assert_allclose(back.embedding.points(back.neutral, back.faces), embedding.points(rig.neutral, rig.faces),
                               atol=1e-7)
    np.testing.assert_array_equal(back.embedding.mask, embedding.mask)
    np.testing.assert_array_equal(back.embedding.contour, embedding.contour)


def test_save_rig_writes_the_format_of_the_suffix(tmp_path):
    """``.npz`` and ``.glb`` are each written as themselves and read back to the same rig;
    a suffix no writer takes is refused before anything is written."""
    from rig import check_rig_output

    rig = tetra_rig()
    for name in ("r.npz", "r.glb"):
        save_rig(tmp_path / name, rig)
        back = load_rig(tmp_path / name)
        np.testing.assert_allclose(back.neutral, rig.neutral, atol=1e-7)
        np.testing.assert_allclose(back.deltas, rig.deltas, atol=1e-7)
        assert back.names == rig.names
    assert (tmp_path / "r.glb").read_bytes()[:4] == b"glTF"
    assert (tmp_path / "r.npz").read_bytes()[:2] == b"PK"
    with pytest.raises(RigFormatError, match=r"written as \.npz or \.glb"):
        check_rig_output(tmp_path / "r.obj")
    with pytest.raises(RigFormatError, match=r"written as \.npz or \.glb"):
        save_rig(tmp_path / "r.obj", rig)
    assert not (tmp_path / "r.obj").exists()
