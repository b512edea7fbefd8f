"""The picture end's work: what it is given (:class:`PresentSpec` once, a :class:`Shot` a
frame, both picklable) and what it does with them (:class:`Presenter`: render, composite,
write the MP4 and the point cache). :mod:`pipeline._present` runs it in a process of its
own; the sequential baseline runs it in-process."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class PresentSpec:
    """Everything the picture end needs, picklable.

    ``neutral``, ``faces``, ``face_part``, ``part_names``: the character; ``options``: the
    render's RenderOptions; ``layout``: "side-by-side" or "render"; ``size``: the output
    frame (width, height); ``video``: the MP4 to write; ``pc2`` and ``order``: the point
    cache and its vertex order (GLB/Blender); ``start``: seconds added to the time label;
    ``paint``: the skin's lips and brows (:func:`rig.face_paint`), None for none.
    """

    neutral: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_names: list[str]
    options: object
    layout: str
    size: tuple[int, int]
    fps: float
    video: Path
    pc2: Path | None
    order: np.ndarray
    start: float = 0.0
    paint: np.ndarray | None = None

    @property
    def panel_shape(self) -> tuple[int, int, int] | None:
        """The left panel's shape (height, width, 3), None when there is none."""
        if self.layout != "side-by-side":
            return None
        return (self.size[1], self.size[0] - self.options.width, 3)


@dataclass
class Shot:
    """One frame for the picture end: the left panel (already at its output size) with its
    landmarks in panel pixels, the surface (rig space) and the head's turn (OpenGL axes,
    None for none). Between processes the panel travels in shared memory: ``panel`` is
    then None and ``slot`` says where it is."""

    index: int
    time: float
    panel: np.ndarray | None
    landmarks: np.ndarray | None
    surface: np.ndarray
    rotation: np.ndarray | None
    present: bool
    slot: int | None = None


class Presenter:
    """Renders, composites and writes frames (the render and encode stages)."""

    def __init__(self, spec: PresentSpec):
        self.spec = spec
        self._renderer = None
        self._writers: dict = {}

    def open_render(self) -> None:
        from render import FaceRenderer

        s = self.spec
        self._renderer = FaceRenderer(s.neutral, s.faces, s.face_part, s.part_names, s.options, depth=False,
                                      paint=s.paint)
        # llvmpipe compiles its shaders at the first draw: do it now, while the parent still
        # tracks the warm-up, not when the first frame is waited for.
        self._renderer.render(s.neutral)

    def render(self, shot: Shot) -> np.ndarray:
        """The output frame (height, width, 3) uint8 of ``shot``."""
        import cv2

        from render import draw_landmarks

        pose = np.eye(4)
        if shot.rotation is not None:
            pose[:3, :3] = shot.rotation
        face = self._renderer.render(shot.surface, pose).color
        if self.spec.layout == "side-by-side":
            left = shot.panel
            if shot.landmarks is not None:
                left = draw_landmarks(left.copy(), shot.landmarks)
            image = np.hstack([left, face])
        else:
            image = face.copy()
        label = f"{shot.time + self.spec.start:7.2f} s" + ("" if shot.present else "  no face")
        h = image.shape[0]
        cv2.putText(image, label, (10, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        return image

    def close_render(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def open_encode(self) -> None:
        from export import Pc2Writer
        from render import Mp4Writer

        s = self.spec
        # One x264 thread: the other stages fill the cores; one thread costs the least CPU.
        # "ultrafast": half the CPU time of "superfast" at the same quality, for more bytes.
        self._writers["mp4"] = Mp4Writer(s.video, s.fps, s.size[0], s.size[1], crf=20, preset="ultrafast", threads=1)
        if s.pc2 is not None:
            self._writers["pc2"] = Pc2Writer(s.pc2, len(s.order))

    def encode(self, shot: Shot, image: np.ndarray) -> None:
        from export import rig_to_blender

        self._writers["mp4"].write(image)
        if "pc2" in self._writers:
            self._writers["pc2"].write(rig_to_blender(shot.surface, self.spec.order))

    def close_encode(self, keep: bool) -> None:
        writers, self._writers = self._writers, {}
        for w in writers.values():
            w.close(keep=keep)
