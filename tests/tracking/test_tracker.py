"""The tracking loop on real footage: jitter, lag, a face that leaves and comes back,
several faces, and physrig's own render of the default head."""

import numpy as np
import pytest

from tests.footage import place
from tracking import FaceTracker, FaceTrackerOptions


@pytest.fixture(scope="module")
def options():
    from pipeline import ensure_assets

    return FaceTrackerOptions(model_dir=ensure_assets()["face_landmarker"])


def run(options, frames, fps=30.0, **overrides):
    from dataclasses import replace

    opts = replace(options, **overrides)
    with FaceTracker(opts) as tracker:
        return [tracker.detect_for_video(f, 1000.0 * i / fps) for i, f in enumerate(frames)]


def test_timestamps_must_increase(options, astronaut):
    frame, _ = place(astronaut)
    with FaceTracker(options) as tracker:
        tracker.detect_for_video(frame, 10.0)
        with pytest.raises(ValueError, match="timestamps must increase"):
            tracker.detect_for_video(frame, 10.0)


def test_still_face_does_not_jitter(options, astronaut):
    rng = np.random.default_rng(1)
    still, _ = place(astronaut)
    frames = [np.clip(still + rng.normal(0, 4.0, still.shape), 0, 255).astype(np.uint8) for _ in range(40)]
    res = run(options, frames)
    assert all(r.present for r in res)
    raw = np.array([r.raw_landmarks for r in res])[5:]
    smooth = np.array([r.landmarks for r in res])[5:]
    rms = lambda x: float(np.sqrt(np.mean(np.sum(np.diff(x, axis=0) ** 2, axis=2))))  # noqa: E731
    # Sensor-like noise moves raw landmarks by a fraction of a pixel a frame; the
    # filter removes most of it.
    assert rms(smooth) < 0.4 * rms(raw)
    assert rms(smooth) < 0.2


def test_moving_face_lags_at_most_one_frame(options, astronaut):
    t = np.arange(60) / 30
    xs = 320 + 60 * np.sin(2 * np.pi * 1.0 * t)  # 1 Hz sway, up to 380 px/s
    frames = [place(astronaut, centre=(x, 240.0))[0] for x in xs]
    res = run(options, frames)
    assert all(r.present for r in res)
    raw = np.array([r.raw_landmarks[:, 0].mean() for r in res])
    smooth = np.array([r.landmarks[:, 0].mean() for r in res])
    a, b = raw - raw.mean(), smooth - smooth.mean()
    lags = np.arange(-5, 6)
    corr = [np.dot(a[5 - 0:55], b[5 + k:55 + k]) for k in lags]
    assert abs(lags[int(np.argmax(corr))]) <= 1


def test_face_that_leaves_and_comes_back(options, astronaut):
    xs = [320] * 10 + [1400] * 8 + [320] * 10  # out of the frame for frames 10..17
    frames = [place(astronaut, centre=(x, 240.0))[0] for x in xs]
    res = run(options, frames)
    present = [r.present for r in res]
    assert all(present[:10]) and not any(present[10:18])
    assert all(r.landmarks is None and r.raw_landmarks is None for r in res[10:18])  # no stale points
    assert all(present[19:])  # re-acquired within 2 frames (here: at once)


def test_largest_face_is_followed_and_face_index_picks_another(options, astronaut):
    big, _ = place(astronaut, centre=(200.0, 240.0), scale=1.1)
    small, _ = place(astronaut, centre=(500.0, 240.0), scale=0.75)
    frame = np.where(np.arange(640)[None, :, None] < 380, big, small).astype(np.uint8)
    frames = [frame] * 5
    first = run(options, frames)
    assert len(first[0].faces) == 2
    assert all(r.landmarks[:, 0].max() < 380 for r in first)  # the big face, on the left
    second = run(options, frames, face_index=1)
    assert all(r.landmarks[:, 0].min() > 380 for r in second)  # the small one, on the right


def test_default_head_render_is_tracked(options, tmp_path, physrig):
    # physrig's own synthetic video: the default rig through expressions, head turning.
    video = tmp_path / "head.mp4"
    proc = physrig("preview", "--expressions", "jawOpen,mouthSmileLeft+mouthSmileRight,eyeBlinkLeft+eyeBlinkRight",
                   "--seconds", "1", "--head-turn", "15", "-o", video)
    assert proc.returncode == 0, proc.stderr
    from tracking import track_video

    track = track_video(video, options)
    assert len(track) == 90
    assert track.present.mean() >= 0.99


def test_blendshape_scores_name_what_physrig_renders(options, default_rig):
    """Each tracked frame carries the blendshape network's scores, and they say what the
    default head does in physrig's own renders: its jawOpen reads as jawOpen, its
    eyeBlinkLeft as the same side's blink (both tools name the subject's sides), its
    neutral as neither, with the eyes open."""
    from render import FaceRenderer, RenderOptions
    from tracking._blendshapes import NAMES

    rig = default_rig
    frames = {}
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, list(rig.part_names), RenderOptions(640, 480)) as fr:
        for shape in (None, "jawOpen", "eyeBlinkLeft"):
            w = np.zeros(len(rig.names))
            if shape is not None:
                w[rig.names.index(shape)] = 1.0
            frames[shape] = fr.render(rig.evaluate(w), np.eye(4)).color
    scores = {}
    for shape, frame in frames.items():
        result = run(options, [frame] * 3)[-1]
        assert result.scores.shape == (len(NAMES),) and ((result.scores >= 0) & (result.scores <= 1)).all()
        scores[shape] = dict(zip(NAMES, result.scores))
    assert scores[None]["jawOpen"] < 0.1 and scores["jawOpen"]["jawOpen"] > 0.5
    # The neutral's eyes read open: no blink, no squint (issue 17's bounds, 0.15 and 0.2).
    assert max(scores[None]["eyeBlinkLeft"], scores[None]["eyeBlinkRight"]) <= 0.15
    assert max(scores[None]["eyeSquintLeft"], scores[None]["eyeSquintRight"]) <= 0.2
    assert scores["eyeBlinkLeft"]["eyeBlinkLeft"] > scores["eyeBlinkLeft"]["eyeBlinkRight"] + 0.2
