"""``physrig synth`` -> ``physrig track`` -> ``physrig solve``: the real chain on synthetic video."""

import csv

import numpy as np
import pytest

from physrig import NoFaceError, RigFormatError
from rig import load_performance, observable_shapes, solve_track
from tests.conftest import assert_clean_failure
from tracking import Track, load_track, save_track


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """A 3-s performance with a neutral first second, rendered, then tracked by the CLI."""
    from tests.conftest import run_physrig

    d = tmp_path_factory.mktemp("chain")
    proc = run_physrig("synth", "-o", d, "--seconds", "3", "--neutral-seconds", "1", "--random-state", "3")
    assert proc.returncode == 0, proc.stderr
    proc = run_physrig("track", d / "video.mp4", "-o", d / "track.npz")
    assert proc.returncode == 0, proc.stderr
    return d, dict(np.load(d / "truth.npz"))


@pytest.fixture(scope="module")
def rig():
    from pipeline import default_rig_path
    from pipeline import ensure_embedding
    from rig import load_rig

    return ensure_embedding(load_rig(default_rig_path()))


def test_synthetic_truth_is_consistent(chain, rig):
    d, truth = chain
    T = len(truth["weights"])
    assert T == 90 and truth["landmarks"].shape == (T, 478, 2)
    assert np.abs(truth["weights"][:30]).max() == 0  # the neutral start
    assert truth["weights"].max() > 0.5 and (truth["weights"] >= 0).all() and (truth["weights"] <= 1).all()
    # The truth's landmarks are its embedding's surface points projected through its camera and pose.
    from rig import LandmarkEmbedding

    emb = LandmarkEmbedding(truth["landmark_triangle"], truth["landmark_bary"], np.ones(478, bool))
    k = 50
    P = emb.points(rig.evaluate(truth["weights"][k]), rig.faces)
    X = P @ truth["pose_camera"][k][:3, :3].T + truth["pose_camera"][k][:3, 3]
    uv = X[:, :2] / X[:, 2:] * truth["K"][0, 0] + truth["K"][:2, 2]
    np.testing.assert_allclose(uv, truth["landmarks"][k], atol=1e-3)


def test_video_to_weights_through_the_tracker(chain, rig):
    d, truth = chain
    track = load_track(d / "track.npz")
    assert track.present.all()
    perf = solve_track(track, rig, focal=float(truth["K"][0, 0]), neutral=(0.0, 0.9))
    err = np.abs(perf.weights - truth["weights"])
    obs = observable_shapes(rig)
    # Observable: some landmark moves by 1 mm as the tracker sees the shape (measured on
    # renders when the embedding was built). Few are not: cheekSquint, which the tracker
    # barely follows, and no others on the default head.
    assert sum(not o for o in obs) <= 4
    assert err[:, obs].mean() <= 0.05
    rot = [np.degrees(np.arccos(np.clip((np.trace(perf.pose[k, :3, :3] @ truth["pose_camera"][k][:3, :3].T) - 1) / 2,
                                        -1, 1))) for k in range(len(err))]
    # benchmarks/chain.py reports this clip and two others: median 0.5-1.2°, 90th percentile
    # 1.3-2.3°, max 1.9-3.5° (the tracker's own error on expressive, turned frames).
    assert np.median(rot) <= 1.0 and np.percentile(rot, 90) <= 2.0
    assert np.nanmedian(perf.residual) < 3.0


def test_absent_and_nan_frames_are_marked_and_the_rest_fitted(chain, rig):
    d, truth = chain
    track = load_track(d / "track.npz")
    pts = track.landmarks.copy()
    pts[10] = np.nan
    pts[11, :, 0] = np.nan
    broken = Track(pts, pts, track.presence, track.timestamps, track.frame_size, track.source)
    perf = solve_track(broken, rig, focal=float(truth["K"][0, 0]), calibrate_actor=False)
    assert not perf.present[10] and not perf.present[11] and perf.present[12:].all() and perf.present[:10].all()
    assert np.isnan(perf.weights[10]).all()


def test_bad_tracks_and_rigs(chain, rig):
    d, truth = chain
    track = load_track(d / "track.npz")
    empty = Track(np.full_like(track.landmarks, np.nan), track.raw_landmarks, track.presence, track.timestamps,
                  track.frame_size, track.source)
    with pytest.raises(NoFaceError, match="no frame with a face"):
        solve_track(empty, rig)
    short = Track(track.landmarks[:, :468], track.raw_landmarks[:, :468], track.presence, track.timestamps,
                  track.frame_size, track.source)
    with pytest.raises(RigFormatError, match="468 landmarks per frame, the rig's embedding 478"):
        solve_track(short, rig)
    from dataclasses import replace

    with pytest.raises(RigFormatError, match="no landmark embedding; build one with `physrig embed"):
        solve_track(track, replace(rig, embedding=None))


def test_solve_cli_writes_performance_and_live_link_csv(chain, physrig, tmp_path):
    d, truth = chain
    proc = physrig("solve", d / "track.npz", "-o", tmp_path / "p.npz", "--csv", tmp_path / "w.csv",
                   "--focal", str(float(truth["K"][0, 0])), "--neutral", "0:0.9")
    assert proc.returncode == 0, proc.stderr
    perf = load_performance(tmp_path / "p.npz")
    assert perf.weights.shape == (90, 52) and perf.pose.shape == (90, 4, 4)
    with open(tmp_path / "w.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:4] == ["Timecode", "BlendShapeCount", "EyeBlinkLeft", "EyeLookDownLeft"]
    assert rows[0][-9:-6] == ["HeadYaw", "HeadPitch", "HeadRoll"] and len(rows[0]) == 63
    # 90 frames at 30 fps, 0 to 2.967 s, resampled to Live Link Face's 60 fps: 179 rows of 61 values.
    assert len(rows) == 1 + 179 and rows[1][1] == "61" and rows[61][0] == "00:00:01:00.000"


def test_solve_cli_bad_input(physrig, tmp_path, chain):
    d, _ = chain
    track = load_track(d / "track.npz")
    save_track(tmp_path / "empty.npz", Track(np.full_like(track.landmarks, np.nan), track.raw_landmarks,
                                             track.presence, track.timestamps, track.frame_size, track.source))
    assert_clean_failure(physrig("solve", tmp_path / "empty.npz", "-o", tmp_path / "p.npz"), r"no frame with a face")
    assert_clean_failure(physrig("solve", tmp_path / "nope.npz", "-o", tmp_path / "p.npz"), r"track file not found")
    assert_clean_failure(physrig("solve", d / "track.npz", "--neutral", "5:1", "-o", tmp_path / "p.npz"),
                         r"--neutral.*START < END")
    assert not (tmp_path / "p.npz").exists()


def test_focal_length_is_estimated_from_the_landmarks(chain, rig):
    # The synthetic camera's focal length is known exactly. From its true landmarks (with
    # 0.5 px of noise) the estimate is within 3%. From the tracker's it is weak (the known
    # limit: -18% on this clip's first 2 s, -7%..+22% on others, as before the search was
    # sped up); the bound only guards against worse.
    from rig import estimate_focal

    d, truth = chain
    f_true = float(truth["K"][0, 0])
    w, h = (int(v) for v in truth["frame_size"])
    frames = np.arange(60)
    noisy = truth["landmarks"] + np.random.default_rng(0).normal(0.0, 0.5, truth["landmarks"].shape)
    assert abs(estimate_focal(rig, noisy, frames, w, h) / f_true - 1) <= 0.03
    tracked = load_track(d / "track.npz").landmarks.astype(np.float64)
    assert abs(estimate_focal(rig, tracked, frames, w, h) / f_true - 1) <= 0.25


def test_the_streaming_solve_estimates_the_focal_length_of_its_warm_up(chain, rig):
    # OnlineSolver scans its sample frames as they arrive, foretelling which they are from
    # the frame step. Its focal length must be exactly the one-shot estimate over the
    # warm-up's first 1.5 s, known by the frame that ends them (not at the warm-up's end,
    # two seconds in), whether the guess holds (every frame has a face) or fails (faces
    # missing at the start shift the sample: those frames are scanned at the estimate).
    from rig import OnlineSolver, estimate_focal

    d, truth = chain
    w, h = (int(v) for v in truth["frame_size"])
    track = load_track(d / "track.npz")
    landmarks = track.landmarks.astype(np.float64)
    for missing in (0, 7):
        solver = OnlineSolver(rig, (w, h), calibrate_actor=False)
        held, known = 0, None
        for k, (t, l) in enumerate(zip(track.timestamps, landmarks)):
            held += 1
            out = list(solver.push(k, float(t), np.full_like(l, np.nan) if k < missing else l))
            if known is None and solver.focal is not None:
                known = held
            if out:
                break
        assert known == 46  # 1.5 s at 30 fps, and the frame that ends them
        assert held == 61  # the warm-up: two seconds, and the frame that ends them
        present = np.arange(missing, known)
        assert solver.focal == estimate_focal(rig, landmarks[:known], present, w, h)


def test_parabolic_minimum_finds_a_smooth_minimum_in_few_evaluations():
    # The focal length's refinement: a smooth, asymmetric bowl bracketed by a coarse scan,
    # its minimum at 0.3 found to the tolerance (0.01) in at most 6 evaluations (golden
    # sections to the same width take 9).
    from rig._solve import _parabolic_minimum

    calls = []

    def cost(x):
        calls.append(x)
        return (x - 0.3) ** 2 + 0.5 * (x - 0.3) ** 3 + 1.0

    xs = [0.0, 0.25, 0.7]
    found = _parabolic_minimum(cost, xs, [cost(x) for x in xs], 0.01)
    calls = calls[3:]
    assert abs(found - 0.3) <= 0.01
    assert len(calls) <= 6


def test_the_csv_carries_the_gaze_of_real_footage(footage, physrig, tmp_path):
    """d0: a man glancing to the side. The solve's Live Link CSV counts 61 values, its rows
    are at 60 fps over the clip, and its eye columns follow the glance (both eyes turn,
    by more than 5 degrees at some point); the weights' eyeLook channels are what drove them."""
    track, perf, out = tmp_path / "t.npz", tmp_path / "p.npz", tmp_path / "w.csv"
    assert physrig("track", footage / "d0.mp4", "-o", track).returncode == 0
    proc = physrig("solve", track, "-o", perf, "--csv", out)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.reader(out.open()))
    header, body = rows[0], rows[1:]
    assert {r[1] for r in body} == {"61"} and all(len(r) == 63 for r in body)
    assert len(body) == int(77 / 25 * 60) + 1  # 78 frames at 25 fps: 0 to 3.08 s at 60 fps
    values = np.array([[float(v) for v in r[2:]] for r in body])
    col = {name: header.index(name) - 2 for name in header[2:]}
    for eye in ("LeftEyeYaw", "RightEyeYaw"):
        assert np.abs(values[:, col[eye]]).max() > np.radians(5), eye
    looks = [c for c in col if c.startswith("EyeLook")]
    assert values[:, [col[c] for c in looks]].max() > 0.2


def test_tracks_carry_the_network_scores_and_old_tracks_still_load(chain, tmp_path):
    from dataclasses import replace

    from tracking._blendshapes import NAMES

    d, truth = chain
    track = load_track(d / "track.npz")
    assert track.scores.shape == (90, len(NAMES)) and np.isfinite(track.scores).all()
    # The synthetic performance's strongest jawOpen frames read as more open than its neutral start.
    jaw = truth["weights"][:, list(truth["names"]).index("jawOpen")]
    scored = track.scores_for(["jawOpen", "tongueOut"])
    assert np.isnan(scored[:, 1]).all()
    if jaw.max() > 0.5:
        assert scored[jaw > 0.5, 0].mean() > scored[:30, 0].mean() + 0.2
    # A track file written before the scores (format 1) is read, without scores.
    z = dict(np.load(d / "track.npz"))
    z.pop("scores")
    z["format_version"] = np.int64(1)
    np.savez(tmp_path / "old.npz", **z)
    old = load_track(tmp_path / "old.npz")
    assert old.scores is None and old.scores_for(NAMES) is None
    np.testing.assert_array_equal(old.landmarks, track.landmarks)
    bad = replace(track, scores=track.scores[:, :10])
    save_track(tmp_path / "bad.npz", bad)
    with pytest.raises(RigFormatError, match="its scores are"):
        load_track(tmp_path / "bad.npz")


def test_scores_measure_from_the_neutral_frames(rig):
    from dataclasses import replace

    from rig._fit import from_rest
    from rig._solve import neutral_scores

    scores = np.array([[0.2, 0.0, np.nan], [0.2, 0.1, np.nan], [0.6, 1.0, np.nan], [1.0, 0.05, np.nan],
                       [0.1, 0.5, np.nan]])
    plain = replace(rig.embedding, view_scores=None)  # no view measured: the rest is the plain median
    front = (np.eye(3), np.array([0.0, 0.0, 0.8]))
    rest = neutral_scores(plain, scores[:2], [front, front])
    np.testing.assert_allclose(rest, [0.2, 0.05, 0.0])  # a shape never scored rests at 0
    got = from_rest(scores, rest)
    np.testing.assert_allclose(got[:, 0], [0.0, 0.0, 0.5, 1.0, 0.0])  # (s - 0.2) / 0.8, clipped at 0
    np.testing.assert_allclose(got[:, 1], [0.0, 0.05 / 0.95, 1.0, 0.0, 0.45 / 0.95])
    assert np.isnan(got[:, 2]).all()


def test_a_turned_neutral_is_not_read_as_an_expression(rig):
    """The blendshape network reads the rig's own neutral, tipped back or turned, as eyes
    looking up or aside (0.2-0.7 at 20-30 degrees); the fit's prior removes what the
    network reads into the view (measured on the view grid, here between its directions:
    three views and their mirror images). The largest false weight's median over them
    halves (measured 0.13-0.16 against 0.33-0.39 without); tipped forward, some browDown
    is left (up to 0.3), where the network's reading changes faster than the grid's
    20-degree steps follow."""
    from dataclasses import replace

    from pipeline._look import render_options
    from pipeline._poses import view_pose
    from render import FaceRenderer
    from rig import SubspaceFitter, face_paint
    from tracking import FaceTracker, scores_for

    emb = rig.embedding
    centre = list(emb.view_yaw).index(0.0), list(emb.view_pitch).index(0.0)
    front = np.nan_to_num(emb.view_scores[centre])  # as calibrated on the frontal neutral
    blind = replace(rig, embedding=replace(emb, view_scores=None))
    looks = [k for k, n in enumerate(rig.names) if n.startswith("eyeLook")]
    with_view, without, without_looks = [], [], []
    views = [(10.0, 22.0), (-15.0, -20.0), (25.0, 5.0)]
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, render_options(640, 480), depth=False,
                      paint=face_paint(rig)) as r:  # as the embedding's view scores were measured
        for yaw, pitch in views + [(-yaw, pitch) for yaw, pitch in views]:
            frame, K = r.render(rig.neutral, view_pose(-yaw, pitch)).color, r.camera.intrinsics()
            with FaceTracker() as tracker:
                seen = tracker.detect_for_video(frame, 0.0)
            scores = scores_for(rig.names, seen.scores)
            with_view.append(SubspaceFitter(rig, K, rest_scores=front).fit(seen.landmarks, scores=scores).weights.max())
            alone = SubspaceFitter(blind, K, rest_scores=front).fit(seen.landmarks, scores=scores).weights
            without.append(alone.max())
            without_looks.append(alone[looks].max())
    assert np.median(without_looks) >= 0.25  # what the view alone made of it
    assert np.median(with_view) <= 0.2, with_view
    assert np.median(with_view) <= 0.6 * np.median(without), (with_view, without)


def test_the_network_prior_changes_the_solve_and_nu_0_is_the_landmarks_alone(chain, rig):
    from dataclasses import replace

    from rig import FitOptions

    d, truth = chain
    track = load_track(d / "track.npz")
    f = float(truth["K"][0, 0])
    without = solve_track(replace(track, scores=None), rig, focal=f, neutral=(0.0, 0.9))
    off = solve_track(track, rig, focal=f, neutral=(0.0, 0.9), options=FitOptions(learned=0.0))
    on = solve_track(track, rig, focal=f, neutral=(0.0, 0.9))
    np.testing.assert_array_equal(off.weights, without.weights)
    assert np.abs(on.weights - without.weights).max() > 0.05
    # On physrig's own render the network's reading, inverted through the rig's measured
    # response, keeps the weights as close to the truth as the landmarks alone (within 0.01).
    obs = observable_shapes(rig)
    err = lambda p: float(np.abs(p.weights - truth["weights"])[:, obs].mean())  # noqa: E731
    assert err(on) <= err(without) + 0.01
