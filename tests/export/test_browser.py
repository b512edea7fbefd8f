"""The GLB and the MP4 in a browser: three.js (from npm, installed into the cache as test
set-up) plays the animation in headless Chromium, and the MP4 seeks, served with byte
ranges (scripts/browser_check.py)."""

import shutil
import sys

import numpy as np
import pytest

from export import write_exports
from tests.conftest import REPO
from tests.export.test_blender import _take

pytestmark = pytest.mark.browser

@pytest.fixture(scope="module")
def chromium():
    path = shutil.which("chromium")
    assert path, "the browser check needs Debian's chromium (scripts/system-deps.sh installs it)"
    return path


@pytest.fixture(scope="module")
def three():
    """The npm install of three.js in the cache (the studio's, made once)."""
    from pipeline._studio import ensure_three

    return ensure_three()


def test_three_plays_the_animation_and_the_video_seeks(chromium, three, tmp_path):
    from render import Mp4Writer

    rig, take = _take(150, fps=30.0)
    glb = tmp_path / "a.glb"
    write_exports(take, {".glb": glb})
    mp4 = tmp_path / "out.mp4"
    with Mp4Writer(mp4, 30.0, 160, 120) as out:  # 5 s: a bar sweeping across
        for k in range(150):
            frame = np.full((120, 160, 3), 40, np.uint8)
            frame[:, k % 160] = 255
            out.write(frame)
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        from browser_check import check
    finally:
        sys.path.pop(0)
    seen = check(glb, mp4, three, chromium)
    assert "error" not in seen and "video_error" not in seen, seen
    assert seen["morph_targets"] == 2 and seen["animations"] == 1
    assert seen["clip_seconds"] == pytest.approx(149 / 30, abs=1e-3)
    W = take.performance.weights
    for k, name in enumerate(rig.names):  # each influence sweeps what the weights do over the clip
        moved = W[:, k].max() - W[:, k].min()
        assert seen["influence_range"][name] == pytest.approx(moved, abs=0.05), name
        assert seen["influence_range"][name] > 0.3
    video = seen["video"]
    assert (video["width"], video["height"]) == (160, 120) and video["duration"] == pytest.approx(5.0, abs=0.05)
    assert video["seeked_at"] == pytest.approx(video["seek_to"], abs=0.05)
    assert video["played_to"] > video["seeked_at"] + 0.5
