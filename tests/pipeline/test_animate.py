"""``physrig animate`` end to end on synthetic video (the physics layer it runs:
tests/rig/test_physics.py)."""

import json
import os
from fractions import Fraction
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.conftest import REPO, assert_clean_failure, cache_home_with_assets

FPS = 30.0


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 2.5 s synthetic performance (the first second neutral), 640x480 at 30 fps, with
    an audio track added (a 440 Hz tone, AAC)."""
    import av

    from pipeline._synth import SynthConfig, run_synth

    out = run_synth(SynthConfig(output=tmp_path_factory.mktemp("clip"), seconds=2.5, neutral_seconds=1.0, seed=3))
    with_audio = out / "with_audio.mp4"
    with av.open(str(out / "video.mp4")) as vin, av.open(str(with_audio), "w") as cout:
        vs = cout.add_stream_from_template(vin.streams.video[0])
        aus = cout.add_stream("aac", rate=44100, layout="mono")
        aus.time_base = Fraction(1, 44100)
        for packet in vin.demux(vin.streams.video[0]):
            if packet.dts is not None:
                packet.stream = vs
                cout.mux(packet)
        t = np.arange(int(2.5 * 44100)) / 44100
        tone = (0.2 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)
        for start in range(0, len(tone), 1024):  # AAC's frame size
            frame = av.AudioFrame.from_ndarray(tone[None, start:start + 1024].copy(), format="fltp", layout="mono")
            frame.sample_rate, frame.pts, frame.time_base = 44100, start, Fraction(1, 44100)
            for packet in aus.encode(frame):
                cout.mux(packet)
        for packet in aus.encode(None):
            cout.mux(packet)
    return out


@pytest.fixture(scope="module")
def animated(clip, tmp_path_factory):
    from tests.conftest import run_physrig

    out = tmp_path_factory.mktemp("animate")
    home = out / "home"
    env = {"PHYSRIG_HOME": str(home)}
    cache_home_with_assets(home)
    args = ("animate", clip / "with_audio.mp4", "-o", out / "out.mp4", "--csv", out / "w.csv", "--csv-fps", "source",
            "--glb", out / "a.glb", "--pc2", out / "a.pc2")
    first = run_physrig(*args, env=env)
    assert first.returncode == 0, first.stderr
    report = json.loads((out / "out.report.json").read_text())
    again = run_physrig("animate", clip / "with_audio.mp4", "-o", out / "beta3.mp4", "--beta", "3", env=env)
    assert again.returncode == 0, again.stderr
    return out, report, json.loads((out / "beta3.report.json").read_text()), env


def test_animate_recovers_the_weights(clip, animated, default_rig):
    import csv

    from rig import observable_shapes
    from pipeline import ensure_embedding

    out, report, _, _ = animated
    truth = np.load(clip / "truth.npz")
    rows = list(csv.reader(open(out / "w.csv")))
    assert len(rows) - 1 == len(truth["weights"])  # every frame has a face (a row each: --csv-fps source)
    W = np.array([[float(v) for v in r[2:54]] for r in rows[1:]])
    obs = observable_shapes(ensure_embedding(default_rig))
    assert np.abs(W[:, obs] - truth["weights"][:, obs]).mean() <= 0.05
    assert report["fit"]["residual_px_median"] < 3.0
    from rig import FitOptions

    assert report["fit"]["network_prior"] == FitOptions().learned > 0  # the learned prior on, at its default
    assert report["no_face_frames"] == []


def test_output_video_matches_the_input(clip, animated):
    import av

    out, report, _, _ = animated
    with av.open(str(clip / "with_audio.mp4")) as src, av.open(str(out / "out.mp4")) as dst:
        n_in = sum(1 for _ in src.decode(video=0))
        vs = dst.streams.video[0]
        n_out = sum(1 for _ in dst.decode(vs))
        assert n_out == n_in == report["frames"] == 75
        assert float(vs.average_rate) == pytest.approx(FPS)
        assert (vs.codec_context.width, vs.codec_context.height) == (1280, 480)  # input and render side by side
    # The left half is the input frame of the same time (it reaches the render process through
    # shared memory, a slot per frame in flight): within the coding and the landmark dots
    # (about 2.5 levels on average), and nearer its own frame than the one 3 frames before
    # wherever the head moved.
    with av.open(str(clip / "with_audio.mp4")) as src, av.open(str(out / "out.mp4")) as dst:
        frames_in = [f.to_ndarray(format="rgb24").astype(np.int16) for f in src.decode(video=0)]
        left = [f.to_ndarray(format="rgb24")[:, :640].astype(np.int16) for f in dst.decode(video=0)]
    own = np.array([np.abs(a - b).mean() for a, b in zip(left, frames_in)])
    assert own.max() <= 3.5
    moved = 0
    for k in range(3, len(left)):
        if np.abs(frames_in[k] - frames_in[k - 3]).mean() > 2.0:
            moved += 1
            assert own[k] < np.abs(left[k] - frames_in[k - 3]).mean(), k
    assert moved >= 10
    with av.open(str(out / "out.mp4")) as dst:
        assert dst.streams.audio, "the input's audio was not copied"
        audio = dst.streams.audio[0]
        assert float(audio.duration * audio.time_base) == pytest.approx(2.5, abs=0.1)


def test_exports_read_back(animated, default_rig):
    import struct

    from export import GLTF_TO_BLENDER, read_pc2
    from rig import primitive_vertices, read_glb

    out, report, _, _ = animated
    points, start, sampling = read_pc2(out / "a.pc2")
    order = primitive_vertices(default_rig)
    # As Blender's own exporter writes it: the start as a frame, one frame a sample.
    assert points.shape == (75, len(order), 3) and (start, sampling) == (0.0, 1.0)
    # The first frames are the neutral start: the surface at rest, in Blender's axes.
    np.testing.assert_allclose(points[0], default_rig.neutral[order] @ GLTF_TO_BLENDER.T, atol=2e-3)
    rig = read_glb(out / "a.glb")
    assert rig.names == default_rig.names and rig.n_vertices == default_rig.n_vertices
    data = (out / "a.glb").read_bytes()
    length = struct.unpack("<I", data[12:16])[0]
    gltf = json.loads(data[20:20 + length])
    (animation,) = gltf["animations"]
    assert {c["target"]["path"] for c in animation["channels"]} == {"weights", "rotation", "translation"}
    times = gltf["accessors"][animation["samplers"][0]["input"]]
    assert times["count"] == 75 and times["max"][0] == pytest.approx(74 / FPS, abs=1e-4)
    weights = gltf["accessors"][animation["samplers"][0]["output"]]
    assert weights["count"] == 75 * 52
    assert set(report["stages"]) == {"decode", "track", "solve", "simulate", "render", "encode"}


GLTF_VALIDATOR = "2.0.0-dev.3.10"


def _gltf_validator() -> str:
    """NODE_PATH of Khronos' glTF validator (npm ``gltf-validator``), installed once into
    the cache as test set-up."""
    import shutil

    from physrig.paths import cache_home

    prefix = cache_home() / "tools" / f"gltf-validator-{GLTF_VALIDATOR}"
    if not (prefix / "node_modules" / "gltf-validator").is_dir():
        assert shutil.which("npm"), "the glTF check needs Node.js and npm (scripts/system-deps.sh installs them)"
        tmp = prefix.with_name(prefix.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        done = subprocess.run(["npm", "install", "--prefix", str(tmp), "--no-audit", "--no-fund",
                               f"gltf-validator@{GLTF_VALIDATOR}"], capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        tmp.rename(prefix)
    return str(prefix / "node_modules")


def test_glb_passes_the_khronos_validator(animated):
    out, _, _, _ = animated
    node_path = _gltf_validator()
    done = subprocess.run(["node", str(REPO / "tests" / "gltf_validate.js"), str(out / "a.glb")], capture_output=True,
                          text=True, env=dict(os.environ, NODE_PATH=node_path), timeout=120)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["errors"] == 0 and summary["warnings"] == 0, summary["messages"]
    assert summary["info"]["animations"] == 1


def test_second_run_with_another_beta_uses_the_cache(animated):
    _, first, second, _ = animated
    assert first["cache"]["track"] == "miss" and first["cache"]["solve"] == "miss"
    assert second["cache"]["track"] == "hit" and second["cache"]["solve"] == "hit"
    assert second["stages"]["track"]["ms_per_frame"] < 0.2 * first["stages"]["track"]["ms_per_frame"]


def test_ctrl_c_leaves_no_output_and_a_trustworthy_cache(clip, tmp_path):
    """SIGINT mid-run: exit 130, no output or temporary file, no cache entry; then the same
    command runs to the end."""
    home = tmp_path / "home"
    cache_home_with_assets(home)
    env = dict(os.environ, PHYSRIG_HOME=str(home))
    # The calibration on the first half second: the solve starts after 15 frames, not the
    # default warm-up's 60 of the clip's 75.
    cmd = [sys.executable, "-m", "pipeline", "animate", str(clip / "video.mp4"), "-o", str(tmp_path / "out.mp4"),
           "--pc2", str(tmp_path / "a.pc2"), "--neutral", "0:0.5"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # Interrupt well into the stages: once the streamed track (a temporary file until the
    # run ends; a frame's landmarks and scores a row) holds 40 frames, the solve has started
    # and frames are being rendered.
    from tracking._blendshapes import NAMES

    row = (478 * 2 + len(NAMES)) * 4
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        partial = list((home / "animate").glob(".track-*.partial")) if (home / "animate").exists() else []
        if partial and partial[0].stat().st_size >= 40 * row:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["home"]  # no output, no partial file
    assert not list((home / "animate").glob("track-*")) if (home / "animate").exists() else True
    done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out.mp4").is_file() and (tmp_path / "a.pc2").is_file()


def test_bad_input_names_the_stage(physrig, clip, tmp_path):
    blank = tmp_path / "blank"
    blank.mkdir()
    import cv2

    for k in range(10):
        cv2.imwrite(str(blank / f"{k:03d}.png"), np.full((240, 320, 3), 40, np.uint8))
    assert_clean_failure(physrig("animate", tmp_path / "missing.mp4", "-o", tmp_path / "o.mp4"), "video not found")
    (tmp_path / "not_a_video.mp4").write_bytes(b"not a video at all")
    assert_clean_failure(physrig("animate", tmp_path / "not_a_video.mp4", "-o", tmp_path / "o.mp4"),
                         "decode stage: cannot open")
    assert_clean_failure(physrig("animate", blank, "-o", tmp_path / "o.mp4", "--no-cache"), "solve stage: no face found")
    (tmp_path / "beta.json").write_text('{"default": -2}')
    assert_clean_failure(physrig("animate", clip / "video.mp4", "-o", tmp_path / "o.mp4", "--beta", tmp_path / "beta.json"),
                         "simulate stage: beta must be finite and >= 0")
    (tmp_path / "empty.obj").write_text("v 0 0 0\n")
    assert_clean_failure(physrig("animate", clip / "video.mp4", "-o", tmp_path / "o.mp4", "--character",
                                 tmp_path / "empty.obj"), "character stage: .*no faces|character stage: .*triangles")
    # A character in centimetres: animate has no --scale, so it names the clone command that has.
    (tmp_path / "cm.obj").write_text("v 0 0 0\nv 25 0 0\nv 0 25 0\nv 0 0 25\nf 1 2 3\nf 1 3 4\n")
    assert_clean_failure(physrig("animate", clip / "video.mp4", "-o", tmp_path / "o.mp4", "--character",
                                 tmp_path / "cm.obj"), r"--scale.*physrig clone --target .*cm\.obj")
    assert_clean_failure(physrig("animate", clip / "video.mp4", "-o", tmp_path / "o.mp4", "--stiffness", "-1"),
                         "must be positive")
    assert not (tmp_path / "o.mp4").exists()


def test_a_solve_cached_by_another_solver_is_not_reused(monkeypatch):
    """The solve's cache key names the solver's revision: a solve cached before the solver
    changed its results is not read back; the same settings give the same key."""
    import rig
    from pipeline._animate import AnimateConfig, solve_key

    config = AnimateConfig(REPO / "clip.mp4")
    key = solve_key("track", config)
    assert solve_key("track", config) == key
    assert solve_key("track", AnimateConfig(REPO / "clip.mp4", focal=900.0)) != key
    monkeypatch.setattr(rig, "SOLVER_REVISION", rig.SOLVER_REVISION + 1)
    assert solve_key("track", config) != key
