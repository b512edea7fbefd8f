"""Video input: exact timestamps, display rotation, image folders, and bad files."""

from fractions import Fraction

import av
import cv2
import numpy as np
import pytest

from physrig import InputNotFoundError, VideoReadError
from tests.footage import write_wav
from tracking import VideoSource


def pattern(w=64, h=48, k=0):
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 2, : w // 2] = (255, 0, 0)  # a red top-left quadrant marks "up"
    img[h - 8:, :, 1] = 10 * k  # frame number in the bottom rows
    return img


def write_raw(path, frames, pts, time_base=Fraction(1, 1000)):
    with av.open(str(path), "w", format="mp4") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        s.time_base = time_base
        s.codec_context.time_base = time_base  # pts in milliseconds, irregular spacing allowed
        s.options = {"crf": "10", "bf": "0"}
        for img, p in zip(frames, pts):
            fr = av.VideoFrame.from_ndarray(img, format="rgb24")
            fr.pts = p
            fr.time_base = time_base
            for pkt in s.encode(fr):
                c.mux(pkt)
        for pkt in s.encode(None):
            c.mux(pkt)


def test_variable_frame_rate_timestamps_are_exact(tmp_path):
    pts = [0, 33, 50, 120, 121, 300]  # milliseconds, irregular
    write_raw(tmp_path / "vfr.mp4", [pattern(k=i) for i in range(6)], pts)
    with VideoSource(tmp_path / "vfr.mp4") as v:
        times = [f.time for f in v]
    np.testing.assert_allclose(times, np.array(pts) / 1000.0, atol=1e-6)


def test_display_rotation_is_applied(tmp_path):
    upright = pattern(64, 48)
    stored = np.ascontiguousarray(np.rot90(upright, k=-1))  # the sensor's picture, turned clockwise
    write_raw(tmp_path / "rot.mp4", [stored] * 3, [0, 33, 66])
    # Mark the stream "display rotated 90 degrees counter-clockwise" (a phone held upright).
    with av.open(str(tmp_path / "rot.mp4")) as src, av.open(str(tmp_path / "rot2.mp4"), "w", format="mp4") as dst:
        s = dst.add_stream_from_template(src.streams.video[0])
        s.set_display_rotation(90)
        for pkt in src.demux(src.streams.video[0]):
            if pkt.dts is not None:
                pkt.stream = s
                dst.mux(pkt)
    with VideoSource(tmp_path / "rot2.mp4") as v:
        frames = [f.rgb for f in v]
    assert frames[0].shape == upright.shape
    assert v.rotation == 90
    red = frames[0][..., 0] > 128
    assert red[:24, :32].mean() > 0.9 and red[24:, 32:].mean() < 0.1  # red is back at the top-left


def test_image_folder(tmp_path):
    for i in range(4):
        cv2.imwrite(str(tmp_path / f"f{i:03d}.png"), cv2.cvtColor(pattern(k=i), cv2.COLOR_RGB2BGR))
    with VideoSource(tmp_path, fps=25) as v:
        frames = list(v)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    np.testing.assert_allclose([f.time for f in frames], np.arange(4) / 25)
    np.testing.assert_array_equal(frames[2].rgb, pattern(k=2))


def test_bad_files(tmp_path):
    with pytest.raises(InputNotFoundError):
        VideoSource(tmp_path / "missing.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"hello, I am not a video" * 10)
    with pytest.raises(VideoReadError, match="cannot open .* as a video"):
        VideoSource(junk)
    wav = write_wav(tmp_path / "sound.wav")
    with pytest.raises(VideoReadError, match="no video stream .*audio"):
        VideoSource(wav)
    (tmp_path / "empty").mkdir()
    with pytest.raises(VideoReadError, match="holds no images"):
        VideoSource(tmp_path / "empty")


def test_truncated_file_keeps_what_decodes(tmp_path):
    write_raw(tmp_path / "whole.mp4", [pattern(k=i % 20) for i in range(60)], list(range(0, 60 * 33, 33)))
    data = (tmp_path / "whole.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) * 2 // 3])
    try:
        with VideoSource(tmp_path / "cut.mp4") as v:
            n = sum(1 for _ in v)
    except VideoReadError:
        return  # nothing decodable before the cut: a clear error is right too
    assert 0 < n < 60
