"""``physrig preview``: the rig performing a scripted sequence of expressions, to MP4."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline._progress import progress_bar

DEFAULT_EXPRESSIONS = (
    "jawOpen", "mouthSmileLeft+mouthSmileRight", "eyeBlinkLeft+eyeBlinkRight", "browInnerUp",
    "mouthPucker", "cheekPuff", "mouthFunnel", "tongueOut",
)


@dataclass(frozen=True)
class PreviewConfig:
    """Options of ``physrig preview``.

    Attributes
    ----------
    output : Path
        The MP4 to write.
    rig : Path or None
        Rig file (.npz or .glb); None for the default head.
    expressions : tuple of str
        Steps in order; a step is one name or names joined by ``+`` (played together).
    width, height : int
        Frame size, pixels.
    fps : float
        Frame rate.
    seconds_per_expression : float
        Duration of each step: eased in, held, eased out.
    head_turn_deg : float
        Amplitude of the head's slow turn (yaw; pitch is a third of it).
    samples : int
        MSAA samples (EGL only).
    """

    output: Path
    rig: Path | None = None
    expressions: tuple[str, ...] = DEFAULT_EXPRESSIONS
    width: int = 640
    height: int = 480
    fps: float = 30.0
    seconds_per_expression: float = 1.0
    head_turn_deg: float = 10.0
    samples: int = 0


def _ease(x: np.ndarray) -> np.ndarray:
    """Smoothstep on [0, 1]: zero slope at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def expression_schedule(names: list[str], steps: tuple[str, ...], fps: float, seconds: float) -> np.ndarray:
    """Weights over time: each step eased in over its first third, held, eased out over its last.

    Parameters
    ----------
    names : list of str
        The rig's K blendshape names.
    steps : tuple of str
        Steps; ``"a+b"`` plays a and b together.

    Returns
    -------
    ndarray, float64, (T, K)
        With ``T = round(len(steps) * seconds * fps)``; weights in [0, 1].
    """
    from physrig import UnknownExpressionError

    index = {n: i for i, n in enumerate(names)}
    groups = []
    for step in steps:
        ids = []
        for name in step.split("+"):
            name = name.strip()
            if name not in index:
                raise UnknownExpressionError(
                    f"unknown expression {name!r}; the rig has: {', '.join(names)}" if names else
                    "the rig has no expressions (a mesh with no blendshapes); give it the 52 with "
                    "`physrig clone --target MESH` first")
            ids.append(index[name])
        groups.append(ids)
    per = max(1, round(seconds * fps))
    T = per * len(groups)
    W = np.zeros((T, len(names)))
    phase = (np.arange(per) + 0.5) / per
    envelope = np.minimum(_ease(3.0 * phase), _ease(3.0 * (1.0 - phase)))
    for s, ids in enumerate(groups):
        W[s * per:(s + 1) * per, ids] = envelope[:, None]
    return W


def head_turn(T: int, fps: float, amplitude_deg: float) -> np.ndarray:
    """A slow head turn: yaw ``amplitude·sin``, pitch a third of it, period 4 s.

    Returns
    -------
    ndarray, float64, (T, 4, 4)
        Rigid transforms, rig space to world space (rotation about the rig origin).
    """
    t = np.arange(T) / fps
    yaw = np.radians(amplitude_deg) * np.sin(2 * math.pi * t / 4.0)
    pitch = np.radians(amplitude_deg / 3.0) * np.sin(2 * math.pi * t / 4.0 + 1.0)
    poses = np.tile(np.eye(4), (T, 1, 1))
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    Ry = np.zeros((T, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = cy, sy, 1, -sy, cy
    Rx = np.zeros((T, 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1, cp, -sp, sp, cp
    poses[:, :3, :3] = Ry @ Rx
    return poses


def run_preview(config: PreviewConfig, rigs: list | None = None) -> int:
    """Render the preview; returns the number of frames written.

    ``rigs``: rigs to show side by side, each at the configured size, all performing the
    same weights (they must share blendshape names); default the configured rig alone.
    """
    from contextlib import ExitStack

    from pipeline._assets import default_rig_path
    from render import FaceRenderer, Mp4Writer, RenderOptions
    from rig import load_rig

    options = RenderOptions(width=config.width, height=config.height, samples=config.samples)
    if rigs is None:
        rigs = [load_rig(config.rig if config.rig is not None else default_rig_path())]
    names = rigs[0].names
    weights = expression_schedule(names, config.expressions, config.fps, config.seconds_per_expression)
    poses = head_turn(len(weights), config.fps, config.head_turn_deg)
    with ExitStack() as stack:
        writer = stack.enter_context(Mp4Writer(config.output, config.fps, options.width * len(rigs), options.height))
        renderers = [stack.enter_context(FaceRenderer(r.neutral, r.faces, r.face_part, r.part_names, options))
                     for r in rigs]
        advance = stack.enter_context(progress_bar("preview", len(weights)))
        for w, pose in zip(weights, poses):
            frames = [renderer.render(r.evaluate(w), pose).color for r, renderer in zip(rigs, renderers)]
            writer.write(np.hstack(frames) if len(frames) > 1 else frames[0])
            advance()
    return len(weights)
