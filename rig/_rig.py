"""Blendshape rigs: the data type, its landmark embedding, and evaluation.

A rig is a neutral mesh ``M0`` and ``K`` blendshape deltas ``B_i``; the shape for
weights ``a`` is ``M0 + sum_i a_i B_i`` (the subspace term of the physical-rigging energy,
Dinghuang Ji, *Physical based Rigging*). Its files are read and written by ``rig._files``.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field, replace
from importlib import resources

import numpy as np

from physrig import RigFormatError, UnknownExpressionError, UsageError
from rig._mesh import check_mesh
from rig._view_grid import grid_spline, padded_grid, view_angles


def arkit_names() -> list[str]:
    """The 52 ARKit blendshape names, in Live Link Face's column order."""
    text = resources.files("rig").joinpath("data/arkit_names.json").read_text()
    return list(json.loads(text)["names"])


def mirror_index(names) -> np.ndarray:
    """For each of the shape ``names``, the index of its other side (``...Left`` and
    ``...Right``), or its own where it has none (int64, (K,))."""
    index = {n: i for i, n in enumerate(names)}
    out = np.arange(len(names), dtype=np.int64)
    for i, n in enumerate(names):
        for side, other in (("Left", "Right"), ("Right", "Left")):
            if n.endswith(side):
                out[i] = index.get(n[:-len(side)] + other, i)
    return out


#: What a part is, from words in its name (first match wins): hair-like strands and the
#: lids' wet films follow the skin; then eyes, teeth (gums with them), tongue, skin.
_ROLE_WORDS = (
    ("lash", ("lash", "brow", "hair", "beard", "moustache", "mustache", "fuzz")),
    ("attach", ("lid", "socket", "tear", "wet", "occlusion", "caruncle", "meniscus")),
    ("eye", ("eye", "iris", "cornea", "pupil", "sclera")),
    ("teeth", ("teeth", "tooth", "dent", "gum", "gingiva")),
    ("tongue", ("tongue",)),
    ("skin", ("skin", "head", "face", "body", "neck", "mouth", "lip", "ear", "nose")),
)

#: Part roles: what a part is and so how cloning moves it (``rig._parts``).
ROLES = ("skin", "eye", "teeth", "tongue", "lash", "attach")


def part_role(part: str) -> str | None:
    """The role (:data:`ROLES`) a part's name says (``Eyeball_L``: eye, ``upperTeeth``: teeth,
    ``Eyelashes``: lash), or None when the name says nothing (``Mesh.003``)."""
    name = part.lower()
    for role, words in _ROLE_WORDS:
        if any(w in name for w in words):
            return role
    return None


def part_material(part: str) -> tuple[tuple[float, float, float], float]:
    """Base colour (linear RGB) and roughness of a rig part, by its name (``skin``, ``teeth``)
    or else its role (``Eyeball_L`` looks up ``eye``, ``Gums`` ``gum``, ``Lashes`` ``lash``)."""
    table = json.loads(resources.files("rig").joinpath("data/part_materials.json").read_text())
    role = part_role(part)
    key = part if part in table else "gum" if "gum" in part.lower() else role if role in table else "skin"
    return tuple(table[key]["color"]), float(table[key]["roughness"])


@dataclass(frozen=True)
class LandmarkEmbedding:
    """Where each tracker landmark lies on the rig surface, and how the tracker sees it move.

    The surface points (``triangle``, ``bary``) are where the tracker puts the landmarks on
    near-frontal renders of the neutral. The tracker's landmarks are not fixed surface
    points, though: turned away, they slide (the chin and forehead points by several
    pixels at 20 degrees of pitch), and under an expression they do not follow the surface
    exactly (the lips' points slide along the lips). Where measured on renders of the rig
    (``pipeline.build_embedding``), ``view_offsets`` and ``motion`` model both, and the fit
    of tracked landmarks uses them; without them the landmarks are the surface points
    (:meth:`surface_only`; synthetic ground truth is exact for that model).

    Attributes
    ----------
    triangle : ndarray, int64, (L,)
        Index into the rig's faces.
    bary : ndarray, float64, (L, 3)
        Barycentric coordinates in that triangle (rows sum to 1).
    mask : ndarray, bool, (L,)
        Landmarks the fit uses.
    contour : ndarray, bool, (L,) or None
        Landmarks that slide along the silhouette (the face oval): the fit down-weights them.
    view_yaw, view_pitch : ndarray, float64, (A,) and (B,), or None
        The grid of camera directions (degrees, rig space: yaw about +Y from +Z towards +X,
        pitch towards +Y) on which ``view_offsets`` was measured.
    view_offsets : ndarray, float64, (A, B, L, 3), or None
        Rig space, metres: where the tracker puts each landmark of the neutral face, less
        its surface point, seen from each direction of the grid (a Catmull-Rom spline in
        between, held at the grid's edge beyond it).
    motion : ndarray, float64, (L, 3, K), or None
        Each landmark's motion per unit of each blendshape weight as the tracker sees it
        (rig space, metres; triangulated from several views). None: the surface points'
        motion.
    score_response : ndarray, float64, (2, K), or None
        The blendshape network's score for each shape on frontal renders of the rig: of
        the neutral, and of that shape alone at weight 1 (NaN for a shape it does not
        score). How the network reads this rig; :meth:`score_targets` corrects for it.
    view_scores : ndarray, float64, (A, B, K), or None
        The blendshape network's score for each shape on renders of the neutral from each
        direction of the view grid (NaN for a shape it does not score). The network reads a
        turned face as expressive (a head tipped back as eyes looking up, one tipped
        forward as brows lowered); :meth:`score_view` is that reading, which the fit removes.
    """

    triangle: np.ndarray
    bary: np.ndarray
    mask: np.ndarray
    contour: np.ndarray | None = None
    view_yaw: np.ndarray | None = None
    view_pitch: np.ndarray | None = None
    view_offsets: np.ndarray | None = None
    motion: np.ndarray | None = None
    score_response: np.ndarray | None = None
    view_scores: np.ndarray | None = None

    #: The optional arrays, as named in a rig file (``landmark_<name>``).
    OPTIONAL = ("contour", "view_yaw", "view_pitch", "view_offsets", "motion", "score_response", "view_scores")
    #: A shape whose score rises less than this from weight 0 to 1 is not rescaled: the
    #: rescaling of a faint response turns the network's cross-talk into large weights.
    MIN_SCORE_RISE = 0.3

    def __post_init__(self):
        L = len(self.triangle)
        if self.bary.shape != (L, 3) or self.mask.shape != (L,) or (self.contour is not None and len(self.contour) != L):
            raise RigFormatError(f"the landmark embedding's arrays disagree on the landmark count ({L})")
        if self.view_offsets is not None:
            yaw, pitch = self.view_yaw, self.view_pitch
            if yaw is None or pitch is None or len(yaw) < 2 or len(pitch) < 2 or (np.diff(yaw) <= 0).any() \
                    or (np.diff(pitch) <= 0).any() or self.view_offsets.shape != (len(yaw), len(pitch), L, 3):
                raise RigFormatError("the landmark embedding's view grid is damaged")
        if self.motion is not None and self.motion.shape[:2] != (L, 3):
            raise RigFormatError("the landmark embedding's motion has the wrong shape")
        if self.score_response is not None and (self.score_response.ndim != 2 or len(self.score_response) != 2):
            raise RigFormatError("the landmark embedding's score response is damaged")
        if self.view_scores is not None and (self.view_offsets is None or self.view_scores.ndim != 3
                                             or self.view_scores.shape[:2] != self.view_offsets.shape[:2]):
            raise RigFormatError("the landmark embedding's view scores do not match its view grid")

    def score_targets(self, scores: np.ndarray, mirror: np.ndarray | None = None,
                      scale: np.ndarray | None = None) -> np.ndarray:
        """The weights (K,) at which the network would read this rig as it read the
        performer, to first order: ``scores`` (K,), each measured from the performer's
        neutral (0 neutral, 1 full), scaled by the span the shape's score could rise
        (1 less its reading of the rig's neutral) over the span it does rise from weight 0
        to 1 (at most weight 1). A shape whose reading rises less than
        :attr:`MIN_SCORE_RISE` (or one not measured) keeps its score; NaN stays NaN. With
        ``mirror`` (:func:`mirror_index`), a Left/Right pair is judged by the mean of its
        two rises, so that both sides are treated alike (each still scaled by its own, and
        neither where one side rises less than half the threshold). ``scale``: the
        :meth:`score_scale` of ``mirror``, where a caller keeps it.

        The measured curve is not inverted point by point: the network reads most shapes
        convexly (little until half weight), and its inverse there would turn a reading's
        noise into large weights."""
        scale = self.score_scale(mirror) if scale is None else scale
        if scale is None:
            return scores
        out = np.array(scores, dtype=np.float64)
        read = np.isfinite(scores) & np.isfinite(scale)
        out[read] = np.minimum(1.0, scores[read] * scale[read])
        return out

    def score_scale(self, mirror: np.ndarray | None = None) -> np.ndarray | None:
        """Each shape's factor (K,) in :meth:`score_targets`, NaN for a shape that keeps
        its score; None without a measured score response."""
        if self.score_response is None:
            return None
        rest, top = self.score_response
        rise = top - rest
        judged = rise
        if mirror is not None:
            faint = np.minimum(rise, rise[mirror]) < self.MIN_SCORE_RISE / 2
            judged = np.where(faint, np.minimum(rise, rise[mirror]), (rise + rise[mirror]) / 2)
        read = judged >= self.MIN_SCORE_RISE
        return np.where(read, (1.0 - rest) / np.where(read, rise, 1.0), np.nan)

    def points(self, V: np.ndarray, F: np.ndarray) -> np.ndarray:
        """The landmarks' surface points (L, 3) on the mesh ``V`` (n, 3) / ``F`` (m, 3)."""
        return np.einsum("ij,ijk->ik", self.bary, V[F[self.triangle]])

    def surface_motion(self, deltas: np.ndarray, F: np.ndarray) -> np.ndarray:
        """(L, 3, K): the surface points' motion per unit of each of the blendshapes ``deltas`` (K, n, 3)."""
        return np.einsum("lj,kljd->ldk", self.bary, deltas[:, F[self.triangle]])

    def basis(self, rig: "Rig") -> np.ndarray:
        """(L, 3, K): each landmark's motion per unit weight, the tracker's where measured."""
        if self.motion is not None and self.motion.shape[2] == len(rig.deltas):
            return self.motion
        return self.surface_motion(rig.deltas, rig.faces)

    def view_table(self, rows=None) -> np.ndarray | None:
        """``view_offsets`` (of landmarks ``rows``) ready for :meth:`view_offset`: padded by
        one linearly extrapolated direction on each side of the grid."""
        if self.view_offsets is None:
            return None
        return padded_grid(self.view_offsets if rows is None else self.view_offsets[:, :, rows])

    def score_view_table(self) -> np.ndarray | None:
        """``view_scores`` less the frontal reading, ready for :meth:`score_view` (NaN as 0)."""
        if self.view_scores is None:
            return None
        front = (int(np.argmin(np.abs(self.view_yaw))), int(np.argmin(np.abs(self.view_pitch))))
        return padded_grid(np.nan_to_num(self.view_scores - self.view_scores[front]))

    def score_view(self, R: np.ndarray, t: np.ndarray, table: np.ndarray | None = None) -> np.ndarray | float:
        """How much more (K,) the blendshape network scores each shape on the rig's neutral
        seen from the camera-from-rig pose ``(R, t)`` than seen from the front (a spline
        over the grid, as :meth:`view_offset`); 0.0 without measured view scores.
        ``table``: :meth:`score_view_table`."""
        table = self.score_view_table() if table is None else table
        if table is None:
            return 0.0
        yaw, pitch = view_angles(-(R.T @ t))
        return grid_spline(table, self.view_yaw, self.view_pitch, yaw, pitch, False)[0]

    def view_offset(self, R: np.ndarray, t: np.ndarray, table: np.ndarray | None = None,
                    gradient: bool = False):
        """The tracker's offsets (L, 3), rig space, for the camera-from-rig pose ``(R, t)``
        (a Catmull-Rom spline over the grid: smooth, so a fit's steps see no kinks); 0.0
        without a measured grid. ``table``: :meth:`view_table` for some landmarks.

        ``gradient``: also return the offsets' derivatives (L, 3, 2) in the direction's yaw
        and pitch (per degree) and those angles' derivatives (2, 3) with respect to the
        camera's centre in rig space, ``c = -Rᵀ t``: the offsets' derivative in ``c`` is
        their product (both None without a grid)."""
        if self.view_offsets is None:
            return (0.0, None, None) if gradient else 0.0
        table = self.view_table() if table is None else table
        c = -(R.T @ t)  # the camera's centre, rig space
        rho2 = max(c[0] ** 2 + c[2] ** 2, 1e-24)
        r2 = rho2 + c[1] ** 2
        yaw, pitch = view_angles(c)
        off, d_yaw, d_pitch = grid_spline(table, self.view_yaw, self.view_pitch, yaw, pitch, gradient)
        if not gradient:
            return off
        d_off = np.empty(off.shape + (2,))
        d_off[..., 0], d_off[..., 1] = d_yaw, d_pitch
        deg, rho = 180.0 / math.pi, math.sqrt(rho2)
        d_angles = np.array([[c[2] / rho2, 0.0, -c[0] / rho2],  # d yaw / dc
                             [-c[1] * c[0] / r2 / rho, (1.0 - c[1] * c[1] / r2) / rho, -c[1] * c[2] / r2 / rho]])
        return off, d_off, deg * d_angles  # d pitch / dc: (e_y - c_y c / r²) / rho

    def follow_surface(self, rows, rig: "Rig") -> "LandmarkEmbedding":
        """This embedding with landmarks ``rows`` modelled by their surface points alone
        (for points placed by hand: what was measured for the automatic ones no longer holds)."""
        if self.view_offsets is None and self.motion is None:
            return self
        offsets = None if self.view_offsets is None else self.view_offsets.copy()
        motion = None if self.motion is None else self.motion.copy()
        if offsets is not None:
            offsets[:, :, rows] = 0.0
        if motion is not None:
            motion[rows] = self.surface_motion(rig.deltas, rig.faces)[rows]
        return replace(self, view_offsets=offsets, motion=motion)

    def surface_only(self) -> "LandmarkEmbedding":
        """This embedding without the tracker's measured sliding and motion: the landmarks
        are the surface points (the model that synthetic ground truth is exact for)."""
        return replace(self, view_yaw=None, view_pitch=None, view_offsets=None, motion=None, view_scores=None)

    def arrays(self) -> dict:
        """The arrays of a rig file (``landmark_*``)."""
        out = {"landmark_triangle": self.triangle, "landmark_bary": self.bary, "landmark_mask": self.mask}
        for name in self.OPTIONAL:
            value = getattr(self, name)
            if value is not None:
                out[f"landmark_{name}"] = value
        return out

    @classmethod
    def from_arrays(cls, z) -> "LandmarkEmbedding | None":
        """The embedding in a rig file's arrays (a mapping), or None."""
        if "landmark_triangle" not in z:
            return None
        optional = {name: z[f"landmark_{name}"] for name in cls.OPTIONAL if f"landmark_{name}" in z}
        return cls(z["landmark_triangle"], z["landmark_bary"], z["landmark_mask"], **optional)


@dataclass(frozen=True)
class Rig:
    """A blendshape rig.

    Attributes
    ----------
    neutral : ndarray, float64, (n, 3)
        Rest shape ``M0`` in metres, +Y up, facing +Z.
    deltas : ndarray, float64, (K, n, 3)
        Blendshape offsets ``B_i`` from the neutral, metres.
    names : list of str
        K blendshape names (ARKit names for the default rig).
    faces : ndarray, int64, (m, 3)
        Triangles over the rig's vertices.
    face_part : ndarray, int64, (m,)
        Index into ``part_names`` for each triangle (skin, eyes, teeth, ...).
    part_names : list of str
        Names of the rig's parts; ``"skin"`` is the deforming face surface.
    embedding : LandmarkEmbedding or None
        Tracker landmarks on the surface, once built.
    """

    neutral: np.ndarray
    deltas: np.ndarray
    names: list[str]
    faces: np.ndarray
    face_part: np.ndarray = field(default=None)  # type: ignore[assignment]
    part_names: list[str] = field(default_factory=lambda: ["skin"])
    embedding: LandmarkEmbedding | None = None

    def __post_init__(self) -> None:
        neutral = np.asarray(self.neutral, dtype=np.float64)
        faces = np.asarray(self.faces, dtype=np.int64)
        deltas = np.asarray(self.deltas, dtype=np.float64)
        check_mesh(neutral, faces, "rig")
        if deltas.ndim != 3 or deltas.shape[1:] != neutral.shape:
            raise RigFormatError(
                f"rig deltas must have shape (K, {len(neutral)}, 3) to match the neutral, found {deltas.shape}"
            )
        if len(self.names) != len(deltas):
            raise RigFormatError(f"rig has {len(deltas)} blendshapes but {len(self.names)} names")
        if not np.isfinite(deltas).all():
            bad = sorted({str(self.names[k]) for k in np.flatnonzero(~np.isfinite(deltas).all(axis=(1, 2)))})
            raise RigFormatError(f"rig blendshapes {', '.join(bad[:5])} hold NaN or infinite offsets; export the rig again")
        emb = self.embedding
        if emb is not None and len(emb.triangle) and (
                emb.triangle.min() < 0 or emb.triangle.max() >= len(faces) or not np.isfinite(emb.bary).all()):
            raise RigFormatError(f"the rig's landmark embedding points outside its {len(faces)} triangles or is not "
                                 "finite; embed it again (physrig embed)")
        face_part = (
            np.zeros(len(faces), dtype=np.int64)
            if self.face_part is None
            else np.asarray(self.face_part, dtype=np.int64)
        )
        if face_part.shape != (len(faces),) or face_part.min() < 0 or face_part.max() >= len(self.part_names):
            raise RigFormatError("rig face_part must give a part index for every triangle")
        object.__setattr__(self, "neutral", neutral)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "deltas", deltas)
        object.__setattr__(self, "names", [str(n) for n in self.names])
        object.__setattr__(self, "face_part", face_part)
        object.__setattr__(self, "part_names", [str(n) for n in self.part_names])

    @property
    def n_vertices(self) -> int:
        return len(self.neutral)

    def index(self, name: str) -> int:
        """Index of blendshape ``name``; raises :class:`UnknownExpressionError`."""
        try:
            return self.names.index(name)
        except ValueError:
            raise UnknownExpressionError(
                f"unknown expression {name!r}; the rig has: {', '.join(self.names)}"
            ) from None

    def evaluate(self, weights: np.ndarray) -> np.ndarray:
        """The rig's shape ``M0 + sum_i a_i B_i``.

        Parameters
        ----------
        weights : ndarray, float, (K,) or (T, K)

        Returns
        -------
        ndarray, float64, (n, 3) or (T, n, 3)
            Vertex positions in the rig's space, metres.
        """
        a = np.asarray(weights, dtype=np.float64)
        if a.shape[-1] != len(self.names):
            raise UsageError(f"expected {len(self.names)} weights, found {a.shape[-1]}")
        if a.ndim == 1:  # one frame (every frame of animate, twice): the sparse sum
            return self.neutral + (self._sparse_columns @ a).reshape(self.neutral.shape)
        return self.neutral + np.tensordot(a, self.deltas, axes=([-1], [0]))

    @functools.cached_property
    def sparse_deltas(self):
        """The deltas as a sparse (K, 3n) matrix (scipy CSR), rows the shapes: a shape moves
        a region of the face, so sums over them read a fraction of the memory of the dense
        (K, n, 3) array."""
        import scipy.sparse as sp

        return sp.csr_matrix(self.deltas.reshape(len(self.names), -1))

    @functools.cached_property
    def _sparse_columns(self):
        return self.sparse_deltas.T.tocsr()

    @property
    def skin_part(self) -> str:
        """The deforming face surface's part: ``"skin"``; in a rig without one, the part with
        the most triangles among those whose name says skin or nothing (``Head``, ``Mesh``)."""
        if "skin" in self.part_names:
            return "skin"
        counts = np.bincount(self.face_part, minlength=len(self.part_names))
        fleshy = [k for k, name in enumerate(self.part_names) if part_role(name) in ("skin", None)]
        return self.part_names[max(fleshy or range(len(self.part_names)), key=lambda k: counts[k])]

    def face_indices_of_part(self, part: str) -> np.ndarray:
        """Indices into ``faces`` of the triangles of ``part``."""
        return np.flatnonzero(self.face_part == self.part_names.index(part))

    def faces_of_part(self, part: str) -> np.ndarray:
        """The triangles (m, 3) of ``part``."""
        return self.faces[self.face_indices_of_part(part)]

    def vertices_of_part(self, part: str) -> np.ndarray:
        """Sorted indices of the vertices used by the triangles of ``part``."""
        return np.unique(self.faces_of_part(part))
