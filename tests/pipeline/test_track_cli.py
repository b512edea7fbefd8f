"""``physrig track`` end to end, and its bad input."""

import subprocess
import sys

import av
import numpy as np
import pytest

from tests.conftest import REPO, assert_clean_failure
from tests.footage import place, write_video, write_wav
from tracking import load_track


@pytest.fixture(scope="module")
def face_clip(tmp_path_factory, astronaut):
    d = tmp_path_factory.mktemp("clip")
    xs = 320 + 30 * np.sin(np.arange(20) / 3)
    return write_video(d / "face.mp4", [place(astronaut, centre=(x, 240.0))[0] for x in xs])


def test_track_writes_track_and_overlay(physrig, face_clip, tmp_path):
    proc = physrig("track", face_clip, "-o", tmp_path / "t.npz", "--overlay", tmp_path / "o.mp4")
    assert proc.returncode == 0, proc.stderr
    track = load_track(tmp_path / "t.npz")
    assert track.landmarks.shape == (20, 478, 2) and track.landmarks.dtype == np.float32
    assert track.present.all() and track.frame_size == (640, 480)
    np.testing.assert_allclose(track.timestamps, np.arange(20) / 30, atol=1e-6)
    with av.open(str(tmp_path / "o.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.mp4", "t.npz"]


def test_no_face_is_an_error_unless_allowed(physrig, tmp_path):
    clip = write_video(tmp_path / "wall.mp4", [np.full((240, 320, 3), 100 + i, np.uint8) for i in range(6)])
    out = tmp_path / "out"
    proc = physrig("track", clip, "-o", out / "t.npz", "--overlay", out / "o.mp4")
    assert_clean_failure(proc, r"no face found in 6 frames .*--allow-empty")
    assert not out.exists() or not list(out.iterdir())
    proc = physrig("track", clip, "-o", out / "t.npz", "--allow-empty")
    assert proc.returncode == 0
    assert not load_track(out / "t.npz").present.any()


def test_not_a_video_and_audio_only(physrig, tmp_path):
    junk = tmp_path / "junk.mov"
    junk.write_bytes(b"\x00\x01garbage" * 100)
    assert_clean_failure(physrig("track", junk, "-o", tmp_path / "t.npz"), r"cannot open .*junk\.mov as a video")
    wav = write_wav(tmp_path / "a.wav")
    assert_clean_failure(physrig("track", wav, "-o", tmp_path / "t.npz"), r"no video stream")
    assert_clean_failure(physrig("track", tmp_path / "nope.mp4", "-o", tmp_path / "t.npz"), r"video not found")
    assert not (tmp_path / "t.npz").exists()


def test_zero_frames(physrig, tmp_path):
    with av.open(str(tmp_path / "empty.mp4"), "w") as c:  # a header, a video stream, no frames
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = 64, 64, "yuv420p"
        c.start_encoding()
    proc = physrig("track", tmp_path / "empty.mp4", "-o", tmp_path / "t.npz")
    assert_clean_failure(proc, r"no frames|no video stream|cannot open")
    assert not (tmp_path / "t.npz").exists()


def test_odd_frame_sizes(physrig, astronaut, tmp_path):
    frame, _ = place(astronaut, size=(641, 481), centre=(320.0, 240.0))
    with av.open(str(tmp_path / "odd.mkv"), "w") as c:  # FFV1 (lossless) allows odd sizes
        s = c.add_stream("ffv1", rate=30)
        s.width, s.height, s.pix_fmt = 641, 481, "yuv444p"
        for _ in range(3):
            for pkt in s.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                c.mux(pkt)
        for pkt in s.encode(None):
            c.mux(pkt)
    proc = physrig("track", tmp_path / "odd.mkv", "-o", tmp_path / "t.npz", "--overlay", tmp_path / "o.mp4")
    assert proc.returncode == 0, proc.stderr
    track = load_track(tmp_path / "t.npz")
    assert track.frame_size == (641, 481) and track.present.all()


def test_unwritable_output(physrig, face_clip, tmp_path):
    (tmp_path / "f").write_text("x")
    assert_clean_failure(physrig("track", face_clip, "-o", tmp_path / "f" / "t.npz"), r"cannot .*choose another path")


@pytest.mark.slow
def test_4k_input_stays_under_1_gb(astronaut, tmp_path):
    frames = [place(astronaut, size=(3840, 2160), centre=(1920.0 + 40 * i, 1080.0), scale=5.0)[0] for i in range(8)]
    clip = write_video(tmp_path / "uhd.mp4", frames)
    del frames
    # The command's own peak (VmHWM): getrusage's ru_maxrss would count pytest's size at the
    # fork (it survives exec), which after the animate tests is most of a gigabyte.
    code = ("import sys; from pipeline.cli import main; from physrig.usage import peak_rss_mb; "
            "rc = main(sys.argv[1:]); print('peak_kb', int(1024 * peak_rss_mb())); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code, "track", str(clip), "-o", str(tmp_path / "t.npz")],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    peak_mb = int(proc.stdout.split("peak_kb")[1].split()[0]) / 1024
    assert peak_mb < 1024
    assert load_track(tmp_path / "t.npz").present.all()


def test_track_filters_as_animate_does_by_default():
    """``physrig track``'s filter defaults (shown in its --help) are the tracker's own, which
    ``physrig animate`` tracks with: a track and an animate run of one video agree."""
    from pipeline._parser import build_parser
    from pipeline._track import TrackConfig
    from tracking import OneEuroParams

    args = build_parser().parse_args(["track", "clip.mp4"])
    config = TrackConfig(video=args.video, output=args.output)
    assert (args.min_cutoff, args.filter_beta) == (OneEuroParams().min_cutoff, OneEuroParams().beta)
    assert (config.min_cutoff, config.filter_beta) == (OneEuroParams().min_cutoff, OneEuroParams().beta)
