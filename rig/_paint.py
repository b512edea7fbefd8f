"""The look of a rig beyond its parts' colours: lips, eyebrows and lash lines painted on its
skin from its landmark embedding, and the eyes' iris texture (the renderer and the GLB share both).

A bald head of one skin colour reads poorly, to people and to a face tracker reading the
render (MediaPipe takes a browless forehead for raised brows, and finds the lip line on
colour as much as on shape). The embedding says where MediaPipe's lip and brow landmarks
lie on the rig; the skin vertices inside those outlines, seen from the front, get a lip or
a brow colour, with a soft edge, and where the rig has eyes a dark band above each upper
lid's margin marks its edge as lashes do. Inside the mouth, the skin behind the lips and the teeth
and tongue darken with depth (:func:`mouth_shade`), as a cavity's inside is in shadow. The
result multiplies the parts' base colours (glTF's COLOR_0), so the renderer and the GLB
show the same.
"""

from __future__ import annotations

import numpy as np

from rig._mesh import vertex_normals
from rig._rig import part_material, part_role

# MediaPipe Face Mesh landmark indices, in order around each outline.
LIPS_OUTER = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291, 375, 321, 405, 314, 17, 84, 181, 91, 146)
BROWS = (
    (70, 63, 105, 66, 107, 55, 65, 52, 53, 46),  # the performer's right brow: upper row, then lower back
    (300, 293, 334, 296, 336, 285, 295, 282, 283, 276),
)
#: Each upper lid's margin, corner to corner (FaceMesh's eye contour): the performer's right
#: eye, then the left.
UPPER_LIDS = ((33, 246, 161, 160, 159, 158, 157, 173, 133), (263, 466, 388, 387, 386, 385, 384, 398, 362))
#: Linear RGB, as part_materials.json.
LIP_COLOR = (0.56, 0.26, 0.25)
BROW_COLOR = (0.09, 0.06, 0.045)
LASH_COLOR = (0.05, 0.035, 0.03)
#: Width of the soft edge (metres): lips, brows.
LIP_FEATHER = 0.0015
BROW_FEATHER = 0.002
#: How far the brows' paint reaches beyond MediaPipe's outline (metres): its brow points
#: outline a band about 5 mm tall, two or three vertices of the default head.
BROW_GROW = 0.0015
#: The lash line: a dark band this tall (metres) above each upper lid's margin, with this
#: soft edge. Without it the lid's edge is skin against sclera, which the tracker follows
#: poorly, so the network read the rig's downward look as partly a blink and hardly read
#: its wide eyes.
LASH_HEIGHT = 0.0025
LASH_FEATHER = 0.001
#: The mouth's inside darkens with depth behind the lips (metres), as the light that reaches
#: into a cavity falls: lit as the skin to MOUTH_SHADE_START behind the nearest point of
#: the lips' outline (the teeth and tongue: to TEETH_LIT behind the front teeth's faces), then
#: falling over MOUTH_SHADE_RANGE to MOUTH_SHADE_FLOOR of its colour. Lit evenly, an open
#: mouth showed a pink tongue level with the lips, which MediaPipe read as barely open
#: (jawOpen 0.25 as 0.06).
MOUTH_SHADE_START = 0.004
MOUTH_SHADE_RANGE = 0.012
MOUTH_SHADE_FLOOR = 0.15
TEETH_LIT = 0.003
#: The iris's and the pupil's radius, as fractions of the eye texture's width (the eyeball's):
#: on the default head, whose eyeballs are 30 mm across, a human iris 12 mm across and a
#: pupil 4 mm across. (An iris half the eyeball's width, 14 mm there, filled the eye's opening
#: from lid to lid, which MediaPipe's network read as a squint.)
IRIS_RADIUS = 0.20
PUPIL_RADIUS = 0.07
#: The deepest skin the mouth's shade reaches (metres behind the lips): beyond it, the back
#: of the head, which lies inside the lips' outline seen from the front.
MOUTH_DEPTH = 0.08


def iris_texture(size: int = 256) -> np.ndarray:
    """An eye texture for a front planar projection: sclera, iris, pupil (uint8 RGB, (size, size, 3)).

    The texture spans the eyeball's width (:func:`eye_texcoords`); the iris's radius is
    :data:`IRIS_RADIUS` of it and the pupil's :data:`PUPIL_RADIUS`.
    """
    y, x = np.mgrid[0:size, 0:size]
    r = np.hypot(x - size / 2 + 0.5, y - size / 2 + 0.5) / size
    theta = np.arctan2(y - size / 2, x - size / 2)
    img = np.empty((size, size, 3))
    img[:] = (0.93, 0.91, 0.88)
    iris = r < IRIS_RADIUS
    streaks = 0.85 + 0.15 * np.cos(theta * 37) * np.cos(theta * 11)
    shade = (0.30 + 0.25 * (r / IRIS_RADIUS)) * streaks
    img[iris] = np.stack([0.45 * shade, 0.30 * shade, 0.16 * shade], axis=-1)[iris]
    img[(r > IRIS_RADIUS - 0.02) & iris] *= 0.5  # limbal ring
    img[r < PUPIL_RADIUS] = (0.02, 0.02, 0.02)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def eye_texcoords(V: np.ndarray) -> np.ndarray:
    """Front planar UVs of an eyeball's vertices (the back maps to a sclera corner)."""
    centre = V.mean(axis=0)
    local = V - centre
    radius = np.linalg.norm(local, axis=1).max()
    uv = np.stack([0.5 + local[:, 0] / (2 * radius), 0.5 - local[:, 1] / (2 * radius)], axis=1)
    uv[local[:, 2] < 0] = (0.02, 0.02)
    return uv


def _signed_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance (n,) of 2-D ``points`` to the closed ``polygon``'s outline, positive inside."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", points[:, None] - a, ab) / np.maximum((ab * ab).sum(1), 1e-18), 0, 1)
    nearest = a + t[..., None] * ab
    dist = np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1)
    # Even-odd rule for inside: count the edges a ray to +x crosses.
    y, x = points[:, 1:2], points[:, 0:1]
    slope = ab[:, 0] / np.where(ab[:, 1] == 0, 1e-18, ab[:, 1])
    crosses = ((a[:, 1] > y) != (b[:, 1] > y)) & (x < a[:, 0] + (y - a[:, 1]) * slope)
    inside = crosses.sum(axis=1) % 2 == 1
    return np.where(inside, dist, -dist)


def face_paint(rig) -> np.ndarray | None:
    """Per-vertex multipliers (n, 3) of the base colour painting lips, brows and lash lines on
    ``rig``'s skin and shading the mouth's inside (:func:`mouth_shade`), or None when the rig has no
    landmark embedding (nothing says where they are)."""
    e = rig.embedding
    if e is None or len(e.triangle) < 468:
        return None
    V = rig.neutral
    marks = np.einsum("lk,lkd->ld", e.bary, V[rig.faces[e.triangle]])
    skin = rig.vertices_of_part(rig.skin_part)
    normals = vertex_normals(V, rig.faces)[0]
    skin_color = np.asarray(part_material("skin")[0])
    paint = np.ones((len(V), 3))
    rings = [(marks[list(LIPS_OUTER)], LIP_COLOR, LIP_FEATHER, 0.0)]
    rings += [(marks[list(b)], BROW_COLOR, BROW_FEATHER, BROW_GROW) for b in BROWS]
    # Only around eyes: on a character whose skin covers them, a lash line reads as a shut eye.
    eyes = any(part_role(name) == "eye" for name in rig.part_names)
    for lid in UPPER_LIDS if eyes else ():  # the margin and the same raised, as one closed outline
        margin = marks[list(lid)]
        outline = np.concatenate([margin, (margin + [0.0, LASH_HEIGHT, 0.0])[::-1]])
        rings.append((outline, LASH_COLOR, LASH_FEATHER, 0.0))
    for ring, color, feather, grow in rings:
        # Only skin facing forward, near the outline's depth: the back of the head lies under
        # the outline too, seen from the front. The mouth's inside behind the lips takes
        # their colour (as mucosa).
        near = skin[(normals[skin, 2] > 0.2) & (V[skin, 2] > ring[:, 2].min() - 0.02)]
        d = _signed_distance(V[near, :2], ring[:, :2])
        w = np.clip((d + grow) / feather + 0.5, 0.0, 1.0)[:, None]
        target = np.asarray(color) / skin_color
        paint[near] = paint[near] * (1 - w) + target * w
    return paint * mouth_shade(rig, marks[list(LIPS_OUTER)])[:, None]


def mouth_shade(rig, lips: np.ndarray) -> np.ndarray:
    """Per-vertex factors (n,) darkening the inside of the mouth whose outline (MediaPipe's
    outer lip points, rig space) is ``lips``: the skin inside the outline seen from the front
    and behind it, and the teeth and tongue (by part role), with depth behind the outline's
    nearest point (:data:`MOUTH_SHADE_START` and the rest); 1 elsewhere."""
    V = rig.neutral
    nearest = np.argmin(((V[:, None, :2] - lips[None, :, :2]) ** 2).sum(axis=2), axis=1)
    depth = lips[nearest, 2] - V[:, 2]
    factor = np.ones(len(V))

    def shade(v, start):
        factor[v] = np.clip(1.0 - (depth[v] - start) / MOUTH_SHADE_RANGE, MOUTH_SHADE_FLOOR, 1.0)

    skin = rig.vertices_of_part(rig.skin_part)
    inside = (_signed_distance(V[skin, :2], lips[:, :2]) > 0) & (depth[skin] < MOUTH_DEPTH)
    shade(skin[inside], MOUTH_SHADE_START)
    roles = [part_role(p) for p in rig.part_names]
    mouth = {role: np.unique(rig.faces[np.isin(rig.face_part, [k for k, r in enumerate(roles) if r == role])])
             for role in ("teeth", "tongue")}
    front = mouth["teeth"] if len(mouth["teeth"]) else mouth["tongue"]
    if len(front):
        start = depth[front[np.argmax(V[front, 2])]] + TEETH_LIT  # from the foremost tooth's face
        for v in mouth.values():
            shade(v, start)
    return factor
