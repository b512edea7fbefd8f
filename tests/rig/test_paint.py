"""Lips, brows and irises (rig._paint): where they are painted, and that the GLB carries
them as glTF says (COLOR_0, a PNG base-colour texture)."""

import io
import json
import struct

import numpy as np
import pytest

from rig import face_paint


@pytest.fixture(scope="module")
def embedded(default_rig):
    from pipeline import ensure_embedding

    return ensure_embedding(default_rig)


def test_lips_brows_and_lash_lines_are_where_a_face_has_them(embedded):
    V = embedded.neutral
    paint = face_paint(embedded)
    eyes = np.concatenate([embedded.vertices_of_part(p) for p in ("eye_left", "eye_right")])
    eye_top = V[eyes, 1].max()
    nose_tip = V[np.argmax(V[:, 2]), 1]
    lips = np.nonzero(paint[:, 0] - paint[:, 1] > 0.15)[0]  # red over green: not a brow's grey
    front = V[:, 1] > V[np.argmax(V[:, 2]), 1]  # above the nose tip: not the mouth's shaded inside
    dark = np.nonzero((paint.max(axis=1) < 0.3) & front)[0]
    brows, lashes = dark[V[dark, 1] > eye_top - 0.005], dark[V[dark, 1] <= eye_top - 0.005]
    assert len(lips) > 50 and len(brows) > 20
    # Lips below the nose tip and above the chin, no wider than 7 cm; brows just above the
    # eyes (within 3 cm), on both sides.
    assert V[lips, 1].max() < nose_tip and V[lips, 1].min() > V[:, 1].min() + 0.03
    assert np.ptp(V[lips, 0]) < 0.07
    assert (V[brows, 1] > eye_top - 0.005).all() and (V[brows, 1] < eye_top + 0.03).all()
    assert (V[brows, 0] > 0.01).any() and (V[brows, 0] < -0.01).any()
    # The lash lines lie on the upper lids, just above their margins, so a blink takes them
    # down with the lid: within the lash line's height (and its soft edge) of the margin
    # between the eye's corners, on both eyes, and closing with eyeBlink.
    from rig._paint import LASH_FEATHER, LASH_HEIGHT, UPPER_LIDS

    e = embedded.embedding
    marks = np.einsum("lk,lkd->ld", e.bary, V[embedded.faces[e.triangle]])
    placed = []
    for lid, blink in zip(UPPER_LIDS, ("eyeBlinkRight", "eyeBlinkLeft")):
        margin = marks[list(lid)]
        mine = lashes[(V[lashes, 0] >= margin[:, 0].min()) & (V[lashes, 0] <= margin[:, 0].max())]
        placed += mine.tolist()
        assert len(mine) >= 5, (lid, len(mine))
        above = V[mine, 1] - np.interp(V[mine, 0], *zip(*sorted(margin[:, :2].tolist())))
        assert (above > -LASH_FEATHER).all() and (above < LASH_HEIGHT + LASH_FEATHER).all(), above
        drop = -embedded.deltas[embedded.names.index(blink)][mine, 1]
        assert np.median(drop) > 0.005, drop
    assert sorted(placed) == sorted(lashes.tolist())  # nothing dark below the brows but the lash lines
    # A character with no eyes (its skin covers them) gets no lash line: it would read as shut.
    from dataclasses import replace

    eyeless = face_paint(replace(embedded, part_names=[n.replace("eye", "ball") for n in embedded.part_names]))
    assert (eyeless[lashes] == 1.0).all() and np.allclose(eyeless[brows], paint[brows])
    # Nothing off the skin is painted but the mouth's inside, which is only shaded (grey).
    skin = embedded.vertices_of_part("skin")
    off = np.setdiff1d(np.arange(len(V)), skin)
    assert np.allclose(paint[off], paint[off, :1])
    eyes_painted = paint[eyes]
    assert np.allclose(eyes_painted, 1.0)


def test_the_mouths_inside_darkens_with_depth_behind_the_lips(embedded):
    """The front teeth's faces and the lips keep their colour; the tongue's back is at the
    shade's floor and the back teeth under half their colour; along the teeth and the tongue
    the shade deepens from front to back; only skin behind the lips and within the mouth's
    width is shaded (not the back of the head, which lies inside the lips' outline seen from
    the front)."""
    from rig._paint import LIPS_OUTER, MOUTH_SHADE_FLOOR, mouth_shade

    V = embedded.neutral
    e = embedded.embedding
    lips = np.einsum("lk,lkd->ld", e.bary, V[embedded.faces[e.triangle]])[list(LIPS_OUTER)]
    shade = mouth_shade(embedded, lips)
    front = lips[:, 2].max()
    teeth, tongue = embedded.vertices_of_part("teeth"), embedded.vertices_of_part("tongue")
    incisors = teeth[V[teeth, 2] > V[teeth, 2].max() - 0.001]
    assert np.allclose(shade[incisors], 1.0)
    deep = tongue[V[tongue, 2] < front - 0.04]
    assert len(deep) > 20 and np.allclose(shade[deep], MOUTH_SHADE_FLOOR)
    molars = teeth[V[teeth, 2] < V[teeth, 2].min() + 0.01]
    assert shade[molars].max() < 0.5
    for part in (teeth, tongue):  # each third, front to back, darker than the one before
        thirds = np.array_split(part[np.argsort(-V[part, 2])], 3)
        means = [shade[t].mean() for t in thirds]
        assert means[0] > means[1] > means[2], means
    skin = embedded.vertices_of_part("skin")
    lip_front = skin[(np.abs(V[skin, 0]) < 0.01) & (V[skin, 2] > front - 0.001)
                     & (V[skin, 1] > lips[:, 1].min()) & (V[skin, 1] < lips[:, 1].max())]
    assert len(lip_front) > 0 and np.allclose(shade[lip_front], 1.0)
    inner = skin[(shade[skin] < 1.0)]
    assert len(inner) > 20 and (V[inner, 2] < front - 0.004).all()
    assert (np.abs(V[inner, 0]) < np.ptp(lips[:, 0]) / 2 + 1e-9).all()  # within the mouth's width


def test_an_open_mouth_reads_open(embedded):
    """The default head at jawOpen 0.25, rendered as ``physrig animate`` renders it and read
    by physrig's own tracker and blendshape network: jawOpen at least 0.12, twice what it
    read lit evenly (0.06: the open mouth showed a pink tongue level with the lips)."""
    from pathlib import Path

    from physrig.paths import face_model_dir
    from pipeline._look import render_options
    from render import FaceRenderer
    from tracking import BlendshapeModel, FaceTracker, FaceTrackerOptions, scores_for

    r = embedded
    V = r.neutral + 0.25 * r.deltas[r.index("jawOpen")]
    with FaceRenderer(r.neutral, r.faces, r.face_part, list(r.part_names), render_options(480, 360), depth=False,
                      paint=face_paint(r)) as renderer:
        image = renderer.render(V).color
    with FaceTracker(FaceTrackerOptions()) as tracker:
        for i in range(3):  # the first frame's crop comes from the detector; the next ones from the landmarks
            result = tracker.detect_for_video(image, 40.0 * i)
    net = BlendshapeModel(Path(face_model_dir()) / "face_blendshapes.onnx")
    score = scores_for(r.names, net.run(result.landmarks))[r.index("jawOpen")]
    assert score >= 0.12, f"jawOpen 0.25 read as {score:.2f}"


def test_paint_is_left_right_symmetric_on_a_symmetric_head(embedded):
    # The default head and MediaPipe's outlines are mirror-symmetric: the paint on either
    # side of the midline (the sum over vertices of how far each is from skin colour) agrees
    # within 10% on the lips. The brows' within 30%: their landmarks are where the tracker
    # puts brows on renders of a browless head, up to 2 mm apart between the sides (lit
    # from one side), and the brow band is only 5 mm tall.
    V = embedded.neutral
    paint = face_paint(embedded)
    amount = 1.0 - paint.mean(axis=1)
    mouth = V[:, 1] < V[np.argmax(V[:, 2]), 1]  # below the nose tip
    for region, tolerance in ((mouth, 0.10), (~mouth, 0.30)):
        left, right = amount[region & (V[:, 0] > 0.001)].sum(), amount[region & (V[:, 0] < -0.001)].sum()
        assert left > 1.0 and abs(left - right) < tolerance * max(left, right)


def test_nothing_is_painted_without_a_landmark_embedding(default_rig):
    from dataclasses import replace

    assert face_paint(replace(default_rig, embedding=None)) is None


def test_glb_carries_the_paint_and_the_iris(embedded, tmp_path):
    from PIL import Image

    from rig import write_glb

    write_glb(tmp_path / "h.glb", embedded)
    data = (tmp_path / "h.glb").read_bytes()
    (json_len,) = struct.unpack_from("<I", data, 12)
    gltf = json.loads(data[20:20 + json_len])
    binary = data[20 + json_len + 8:]
    views, accessors = gltf["bufferViews"], gltf["accessors"]

    def read(acc_index, width):
        acc = accessors[acc_index]
        view = views[acc["bufferView"]]
        raw = binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]
        return np.frombuffer(raw, np.float32).reshape(acc["count"], width)

    prims = {p["extras"]["part"]: p for p in gltf["meshes"][0]["primitives"]}
    skin = prims["skin"]
    ids = read(skin["attributes"]["_PHYSRIG_VERTEX"], 1)[:, 0].astype(int)
    assert np.allclose(read(skin["attributes"]["COLOR_0"], 3), face_paint(embedded)[ids], atol=1e-6)
    for part in ("eye_left", "eye_right"):
        material = gltf["materials"][prims[part]["material"]]
        texture = gltf["textures"][material["pbrMetallicRoughness"]["baseColorTexture"]["index"]]
        image = gltf["images"][texture["source"]]
        assert image["mimeType"] == "image/png"
        uv = read(prims[part]["attributes"]["TEXCOORD_0"], 2)
        assert uv.min() >= 0 and uv.max() <= 1
    view = views[image["bufferView"]]
    iris = np.asarray(Image.open(io.BytesIO(binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]])))
    n = len(iris)
    assert iris[n // 2, n // 2].max() < 30 and iris[2, 2].min() > 200  # the pupil dark, the sclera white

