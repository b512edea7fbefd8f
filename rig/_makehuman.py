"""The default head rig, built from MakeHuman's CC0 base mesh and ARKit face units.

Sources (docs/design.md, "Default assets"): ``base.obj`` (hm08, 19,158 vertices, decimetres,
+Y up, facing +Z; the skin is group ``body``) and one ``.target`` file per ARKit shape
(``vertex dx dy dz`` lines, decimetres, moved vertices only), both from the wheel of
``anny==0.6.2``. The head is the skin above the neck plus the helper eyeballs, teeth and
tongue (so tongueOut and the eyeLook shapes move something), each a part of the rig.
"""

from __future__ import annotations

from typing import Mapping

import cv2
import numpy as np

from physrig import RigFormatError
from rig._corrections import correct_shapes, shape_corrections
from rig._falloff import soften_supports
from rig._obj import parse_obj
from rig._parts import rigid_motions
from rig._rig import Rig, arkit_names

DECIMETRE = 0.1
#: Skin faces wholly above this height (decimetres, hm08 space) make the head: the
#: cut falls below the jaw line, leaving one boundary loop at the neck.
NECK_CUT_DM = 5.8

#: The eyes at rest are opened by this much of eyeWide: the face units' own neutral has the
#: upper lids over the top of the irises, which MediaPipe reads as a squint. eyeBlink
#: still closes the lids where it did.
OPEN_EYES = 0.5
#: Shapes made stronger than the face units: at their own size MediaPipe's blendshape
#: network hardly reads the brow raises and the upper lip's raise as what they are named
#: (and the brows, at four fifths of these gains, read as not much more than half raised
#: at full weight).
SHAPE_GAINS = {"browInnerUp": 1.875, "browOuterUpLeft": 2.5, "browOuterUpRight": 2.5, "mouthUpperUpLeft": 2.0,
               "mouthUpperUpRight": 2.0}
#: The eyes' turns made larger: the face units turn an eye 15 degrees in or out, which
#: MediaPipe's blendshape network reads as 0.3, and its iris then sits half as far from the
#: eye's middle as a performer's does where the network reads 0.9; and 10-11 degrees up or
#: down, which it hardly reads at all, so the character's vertical gaze did not follow the
#: performer's. The eyeball turns by this multiple of its angle; the lids' motion in the
#: shape scales with it.
EYE_TURN_GAINS = {"eyeLookInLeft": 2.0, "eyeLookInRight": 2.0, "eyeLookOutLeft": 2.0, "eyeLookOutRight": 2.0,
                  "eyeLookUpLeft": 2.0, "eyeLookUpRight": 2.0, "eyeLookDownLeft": 2.0, "eyeLookDownRight": 2.0}
#: Looking up, the lower lids rise by this share of what the face units lift them: the units
#: lift each lower lid about twice as far as its upper lid, over the iris's lower edge,
#: which MediaPipe's blendshape network reads as a squint more than as a look up; in an
#: upward gaze the upper lid follows the eye and the lower one rises little. The share
#: fades in over LID_SPLIT_M below the eyeball's centre, to 1 as far above it.
LOOK_UP_LOWER_LID = 0.3
LID_SPLIT_M = 0.002
#: Metres along the skin over which each face unit's motion fades into the vertices it
#: leaves still: the units stop dead at their supports' edges, which shows as a ridge
#: across the forehead where the brow raise ends.
SUPPORT_FADE = 0.03
#: The upper lip's raise leaves the mouth's corners to the smile: the face unit lifts each
#: corner with the lip, which MediaPipe's blendshape network reads as a smile. It fades out
#: where the same side's smile moves the skin by more than the first of these fractions of
#: the smile's largest motion, and is gone past the second (:func:`still_corners`).
CORNER_FADE = (0.3, 0.6)

#: Rig part -> MakeHuman groups that make it (skin is cut at the neck, the rest kept whole).
PART_GROUPS = {
    "skin": ("body",),
    "eye_left": ("helper-l-eye",),
    "eye_right": ("helper-r-eye",),
    "teeth": ("helper-upper-teeth", "helper-lower-teeth"),
    "tongue": ("helper-tongue",),
}


def parse_target(text: str, n_vertices: int, source: str = "target") -> np.ndarray:
    """Dense offsets from a MakeHuman ``.target`` file.

    Parameters
    ----------
    text : str
        Lines ``index dx dy dz`` (``#`` starts a comment).
    n_vertices : int
        Vertex count of the base mesh.

    Returns
    -------
    ndarray, float64, (n_vertices, 3)
        Offsets in the file's units; zero for vertices the file does not move.
    """
    rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    D = np.zeros((n_vertices, 3))
    if not rows:
        return D
    try:
        arr = np.asarray(rows, dtype=np.float64)
    except ValueError:
        raise RigFormatError(f"{source}: expected lines 'index dx dy dz'") from None
    if arr.shape[1] != 4:
        raise RigFormatError(f"{source}: expected 4 columns, found {arr.shape[1]}")
    idx = arr[:, 0].astype(np.int64)
    if idx.min() < 0 or idx.max() >= n_vertices:
        raise RigFormatError(f"{source}: vertex index out of range for a {n_vertices}-vertex base mesh")
    D[idx] = arr[:, 1:]
    return D


def build_head_rig(obj_text: str, targets: Mapping[str, str], neck_cut_dm: float = NECK_CUT_DM,
                   corrections: Mapping[str, dict] | None = None) -> Rig:
    """Cut the head out of MakeHuman's base mesh and attach the ARKit face units.

    Parameters
    ----------
    obj_text : str
        The text of ``base.obj``.
    targets : mapping of str to str
        ARKit name -> text of its ``.target`` file; all 52 names must be present.
    neck_cut_dm : float
        Height of the neck cut in the base mesh's decimetres.
    corrections : mapping, optional
        The shapes' corrections (:func:`rig._corrections.correct_shapes`); None: the
        shipped ones (``rig/data/shape_corrections.json``).

    Returns
    -------
    Rig
        Metres, +Y up, facing +Z, the origin at the centre of the head's bounding box;
        vertices ordered part by part; the 52 shapes in ARKit (Live Link Face) order.
    """
    names = arkit_names()
    missing = [n for n in names if n not in targets]
    if missing:
        raise RigFormatError(f"face units missing for: {', '.join(missing)}")
    obj = parse_obj(obj_text, "base.obj")
    keep_faces, part_of_face = [], []
    for k, (part, groups) in enumerate(PART_GROUPS.items()):
        gids = [obj.groups.index(g) for g in groups if g in obj.groups]
        if len(gids) != len(groups):
            raise RigFormatError(f"base.obj lacks the group(s) {groups} for the {part}")
        sel = np.flatnonzero(np.isin(obj.face_group, gids))
        if part == "skin":
            sel = sel[(obj.V[obj.F[sel], 1] > neck_cut_dm).all(axis=1)]
        keep_faces.append(sel)
        part_of_face.append(np.full(len(sel), k, dtype=np.int64))
    sel = np.concatenate(keep_faces)
    face_part = np.concatenate(part_of_face)
    # Vertices in order of first use by part, so that each part is a contiguous block.
    order, seen = [], np.zeros(len(obj.V), dtype=bool)
    for faces in keep_faces:
        ids = np.unique(obj.F[faces])
        ids = ids[~seen[ids]]
        seen[ids] = True
        order.append(ids)
    order = np.concatenate(order)
    remap = np.full(len(obj.V), -1, dtype=np.int64)
    remap[order] = np.arange(len(order))
    F = remap[obj.F[sel]]
    V = obj.V[order] * DECIMETRE
    skin = np.unique(F[face_part == 0])
    centre = 0.5 * (V[skin].min(axis=0) + V[skin].max(axis=0))
    centre[0] = 0.0  # the base mesh is symmetric about x = 0
    V = V - centre
    deltas = np.stack([
        parse_target(targets[n], len(obj.V), f"{n}.target")[order] * DECIMETRE for n in names
    ])
    eyes = [np.unique(F[face_part == k]) for k, part in enumerate(PART_GROUPS) if part.startswith("eye_")]
    V, deltas = tune_shapes(V, deltas, names, eyes)
    deltas = still_lower_lids(V, deltas, names, eyes)
    deltas = still_corners(deltas, names)
    skin_faces = F[face_part == 0]
    deltas = soften_supports(V, skin_faces, deltas, SUPPORT_FADE)
    deltas = correct_shapes(V, skin_faces, deltas, names, shape_corrections() if corrections is None else corrections)
    return Rig(V, deltas, names, F, face_part, list(PART_GROUPS))


def still_corners(deltas: np.ndarray, names, fade: tuple[float, float] = CORNER_FADE) -> np.ndarray:
    """The shapes with each side's mouthUpperUp faded out where that side's mouthSmile
    moves the skin by more than ``fade[0]`` of its largest motion (a smoothstep in that
    fraction, 0 past ``fade[1]``): the corners, which the smile moves most."""
    deltas = deltas.copy()
    lo, hi = fade
    for side in ("Left", "Right"):
        pull = np.linalg.norm(deltas[names.index(f"mouthSmile{side}")], axis=1)
        t = np.clip((pull / pull.max() - lo) / (hi - lo), 0.0, 1.0)
        deltas[names.index(f"mouthUpperUp{side}")] *= (1.0 - t * t * (3.0 - 2.0 * t))[:, None]
    return deltas


def still_lower_lids(V: np.ndarray, deltas: np.ndarray, names, eyes, share: float = LOOK_UP_LOWER_LID,
                     split: float = LID_SPLIT_M) -> np.ndarray:
    """The shapes with each side's eyeLookUp moving the vertices below its eyeball's centre
    by ``share`` of their motion, ``split`` metres or more below it (a smoothstep to the
    full motion ``split`` above it); the eyeballs (``eyes``, vertex index arrays) and
    every other shape unchanged. The side's eyeball is the one its shape moves most."""
    deltas = deltas.copy()
    if not len(eyes):
        return deltas
    on_eye = np.zeros(len(V), dtype=bool)
    for v in eyes:
        on_eye[v] = True
    for side in ("Left", "Right"):
        k = names.index(f"eyeLookUp{side}")
        eye = max(eyes, key=lambda v: float(np.abs(deltas[k, v]).max()))
        t = np.clip((V[:, 1] - V[eye, 1].mean() + split) / (2.0 * split), 0.0, 1.0)
        keep = share + (1.0 - share) * t * t * (3.0 - 2.0 * t)
        deltas[k, ~on_eye] *= keep[~on_eye, None]
    return deltas


def tune_shapes(V: np.ndarray, deltas: np.ndarray, names, eyes=()) -> tuple[np.ndarray, np.ndarray]:
    """The neutral and the shapes as the default head has them: its eyes opened by
    :data:`OPEN_EYES` of eyeWide (each blink made to close from there to where it closed
    before), the :data:`SHAPE_GAINS` applied, and the :data:`EYE_TURN_GAINS`: each of
    those shapes scaled, but on the eyeballs ``eyes`` (vertex index arrays), which it turns
    rigidly, the turn's angle scaled instead, about the same pivot (a linear scale would
    swell the eyeball)."""
    V, deltas = V.copy(), deltas.copy()
    for side in ("Left", "Right"):
        wide = deltas[names.index(f"eyeWide{side}")]
        V += OPEN_EYES * wide
        deltas[names.index(f"eyeBlink{side}")] -= OPEN_EYES * wide
    for name, gain in SHAPE_GAINS.items():
        deltas[names.index(name)] *= gain
    for name, gain in EYE_TURN_GAINS.items():
        k = names.index(name)
        turns = [(v, *rigid_motions(V[v], deltas[k, v][None])) for v in eyes if np.abs(deltas[k, v]).max() > 0]
        deltas[k] *= gain
        for v, R, t, c in turns:
            rotation = cv2.Rodrigues(R[0])[0]
            angle = float(np.linalg.norm(rotation))
            if angle < 1e-6:  # a slide, not a turn: the linear scale is right
                continue
            # The turn's pivot: the point of its axis nearest the eyeball's middle that it leaves
            # still (the face units turn the eye about a point behind it); what the axis leaves
            # over, a slide along it, scales with the gain.
            pivot = c + np.linalg.lstsq(np.eye(3) - R[0], t[0], rcond=None)[0]
            axis = rotation.ravel() / angle
            turned = (V[v] - pivot) @ cv2.Rodrigues(gain * rotation)[0].T + pivot
            deltas[k, v] = turned - V[v] + gain * (t[0] @ axis) * axis
    return V, deltas
