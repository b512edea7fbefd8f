"""How physrig draws a character: the render options of ``physrig animate``'s picture, which
the synthetic videos and the landmark embedding's measured responses share."""

from __future__ import annotations


def render_options(width: int, height: int, samples: int = 0):
    """How animate draws the character: the fast shading, the head framed closely (margin
    1.1: with a 25-degree field of view, crown to chin about 70% of the panel's height), a
    ragged neck end cut straight (lips and brows come with the character, as its paint)."""
    from render import RenderOptions

    return RenderOptions(width, height, samples=samples, shading="fast", margin=1.1, trim_neck=True)
