"""``physrig synth``: synthetic performances with exact ground truth.

A rig performs a random sequence of expressions (shapes acting together as faces do:
blink with squint, smile with cheek squint) while the head turns and moves; physrig
renders it to video as ``physrig animate`` draws the character (its shading, framing and
paint), and writes beside it the ground truth: weights per frame, the head
pose, the camera, and the 2-D landmarks projected from the rig's landmark embedding (its
surface points; where the tracker puts its landmarks differs by its sliding, which the
embedding measures and the fit of tracked landmarks models).
The tests of the fit and of ``physrig animate`` run on these.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from physrig.axes import CV_TO_GL
from pipeline._progress import progress_bar



@dataclass(frozen=True)
class SynthConfig:
    """Options of ``physrig synth``.

    Attributes
    ----------
    output : Path
        Folder for ``video.mp4`` and ``truth.npz``.
    rig : Path or None
        The performer (default: the built-in head).
    seconds, fps : float
    width, height : int
    seed : int
        The performance's random seed.
    yaw_deg, pitch_deg : float
        Amplitude of the head's turning.
    translation : float
        Amplitude of the head's movement, metres.
    noise : float
        Gaussian pixel noise added to each frame (standard deviation, 0-255 levels).
    neutral_seconds : float
        A neutral, still start (for actor calibration).
    """

    output: Path
    rig: Path | None = None
    seconds: float = 3.0
    fps: float = 30.0
    width: int = 640
    height: int = 480
    seed: int = 0
    yaw_deg: float = 30.0
    pitch_deg: float = 20.0
    translation: float = 0.02
    noise: float = 0.0
    neutral_seconds: float = 0.0


def expressions() -> list[dict]:
    return json.loads(resources.files("pipeline").joinpath("data/expressions.json").read_text())["expressions"]


def performance(names: list[str], T: int, fps: float, rng: np.random.Generator, start: int = 0) -> np.ndarray:
    """Weights (T, K) in [0, 1]: expressions eased in and out at random times, blinks every 1-3 s."""
    index = {n: i for i, n in enumerate(names)}
    table = [e for e in expressions() if all(s in index for s in e["shapes"])]
    W = np.zeros((T, len(names)))
    t = np.arange(T) / fps

    def add(expr, t0, amp):
        dur = expr["duration"] * rng.uniform(0.8, 1.3)
        phase = (t - t0) / dur
        env = np.where((phase > 0) & (phase < 1), np.sin(np.pi * np.clip(phase, 0, 1)) ** 2, 0.0)
        for shape, strength in expr["shapes"].items():
            W[:, index[shape]] += amp * strength * env

    blink = next(e for e in table if e["name"] == "blink")
    others = [e for e in table if e["name"] != "blink"]
    t0 = start / fps + rng.uniform(0.0, 0.3)
    while t0 < T / fps:
        add(others[rng.integers(len(others))], t0, rng.uniform(0.6, 1.0))
        t0 += rng.uniform(0.5, 0.9)
    tb = start / fps + rng.uniform(0.3, 1.5)
    while tb < T / fps:
        add(blink, tb, 1.0)
        tb += rng.uniform(1.0, 3.0)
    return np.clip(W, 0.0, 1.0)


def head_motion(T: int, fps: float, rng: np.random.Generator, yaw_deg: float, pitch_deg: float,
                translation: float, start: int = 0) -> np.ndarray:
    """World-from-rig poses (T, 4, 4): smooth turns within ±yaw/±pitch (a little roll) and movement."""
    t = np.arange(T) / fps
    ramp = np.clip((np.arange(T) - start) / max(fps * 0.5, 1), 0, 1)  # still during the neutral start

    def wave(amp):
        f1, f2 = rng.uniform(0.15, 0.4), rng.uniform(0.4, 0.9)
        p1, p2 = rng.uniform(0, 2 * np.pi, 2)
        return ramp * amp * (0.7 * np.sin(2 * np.pi * f1 * t + p1) + 0.3 * np.sin(2 * np.pi * f2 * t + p2))

    yaw, pitch, roll = np.radians(wave(yaw_deg)), np.radians(wave(pitch_deg)), np.radians(wave(5.0))
    P = np.tile(np.eye(4), (T, 1, 1))
    for k in range(T):
        cy, sy, cp, sp, cr, sr = (math.cos(yaw[k]), math.sin(yaw[k]), math.cos(pitch[k]), math.sin(pitch[k]),
                                  math.cos(roll[k]), math.sin(roll[k]))
        Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
        Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
        P[k, :3, :3] = Ry @ Rx @ Rz
    P[:, 0, 3], P[:, 1, 3], P[:, 2, 3] = wave(translation), wave(translation), wave(translation)
    return P


def camera_from_world(camera) -> np.ndarray:
    """(4, 4) OpenCV camera-from-world for a renderer :class:`render.Camera`."""
    M = np.eye(4)
    M[:3] = CV_TO_GL @ np.linalg.inv(camera.pose)[:3]  # its own inverse: OpenGL's axes to OpenCV's
    return M


def run_synth(config: SynthConfig) -> Path:
    """Render the performance and write ``video.mp4`` and ``truth.npz`` into ``config.output``."""
    from physrig.io import atomic_output, check_writable
    from pipeline._assets import default_rig_path
    from pipeline._embed import ensure_embedding
    from pipeline._look import render_options
    from render import FaceRenderer, Mp4Writer
    from rig import face_paint, load_rig

    out = Path(config.output)
    check_writable(out / "truth.npz", "ground truth")
    rig = ensure_embedding(load_rig(config.rig if config.rig is not None else default_rig_path()))
    rng = np.random.default_rng(config.seed)
    T = max(1, round(config.seconds * config.fps))
    start = round(config.neutral_seconds * config.fps)
    W = performance(rig.names, T, config.fps, rng, start)
    W[:start] = 0.0
    poses = head_motion(T, config.fps, rng, config.yaw_deg, config.pitch_deg, config.translation, start)
    options = render_options(config.width, config.height)
    lm2d = np.zeros((T, len(rig.embedding.triangle), 2))
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, options, depth=False,
                      paint=face_paint(rig)) as renderer, \
            Mp4Writer(out / "video.mp4", config.fps, config.width, config.height) as writer, \
            progress_bar("synth", T) as advance:
        cam = renderer.camera
        C = camera_from_world(cam)
        for k in range(T):
            V = rig.evaluate(W[k])
            frame = renderer.render(V, poses[k]).color
            if config.noise > 0:
                frame = np.clip(frame + rng.normal(0, config.noise, frame.shape), 0, 255).astype(np.uint8)
            writer.write(frame)
            pts = rig.embedding.points(V, rig.faces)
            lm2d[k] = cam.project(pts @ poses[k][:3, :3].T + poses[k][:3, 3])[0]
            advance()
    with atomic_output(out / "truth.npz", "ground truth") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, weights=W, names=np.asarray(rig.names), pose_world=poses,
                            pose_camera=C @ poses, K=cam.intrinsics(), landmarks=lm2d.astype(np.float32),
                            timestamps=np.arange(T) / config.fps, frame_size=np.array([config.width, config.height]),
                            neutral_frames=np.int64(start), landmark_triangle=rig.embedding.triangle,
                            landmark_bary=rig.embedding.bary)
    return out
