"""Render: the offscreen face renderer (pyrender on EGL/OSMesa), compositing, the MP4 writer
and audio muxing."""

from render._composite import draw_landmarks, draw_nodes
from render._gl import choose_platform, preload
from render._renderer import Camera, FaceRenderer, RenderOptions, RenderResult, frame_camera
from render._video import Mp4Writer, even_size, has_audio, mux_audio

__all__ = [
    "Camera",
    "FaceRenderer",
    "Mp4Writer",
    "RenderOptions",
    "RenderResult",
    "choose_platform",
    "draw_landmarks",
    "draw_nodes",
    "even_size",
    "frame_camera",
    "has_audio",
    "mux_audio",
    "preload",
]
