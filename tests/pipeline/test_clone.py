"""``physrig clone`` on real second characters: MediaPipe's canonical face and a reshaped,
remeshed MakeHuman head; and the command's refusals."""

import json

import numpy as np
import pytest

from tests.characters import remesh
from tests.conftest import assert_clean_failure


def _write_obj(path, V, F):
    with open(path, "w") as fh:
        fh.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in V)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)
    return path


@pytest.fixture(scope="module")
def canonical(tmp_path_factory):
    """MediaPipe's canonical face (468 vertices, 898 triangles, centimetres) as an OBJ."""
    from physrig.paths import face_model_dir
    from tracking import canonical_face

    V, F = canonical_face(face_model_dir())
    assert V.shape == (468, 3) and F.shape == (898, 3)
    return V, F, _write_obj(tmp_path_factory.mktemp("canonical") / "canonical_face.obj", V, F)


def _shape(rig, **weights):
    w = np.zeros(len(rig.names))
    for name, value in weights.items():
        w[rig.index(name)] = value
    return rig.evaluate(w)


def test_canonical_face_gets_all_52_expressions(physrig, canonical, tmp_path):
    import av

    from rig import arkit_names, load_rig

    _, _, obj = canonical
    out, preview = tmp_path / "canonical_rig.glb", tmp_path / "preview.mp4"
    proc = physrig("clone", "--target", obj, "--scale", "0.01", "-o", out, "--preview", preview)
    assert proc.returncode == 0, proc.stderr
    rig = load_rig(out)
    assert rig.names == arkit_names() and rig.n_vertices == 468
    assert rig.embedding is not None and rig.embedding.mask.sum() >= 400
    V0 = rig.neutral
    # Vertex i of the canonical face is landmark i: 13/14 inner lips, 159/145 and 386/374
    # the lids' midpoints, 61/291 the mouth corners (291 is the face's left).
    jaw = _shape(rig, jawOpen=1)
    assert np.linalg.norm(jaw[13] - jaw[14]) - np.linalg.norm(V0[13] - V0[14]) >= 0.02
    blink = _shape(rig, eyeBlinkLeft=1, eyeBlinkRight=1)
    for upper, lower in ((159, 145), (386, 374)):
        # The opening along the line between the lids at rest: closed to within a quarter,
        # and not passed by more (the lid also travels back over the eyeball, which the
        # straight distance would count as open).
        axis = V0[upper] - V0[lower]
        assert abs((blink[upper] - blink[lower]) @ axis) <= 0.25 * (axis @ axis), (upper, lower)
    smile = _shape(rig, mouthSmileLeft=1)
    assert smile[291, 1] - V0[291, 1] >= 0.005
    assert abs(smile[61, 1] - V0[61, 1]) <= 0.001
    moving = np.abs(rig.deltas).max(axis=(1, 2))
    assert (moving[[rig.index(n) for n in ("jawOpen", "eyeBlinkLeft", "mouthSmileRight", "browInnerUp")]] > 0.003).all()
    with av.open(str(preview)) as container:
        stream = container.streams.video[0]
        frames = sum(1 for _ in container.decode(stream))
        assert (stream.codec_context.width, stream.codec_context.height) == (1280, 480)
    assert frames == 240  # 8 expressions x 1 s x 30 fps, source and clone side by side


def test_canonical_face_from_a_correspondence_file(physrig, canonical, default_rig, tmp_path):
    """About 20 pairs given by hand: source points in metres, target vertices by index."""
    from pipeline import ensure_embedding
    from rig import load_rig

    _, _, obj = canonical
    source = ensure_embedding(default_rig)
    ids = [33, 133, 362, 263, 159, 145, 386, 374, 105, 334, 168, 1, 98, 327, 61, 291, 0, 17, 152, 10]
    P = source.embedding.points(source.neutral, source.faces)[ids]
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps({"pairs": [{"source": p.tolist(), "target": int(i)} for p, i in zip(P, ids)]}))
    out = tmp_path / "clone.npz"
    proc = physrig("clone", "--target", obj, "--scale", "0.01", "--correspondences", pairs, "-o", out)
    assert proc.returncode == 0, proc.stderr
    rig = load_rig(out)
    jaw = _shape(rig, jawOpen=1)
    assert np.linalg.norm(jaw[13] - jaw[14]) - np.linalg.norm(rig.neutral[13] - rig.neutral[14]) >= 0.02


def test_reshaped_remeshed_head_gets_the_expressions(default_rig, tmp_path):
    from pipeline._clone import CloneConfig, run_clone
    from rig import Rig, save_rig

    V = default_rig.neutral.copy()
    low = np.clip((-V[:, 1] - 0.02) / 0.08, 0, 1)
    V[:, 0] *= 1.05 + 0.08 * low  # a wider jaw
    V[:, 2] += 0.006 * np.exp(-(V[:, 0] ** 2 + (V[:, 1] + 0.02) ** 2) / (2 * 0.015 ** 2)) * (V[:, 2] > 0.07)  # nose
    V[:, 1] *= 1.04  # a longer face
    V2, F2, _, _, face_of = remesh(V, default_rig.faces)
    target = tmp_path / "head.npz"
    save_rig(target, Rig(V2, np.zeros((0, len(V2), 3)), [], F2, default_rig.face_part[face_of], default_rig.part_names))
    result, pairs = run_clone(CloneConfig(target=target, output=tmp_path / "head_rig.glb"))
    rig = result.rig
    assert pairs >= 20 and len(result.uncovered) == 0
    assert rig.n_vertices == len(V2) != default_rig.n_vertices
    E = rig.embedding

    def landmarks(**w):
        return E.points(_shape(rig, **w), rig.faces)

    L0 = landmarks()
    jaw = landmarks(jawOpen=1)
    assert np.linalg.norm(jaw[0] - jaw[17]) - np.linalg.norm(L0[0] - L0[17]) >= 0.02  # lip midpoints part
    blink = landmarks(eyeBlinkLeft=1, eyeBlinkRight=1)
    for upper, lower in ((159, 145), (386, 374)):
        assert np.linalg.norm(blink[upper] - blink[lower]) <= 0.3 * np.linalg.norm(L0[upper] - L0[lower])
    smile = landmarks(mouthSmileLeft=1)
    assert smile[291, 1] - L0[291, 1] >= 0.005 and abs(smile[61, 1] - L0[61, 1]) <= 0.001


def test_target_in_other_units_or_axes(physrig, canonical, tmp_path):
    V, F, obj = canonical
    out = tmp_path / "x.glb"
    assert_clean_failure(physrig("clone", "--target", obj, "-o", out), r"17\.\d+ units across.*--scale 0\.01")
    z_up = _write_obj(tmp_path / "z_up.obj", V[:, [0, 2, 1]] * [1, -1, 1], F)  # a rotation: y -> z, z -> -y
    assert_clean_failure(physrig("clone", "--target", z_up, "--scale", "0.01", "-o", out), r"faces -y.*--forward=-y")
    proc = physrig("clone", "--target", z_up, "--scale", "0.01", "--up=+z", "--forward=-y", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "x.glb.tmp").exists()


def test_turned_head_with_correspondences_is_refused(physrig, default_rig, tmp_path):
    """A closed head shows no facing direction by its normals; the warp's rotation does."""
    from pipeline import ensure_embedding
    from rig import Rig, save_rig

    source = ensure_embedding(default_rig)
    R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)  # Y up -> Z up
    target = tmp_path / "turned.npz"
    save_rig(target, Rig(source.neutral @ R.T, np.zeros((0, source.n_vertices, 3)), [], source.faces,
                         source.face_part, source.part_names))
    ids = [33, 263, 1, 61, 291, 152, 10, 168]
    P = source.embedding.points(source.neutral, source.faces)[ids]
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps({"pairs": [{"source": p.tolist(), "target": (R @ p).tolist()} for p in P]}))
    assert_clean_failure(physrig("clone", "--target", target, "--correspondences", pairs, "-o", tmp_path / "x.glb"),
                         r"turned 90 degrees.*--up and --forward")
    assert not (tmp_path / "x.glb").exists()


@pytest.mark.parametrize("pairs, message", [
    ({"pairs": [{"source": 1, "target": 1}] * 3}, "at least 4 correspondences"),
    ({"pairs": [{"source": i, "target": i} for i in (1, 2, 3, 4, 5)] + [{"source": 1, "target": 1}]}, "same source point"),
    ({"pairs": [{"source": 1, "target": 99999}]}, "target vertex 99999 out of range"),
    ({"pairs": [{"source": 1}]}, "needs a 'source' and a 'target'"),
    ({"pears": []}, "cannot read correspondences"),
])
def test_bad_correspondence_files(physrig, canonical, tmp_path, pairs, message):
    _, _, obj = canonical
    path = tmp_path / "pairs.json"
    path.write_text(json.dumps(pairs))
    assert_clean_failure(physrig("clone", "--target", obj, "--scale", "0.01", "--correspondences", path,
                                 "-o", tmp_path / "x.glb"), message)


def test_correspondence_on_a_vertex_with_no_triangle(physrig, canonical, tmp_path):
    V, F, _ = canonical
    obj = _write_obj(tmp_path / "loose.obj", np.vstack([V, [[0.0, 0.0, 20.0]]]), F)
    path = tmp_path / "pairs.json"
    path.write_text(json.dumps({"pairs": [{"source": 1, "target": 468}] + [{"source": i, "target": i} for i in (2, 3, 4, 5)]}))
    assert_clean_failure(physrig("clone", "--target", obj, "--scale", "0.01", "--correspondences", path,
                                 "-o", tmp_path / "x.glb"), "vertex 468 is on no triangle")


def test_target_with_no_faces(physrig, tmp_path):
    obj = tmp_path / "points.obj"
    obj.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n")
    assert_clean_failure(physrig("clone", "--target", obj, "-o", tmp_path / "x.glb"), "no faces|no triangles")


def test_multipart_character_in_centimetres_keeps_its_parts(physrig, default_rig, tmp_path):
    """A DCC-style OBJ (quad-dominant, objects and materials per part, centimetres) through the command:
    the parts come back by name in the GLB, each with its own material (eyes with the iris
    texture, dark lashes), the eyes turn and the lower teeth follow the jaw."""
    from pipeline import ensure_embedding
    from rig import read_glb
    from tests.characters import multipart_head, write_obj

    V, F, part, names = multipart_head(ensure_embedding(default_rig))
    obj = tmp_path / "head.obj"
    write_obj(obj, V, F, part, names, scale=100.0, as_quads=True)
    faces = [ln.split()[1:] for ln in obj.read_text().splitlines() if ln.startswith("f ")]
    assert sum(len(f) == 4 for f in faces) > 0.6 * len(faces)  # quad-dominant, as production heads are
    out = tmp_path / "head_rig.glb"
    proc = physrig("clone", "--target", obj, "--scale", "0.01", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "Warning" not in proc.stderr and "RuntimeWarning" not in proc.stderr
    assert "parts: Head (skin), Eyeball_L (eye), Eyeball_R (eye), Teeth (teeth), Tongue (tongue), Eyelashes (lash)" \
        in proc.stdout
    rig = read_glb(out)
    assert rig.part_names == names
    blob = out.read_bytes()
    gltf = json.loads(blob[20:20 + int.from_bytes(blob[12:16], "little")])
    materials = {m["name"]: m["pbrMetallicRoughness"] for m in gltf["materials"]}
    assert list(materials) == names
    assert "baseColorTexture" in materials["Eyeball_L"] and "baseColorTexture" in materials["Eyeball_R"]
    assert max(materials["Eyelashes"]["baseColorFactor"][:3]) < 0.1
    assert materials["Head"]["baseColorFactor"] != materials["Teeth"]["baseColorFactor"]
    look = _shape(rig, eyeLookUpLeft=1) - rig.neutral
    assert np.linalg.norm(look[rig.vertices_of_part("Eyeball_L")], axis=1).max() > 0.002
    assert np.abs(look[rig.vertices_of_part("Eyeball_R")]).max() == 0.0
    jaw = np.linalg.norm((_shape(rig, jawOpen=1) - rig.neutral)[rig.vertices_of_part("Teeth")], axis=1)
    assert jaw.max() > 0.02 and jaw.min() == 0.0
