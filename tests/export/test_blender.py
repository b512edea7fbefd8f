"""physrig's GLB and PC2 in Blender itself (Debian's Blender 3.4, headless), imported with
scripts/physrig_blender.py: the scene's frame rate and range are the video's, the shape
keys play the weights at their frames, and the Mesh Cache modifier plays the PC2's sample
k at scene frame k in FRAME and in TIME mode alike."""

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from export import Take, write_exports
from rig import Performance
from tests.conftest import REPO
from tests.rig.test_rig_io import tetra_rig

pytestmark = pytest.mark.blender

NTSC = 30000 / 1001


@pytest.fixture(scope="module")
def blender():
    path = shutil.which("blender")
    if path is None:
        pytest.skip("Blender is not installed (apt-get install blender python3-numpy)")
    return path


def test_the_pc2_header_is_as_blenders_exporter_writes_it(tmp_path):
    """PC2 (3ds Max's Point Cache 2): magic, version 1, points, start frame, frames per
    sample, samples; then float32 points. physrig's: start 0, one frame a sample."""
    rig, take = _take(5)
    write_exports(take, {".pc2": tmp_path / "a.pc2"})
    data = (tmp_path / "a.pc2").read_bytes()
    magic, version, points, start, sampling, samples = struct.unpack_from("<12siiffi", data)
    assert (magic, version, start, sampling, samples) == (b"POINTCACHE2\0", 1, 0.0, 1.0, 5)
    assert len(data) == 32 + samples * points * 12


def _take(T: int, fps: float = NTSC):
    rig = tetra_rig()
    t = np.arange(T) / fps
    W = np.stack([0.5 + 0.5 * np.sin(t), 0.5 + 0.5 * np.cos(0.5 * t)], 1)
    pose = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (T, 1, 1))
    pose[:, :3, 3] = (0.0, 0.0, 0.5)
    perf = Performance(W, list(rig.names), pose, np.eye(3), np.full(T, 0.5), t, np.zeros((0, 3)))
    surfaces = np.stack([rig.evaluate(w) + 0.001 * np.sin(0.1 * k) for k, w in enumerate(W)])
    return rig, Take(perf, fps, rig, surfaces)


def test_blender_plays_the_animation_and_the_point_cache_at_their_frames(blender, tmp_path):
    rig, take = _take(420)  # 14 s of 29.97 fps
    glb, pc2 = tmp_path / "a.glb", tmp_path / "a.pc2"
    write_exports(take, {".glb": glb, ".pc2": pc2})
    # Debian's Blender embeds the system Python, which finds its home by looking for python3
    # on PATH: Blender's own directory first, or a pyenv/venv python3 before it takes over.
    env = dict(os.environ, PATH=os.pathsep.join([str(Path(blender).parent), os.environ.get("PATH", "")]))
    proc = subprocess.run([blender, "-b", "--factory-startup", "--python", str(REPO / "scripts" / "blender_check.py"),
                           "--", str(glb), "--pc2", str(pc2), "--frames", "1", "200", "400"],
                          capture_output=True, text=True, timeout=300, env=env)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("PHYSRIG_CHECK ")), None)
    assert line is not None, proc.stdout[-2000:] + proc.stderr[-2000:]
    seen = json.loads(line.split(" ", 1)[1])
    assert seen["fps"] / seen["fps_base"] == pytest.approx(NTSC, rel=1e-6)
    assert seen["frame_range"] == [0, 419]
    assert seen["shape_key_action_range"] == pytest.approx([0.0, 419.0], abs=1e-3)
    W = take.performance.weights
    for frame, values in seen["shape_key_values"].items():
        np.testing.assert_allclose([values["up"], values["side"]], W[int(frame)], atol=1e-5)
    assert seen["pc2"]["samples"] == 420
    for mode in ("FRAME", "TIME"):
        assert seen["pc2"][mode] == {k: pytest.approx(0.0, abs=1e-6) for k in ("1", "200", "400")}, mode
