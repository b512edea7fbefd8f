"""Live Link Face CSV as its importers read it: Unreal's Live Link Face importer parses
``hh:mm:ss:frame.zzz`` by splitting at ':' and reading the last token as a fractional
frame, at a rate it infers as 60 when any frame number is above 30 (else 30); the reader
below does the same, so what it gives is what Unreal would key."""

import csv
import math
from fractions import Fraction

import numpy as np
import pytest

from export import LIVE_LINK_FPS, timecode, write_live_link_csv

#: The common source rates: film, PAL, NTSC and their doubles.
RATES = {"23.976": Fraction(24000, 1001), "25": Fraction(25), "29.97": Fraction(30000, 1001), "30": Fraction(30),
         "50": Fraction(50), "59.94": Fraction(60000, 1001), "60": Fraction(60)}


def unreal_read(path):
    """Rows of a Live Link CSV as Unreal's importer reads them: (header, times in seconds,
    values (n, count)), with its inferred 30/60 fps."""
    rows = list(csv.reader(open(path)))
    header, body = rows[0], rows[1:]
    tokens = [r[0].split(":") for r in body]
    assert all(len(t) == 4 for t in tokens)
    frames = np.array([float(t[3]) for t in tokens])
    rate = 60 if (frames > 30.0).any() else 30
    seconds = np.array([int(t[0]) * 3600 + int(t[1]) * 60 + int(t[2]) for t in tokens], dtype=np.float64)
    values = np.array([[float(v) for v in r[2:]] for r in body])
    counts = {int(r[1]) for r in body}
    return header, seconds + frames / rate, values, counts


def _source(rate: Fraction, seconds: float):
    """A source's frame times (every frame of ``seconds``) and smooth weights for two shapes."""
    T = int(seconds * rate)
    times = np.array([float(Fraction(k) / rate) for k in range(T)])
    weights = np.stack([0.5 + 0.5 * np.sin(2 * np.pi * 0.3 * times), 0.5 + 0.5 * np.cos(2 * np.pi * 0.7 * times)], 1)
    pose = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (T, 1, 1))
    return times, weights, pose


@pytest.mark.parametrize("name", sorted(RATES))
def test_ten_minutes_of_timecodes_are_unique_increasing_and_read_back_by_unreal(name, tmp_path):
    rate = RATES[name]
    times, weights, pose = _source(rate, 600.0)
    path = tmp_path / "w.csv"
    rows = write_live_link_csv(path, times, weights, ["up", "side"], pose, float(rate))
    header, t, values, counts = unreal_read(path)
    codes = [r[0] for r in list(csv.reader(open(path)))[1:]]
    assert len(codes) == rows == len(set(codes))  # unique
    assert (np.diff(t) > 0).all()  # and strictly increasing as Unreal reads them
    # At 60 fps, a row at every 1/60 s of the span: each within 1 ms of its true time, and
    # its weights those of the source at that time (linear between frames).
    n = np.arange(len(t))
    truth = n / LIVE_LINK_FPS
    assert abs(len(t) - math.floor(times[-1] * 60 + 1e-6) - 1) == 0
    assert np.abs(t - truth).max() <= 1e-3
    expected = np.stack([np.interp(truth, times, weights[:, j]) for j in range(2)], 1)
    np.testing.assert_allclose(values[:, :2], expected, atol=2e-6)
    assert counts == {2 + 9} and len(header) == 2 + 2 + 9


@pytest.mark.parametrize("name", sorted(RATES))
def test_source_rate_timecodes_are_unique_and_increasing(name, tmp_path):
    """``--csv-fps source``: a row per source frame; the timecodes, read at the source's own
    rate, give back each frame's time to a thousandth of a frame."""
    rate = RATES[name]
    times, weights, pose = _source(rate, 600.0)
    path = tmp_path / "w.csv"
    write_live_link_csv(path, times, weights, ["up", "side"], pose, float(rate), rate=None)
    body = list(csv.reader(open(path)))[1:]
    codes = [r[0] for r in body]
    assert len(codes) == len(times) == len(set(codes))
    parts = [c.split(":") for c in codes]
    read = np.array([int(h) * 3600 + int(m) * 60 + int(s) + float(f) / float(rate) for h, m, s, f in parts])
    assert (np.diff(read) > 0).all()
    assert np.abs(read - times).max() <= 1e-3 / float(rate) + 1e-12


def test_timecode_arithmetic_is_exact_at_the_ends_of_seconds():
    """The old writer truncated frame 1.99999 to 1 and wrapped its thousandths: 00:00:01:01.000 twice."""
    r = Fraction(30)
    assert [timecode(1000 * k, r) for k in (29, 30, 31, 59, 60)] == [
        "00:00:00:29.000", "00:00:01:00.000", "00:00:01:01.000", "00:00:01:29.000", "00:00:02:00.000"]
    assert timecode(1000 * 60 * 3600 * 2 + 500, Fraction(60)) == "02:00:00:00.500"
    ntsc = Fraction(30000, 1001)
    assert timecode(30 * 1000, ntsc) == "00:00:01:00.029"  # frame 30 at 29.97 is 1.001 s: 0.03 frame in


def test_rows_skip_what_has_no_face_and_the_head_turn_is_interpolated(tmp_path):
    rate = Fraction(30)
    times, weights, pose = _source(rate, 2.0)
    yaw = np.radians(np.linspace(0, 30, len(times)))  # turning at 15 deg/s about the head's up axis
    for k, a in enumerate(yaw):
        c, s = math.cos(a), math.sin(a)
        pose[k, :3, :3] = np.diag([1.0, -1.0, -1.0]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    weights[20:25] = np.nan  # no face for five frames
    path = tmp_path / "w.csv"
    write_live_link_csv(path, times, weights, ["up", "side"], pose, 30.0)
    header, t, values, _ = unreal_read(path)
    gap = (t > times[19] + 1e-9) & (t < times[25] - 1e-9)
    assert not gap.any()  # no row between two frames one of which has no face
    truth_yaw = np.interp(t, times, yaw)
    np.testing.assert_allclose(np.abs(values[:, header.index("HeadYaw") - 2]), truth_yaw, atol=1e-5)


def test_the_eye_columns_are_the_fitted_gaze(default_rig, tmp_path):
    """With eyeLookInLeft at 1 the left eye turns towards the nose by the angle the rig's
    eyeball turns (measured here on the line from its backmost vertex to its frontmost, which
    turns with it wherever it pivots; within 1.5 degrees), the right eye not at all; the eye
    yaw reads with the head's sign convention (a turn to the character's right)."""
    from rig import gaze

    K = len(default_rig.names)
    W = np.zeros((3, K))
    W[1, default_rig.index("eyeLookInLeft")] = 1.0
    W[2, default_rig.index("eyeLookUpRight")] = 1.0
    G = gaze(default_rig, W)
    path = tmp_path / "w.csv"
    pose = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (3, 1, 1))
    write_live_link_csv(path, np.arange(3) / 30.0, W, default_rig.names, pose, 30.0, G, rate=None)
    header, _, values, counts = unreal_read(path)
    col = {name: header.index(name) - 2 for name in header[2:]}
    assert counts == {61} and values.shape[1] == 61
    v = default_rig.vertices_of_part("eye_left")
    P = default_rig.neutral[v]
    front, back = int(np.argmax(P[:, 2])), int(np.argmin(P[:, 2]))
    moved = P + default_rig.deltas[default_rig.index("eyeLookInLeft"), v]
    a, b = P[front] - P[back], moved[front] - moved[back]
    turned = math.atan2(b[0], b[2]) - math.atan2(a[0], a[2])  # about +Y: negative, towards the nose (-X)
    assert turned < 0
    assert values[1, col["LeftEyeYaw"]] == pytest.approx(-turned, abs=np.radians(1.5))
    assert abs(values[1, col["RightEyeYaw"]]) < 1e-6 and abs(values[1, col["LeftEyePitch"]]) < np.radians(1)
    assert values[2, col["RightEyePitch"]] != 0 and abs(values[2, col["LeftEyePitch"]]) < 1e-6
    assert np.abs(values[0, col["LeftEyeYaw"]:]).max() < 1e-9  # looking ahead
