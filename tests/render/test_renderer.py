"""The offscreen renderer, checked against an independent rasterization, on both platforms."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import REPO

PLATFORMS = ["egl", "osmesa"]
FRAMES = 300


@pytest.fixture(scope="module", params=PLATFORMS)
def probe(request):
    """Measurements of the default head rendered under one platform (a process of its own)."""
    proc = subprocess.run([sys.executable, "-m", "tests.render.probe", "--platform", request.param,
                           "--frames", str(FRAMES)], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["platform"] == request.param
    return out


@pytest.mark.parametrize("view", ["neutral", "jaw_open_turned"])
def test_silhouette_matches_an_independent_rasterization(probe, view):
    # GL's coverage (depth > 0) against OpenCV filling the same triangles projected by
    # a numpy pinhole model: they differ only along the boundary (<3% of the area).
    m = probe[view]
    assert m["iou"] > 0.97
    # The head is centred (the camera frames its bounding box) and fills a sensible part
    # of the frame: 10-40% of 640x480.
    assert abs(m["centre_offset"][0]) < 0.03 and abs(m["centre_offset"][1]) < 0.06
    assert 0.10 < m["area_fraction"] < 0.40


def test_deformed_vertices_reach_the_gpu(probe):
    # Where jawOpen changed the silhouette, GL drew the deformed shape, not the first
    # frame's (pyrender ignores positions assigned after its first upload).
    m = probe["jaw_open_turned"]
    assert m["changed_pixels"] > 100
    assert m["agreement_where_changed"] > 0.75


def test_pyrender_draws_without_running_trimeshs_init(probe):
    """pyrender imports trimesh whole (half a second of CPU at every start) for helpers it
    never calls here: every frame of the probe is drawn with trimesh's __init__ not run, and
    trimesh used afterwards is the whole package (a unit right triangle's area, 0.5)."""
    assert probe["trimesh_ran_for_drawing"] is False
    assert probe["trimesh_area_after"] == pytest.approx(0.5, abs=1e-12)


def test_pyrender_draws_without_importing_its_viewer(probe):
    """Nor does drawing import pyrender's on-screen viewer (pyglet's windows); called, the
    viewer is pyrender's own window class."""
    assert probe["viewer_ran_for_drawing"] is False
    assert "main_camera_node" in probe["viewer_call"]  # its __init__ reading the scene it was given
    assert probe["viewer_class_after"][0] == "Viewer" and "BaseWindow" in probe["viewer_class_after"]


def test_eyes_are_darker_than_skin(probe):
    m = probe["neutral"]
    for eye in m["eye_luminance"]:
        assert eye < 0.5 * m["skin_luminance"]


def test_fast_shading_draws_the_same_face(probe):
    # physrig's cheaper shader (animate's render) covers exactly the same pixels, keeps the
    # eyes dark against the skin, and the face's mean luminance within 10% of the PBR one.
    m = probe["fast_shading"]
    assert m["coverage_agreement"] == 1.0
    pbr, fast = m["face_luminance"]
    assert abs(fast - pbr) <= 0.10 * pbr
    assert m["eye_luminance"][0] < 0.5 * m["skin_luminance"]


@pytest.mark.slow
def test_memory_stays_flat_over_300_frames(probe):
    # Without a stable shader-cache key, OSMesa leaked ~3.4-15 MB a frame.
    assert probe["rss_after_all_mb"] - probe["rss_after_20_mb"] < 50


def test_antialiasing_is_a_choice(probe):
    blended = probe["aa_blended"]
    assert blended["0"] == 0  # samples=0: every pixel is covered or not
    if probe["platform"] == "egl":
        assert blended["4"] > 50  # 4x MSAA blends the silhouette's edge
    else:
        assert blended["4"] == 0  # OSMesa draws without framebuffers: no MSAA, as documented


def test_renderers_of_one_process_draw_identical_frames(probe):
    # 18 frames (9 views, neutral and a smile) from three renderers in turn, bit for bit:
    # what makes two builds of a landmark embedding the same (pyrender's lights, bound in
    # a set's order, had left a pixel or two a frame one level apart between renderers).
    assert len(set(probe["repeat_digests"])) == 1, probe["repeat_digests"]


def test_uniforms_set_only_when_changed_draw_what_pyrender_draws(probe):
    # Skipping a uniform that already holds its value (the renderer's ~110 uniforms a frame
    # are mostly the same every frame) must not change a single pixel: 18 frames, both shadings.
    for shading, (cached, every) in probe["uniform_cache_digests"].items():
        assert cached == every, shading


def test_per_vertex_lighting_draws_the_per_pixel_picture(probe):
    # The fast shading lights the skin and tongue at their vertices (a broad highlight,
    # sampled finely enough by a face's vertices). Against lighting every pixel, the
    # difference must be smaller than what the MP4's own coding (CRF 20) changes in the
    # same frames, on average and at the 99.9th percentile: invisible in the output.
    m = probe["per_vertex_lighting"]
    assert m["mean_abs"] < m["coding_mean_abs"]
    assert m["p999"] < m["coding_p999"]
    # The eyes stay lit per pixel: their glints (the brightest pixel of each eye) are kept.
    for per_vertex, per_pixel in m["eye_glints"]:
        assert abs(per_vertex - per_pixel) <= 6


def test_animates_render_cuts_the_neck_straight_and_paints_lips_and_brows(probe):
    m = probe["trimmed"]
    # GL draws the clipped mesh (against OpenCV filling its triangles), whose lowest point
    # is the cut; the ragged end's pixels are gone.
    assert m["iou"] > 0.97
    assert m["lowest_drawn_y"] >= m["cut"] - 1e-9
    assert m["removed_pixels"] > 500
    # Lips redder than the cheek (green to red lower by 0.05 at least), brows dark (under
    # 60% of the cheek's luminance).
    skin, lips, brows = (np.asarray(m[k]) for k in ("skin", "lips", "brows"))
    assert lips[1] / lips[0] < skin[1] / skin[0] - 0.05
    lum = np.array([0.299, 0.587, 0.114])
    assert brows @ lum < 0.6 * (skin @ lum)
