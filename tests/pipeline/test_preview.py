"""``physrig preview``: the expression schedule, and the command end to end on a few frames."""

import av
import numpy as np
import pytest

from physrig import UnknownExpressionError
from pipeline import expression_schedule, head_turn
from tests.conftest import assert_clean_failure

NAMES = ["jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft"]


def test_each_step_eases_in_holds_and_out():
    W = expression_schedule(NAMES, ("jawOpen", "mouthSmileLeft+mouthSmileRight"), fps=30, seconds=1.0)
    assert W.shape == (60, 4)
    jaw = W[:30, 0]
    assert jaw[0] < 0.05 and jaw[-1] < 0.05  # starts and ends near neutral
    np.testing.assert_allclose(jaw[10:20], 1.0)  # held through the middle third
    np.testing.assert_allclose(jaw, jaw[::-1], atol=1e-12)  # in and out mirror each other
    assert np.all(np.diff(jaw[:15]) >= 0)
    np.testing.assert_array_equal(W[30:, 1], W[30:, 2])  # "+" plays shapes together
    assert W[30:, 0].max() == 0 and W[:, 3].max() == 0
    assert W.min() >= 0 and W.max() <= 1


def test_unknown_name_in_a_step_is_named():
    with pytest.raises(UnknownExpressionError, match="'smirk'"):
        expression_schedule(NAMES, ("jawOpen+smirk",), 30, 1.0)


def test_head_turn_is_a_rotation():
    P = head_turn(50, 30.0, 15.0)
    R = P[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    yaw = np.degrees(np.arctan2(R[:, 0, 2], R[:, 2, 2]))
    assert 10 < np.abs(yaw).max() <= 15.0 + 1e-9


def test_preview_writes_the_scheduled_frames(physrig, tmp_path):
    out = tmp_path / "p.mp4"
    proc = physrig("preview", "--expressions", "jawOpen,mouthSmileLeft+mouthSmileRight", "--seconds", "0.2",
                   "--fps", "20", "--size", "160x120", "-o", out)
    assert proc.returncode == 0, proc.stderr
    with av.open(str(out)) as c:
        s = c.streams.video[0]
        frames = list(c.decode(video=0))
        assert s.average_rate == 20
    assert len(frames) == 8  # 2 steps x 0.2 s x 20 fps
    assert (frames[0].width, frames[0].height) == (160, 120)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.mp4"]


def test_bad_size_flag_is_one_line(physrig, tmp_path):
    assert_clean_failure(physrig("preview", "--size", "640by480", "-o", tmp_path / "x.mp4"), r"--size.*WIDTHxHEIGHT")
    assert_clean_failure(physrig("preview", "--fps", "0", "-o", tmp_path / "x.mp4"), r"--fps.*above 0")
    assert not list(tmp_path.iterdir())


def test_msaa_samples_beyond_the_platform_are_refused_with_what_it_gives(physrig, tmp_path):
    """--samples 8 renders where the OpenGL platform gives 8, and is otherwise refused in one
    line naming the most it gives; that count then renders."""
    import re

    common = ["preview", "--expressions", "jawOpen", "--seconds", "0.1", "--size", "64x64"]
    proc = physrig(*common, "--samples", "8", "-o", tmp_path / "a.mp4")
    if proc.returncode != 0:
        assert_clean_failure(proc, r"8 MSAA samples asked, .* gives at most \d+; use --samples [024]")
        assert not (tmp_path / "a.mp4").exists()
        most = re.search(r"use --samples (\d)", proc.stderr).group(1)
        proc = physrig(*common, "--samples", most, "-o", tmp_path / "a.mp4")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a.mp4").is_file()
