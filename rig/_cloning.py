"""Expression cloning (Noh & Neumann 2001): a source rig's blendshapes onto another mesh.

The four steps of the "Expression Cloning" section of Dinghuang Ji's *Physical based Rigging*
(docs/design.md, "Expression cloning"), each in a module of its own:

1. correspondences, about 20 point pairs between the two neutrals (``rig._warp``);
2. an RBF warp of the source neutral onto the target (thin plate + affine): the
   *deformed source*, the source's topology in the target's shape (``rig._warp``);
3. dense correspondence by cylindrical projection: every target vertex located in a
   triangle of the deformed source, ``P = t1 A1 + t2 A2 + t3 A3``; where the cylinder
   parametrizes badly, the nearest surface point instead (``rig._correspondence``);
4. motion-vector transfer: each source motion vector turned into the deformed source's
   local frame and scaled by the ratio of the local sizes, ``M' = S . (W_D R) (O_W R) . M``,
   then mixed onto the target with the barycentric coordinates of step 3 (``rig._transfer``).

Deformation transfer (Sumner & Popović 2004) on the same correspondences is the second
method (``method="dt"``): each triangle's deformation gradient, carried into the target's
frame, and a Poisson solve for the target's vertices.

Around those steps, for characters as artists make them: each part's role and source part
(``rig._parts``; eyes and teeth move rigidly, lashes with the skin), the lip line in the
dense correspondence (``rig._lips``), motion faded out where the source does not reach
(``rig._falloff``), a fused mouth cut open (``rig._mouth``), and folds the source does not
make smoothed out (``rig._unfold``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from physrig import UsageError
from rig._closest import closest_points
from rig._correspondence import SurfaceMap, part_groups, surface_map
from rig._falloff import fade_uncovered
from rig._lids import close_lids
from rig._lips import inner_lips_on_their_lips, lip_sides, split_lips
from rig._mouth import mouth_curtain
from rig._parts import SURFACE_ROLES, PartPlan, follow_skin, plan_parts, rigid_parts
from rig._mesh import vertex_normals
from rig._rig import LandmarkEmbedding, Rig, part_role
from rig._transfer import deformation_transfer, local_maps, motion_vector_transfer
from rig._unfold import unfold_clone
from rig._warp import fit_affine, rbf_warp


@dataclass(frozen=True)
class CloneOptions:
    """Options of :func:`clone_rig`.

    Attributes
    ----------
    method : str
        ``"mvt"`` (motion-vector transfer, the paper's method) or ``"dt"`` (deformation transfer).
    frames : str
        The local frames of the direction and magnitude adjustment. ``"principal"``: the
        principal axes of the local deformation (singular vectors of the 2-ring's best
        linear map, so the per-axis size ratio is exact for any locally affine warp);
        ``"surface"``: the paper's literal choice, normal plus a tangent towards the first
        neighbour, with per-axis bounding-box ratios.
    kernel : str
        Kernel of scipy's ``RBFInterpolator`` for the warp (``thin_plate_spline``,
        ``multiquadric`` needs ``epsilon``, ``cubic``, ``linear``, ...).
    epsilon : float
        Shape parameter for the kernels that need one.
    max_angle_deg : float
        Cylindrical projection is used where the target's normal is within this angle of
        the cylinder's radial direction; elsewhere (under the chin, nostrils, the top of
        the head) the nearest surface point.
    max_distance : float
        Target vertices farther than this from the deformed source (metres) are not
        covered: they get no motion of their own and are reported.
    fade : float
        Over this distance along the target's surface (metres) the covered vertices'
        motion fades to zero into the uncovered ones (``rig._falloff``); 0 leaves them still.
    open_mouth : bool
        Cut a fused mouth open along its lip line (``rig._mouth``), so ``jawOpen`` opens a hole.
    lip_line : bool
        Place each lip's vertices on the source's same lip only, and the clone's inner-lip
        landmarks on their own lip (``rig._lips``).
    unfold : bool
        Smooth out the triangles a shape turns over where the source's same shape does not
        fold (``rig._unfold``).
    """

    method: str = "mvt"
    frames: str = "principal"
    kernel: str = "thin_plate_spline"
    epsilon: float = 1.0
    max_angle_deg: float = 60.0
    max_distance: float = 0.015
    fade: float = 0.03
    open_mouth: bool = True
    lip_line: bool = True
    unfold: bool = True

    def __post_init__(self) -> None:
        if self.method not in ("mvt", "dt"):
            raise UsageError(f"clone method must be 'mvt' or 'dt', found {self.method!r}")
        if self.frames not in ("principal", "surface"):
            raise UsageError(f"clone frames must be 'principal' or 'surface', found {self.frames!r}")
        if not 0 < self.max_angle_deg <= 90:
            raise UsageError(f"max_angle_deg must be in (0, 90], found {self.max_angle_deg}")
        if not self.max_distance > 0:
            raise UsageError(f"--max-distance must be > 0 metres, found {self.max_distance}")
        if not self.fade >= 0:
            raise UsageError(f"--fade must be >= 0 metres, found {self.fade}")


@dataclass(frozen=True)
class CloneResult:
    """The cloned rig and how it was made.

    Attributes
    ----------
    rig : Rig
        The target with the source's blendshapes (same names) and the landmark embedding
        carried over.
    surface_map : SurfaceMap
    deformed_source : ndarray, float64, (n_source, 3)
        The source neutral warped onto the target.
    affine : ndarray, float64, (3, 4)
        The best affine map of the correspondences (source to target), ``[A | b]``.
    warp_residual : float
        RMS distance of the deformed source's landmarks to the target surface, metres.
    seconds : dict
        Time of each step.
    plan : rig._parts.PartPlan
        Each target part's role and source part.
    curtain : ndarray, int64
        The target's triangles that closed a fused mouth, cut away (indices into the
        target's faces; ``rig._mouth``).
    """

    rig: Rig
    surface_map: SurfaceMap
    deformed_source: np.ndarray
    affine: np.ndarray
    warp_residual: float
    seconds: dict = field(default_factory=dict)
    plan: PartPlan | None = None
    curtain: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def uncovered(self) -> np.ndarray:
        """Indices of the target vertices the source does not reach (their motion is the
        covered neighbours' faded out, or none); the parts that move rigidly or follow the
        skin are not counted."""
        uncovered = ~self.surface_map.covered
        if self.plan is not None:
            uncovered &= _on_roles(self.rig, self.plan, SURFACE_ROLES)
        return np.flatnonzero(uncovered)


def _transfer_dt(source: Rig, target: Rig, groups: list, D: np.ndarray, maps: np.ndarray, smap: SurfaceMap,
                 anchor: np.ndarray, options: CloneOptions) -> np.ndarray:
    """Deformation transfer with each target triangle's source gradient the mean of those
    at four points inside it (the centroid and towards each corner), each at its nearest
    point of the deformed source."""
    T, TF = target.neutral, target.faces
    vertex_group = np.zeros(len(T), dtype=np.int64)
    for g, (_, rows) in enumerate(groups):
        vertex_group[rows] = g
    samples = np.array([[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4]], dtype=float)
    samples /= samples.sum(axis=1, keepdims=True)
    tri_of_face = np.zeros((len(TF), len(samples)), dtype=np.int64)
    covered = smap.covered[TF].all(axis=1)
    for g, (source_faces, _) in enumerate(groups):
        rows = np.flatnonzero(vertex_group[TF[:, 0]] == g)
        points = np.einsum("sj,ijk->isk", samples, T[TF[rows]]).reshape(-1, 3)  # (rows x 4 samples)
        tri, bary = closest_points(D, source.faces[source_faces], points)
        tri_of_face[rows] = source_faces[tri].reshape(len(rows), len(samples))
        gap = np.linalg.norm(np.einsum("ij,ijk->ik", bary, D[source.faces[source_faces[tri]]]) - points, axis=1)
        covered[rows] &= (gap <= options.max_distance).reshape(len(rows), len(samples)).all(axis=1)
    out = deformation_transfer(source, maps, T, TF, tri_of_face, covered, anchor)
    out[:, ~smap.covered] = 0.0
    return out


def _on_roles(target: Rig, plan: PartPlan, roles: tuple[str, ...]) -> np.ndarray:
    """Mask (n,) of the target vertices on parts of ``roles``."""
    mask = np.zeros(target.n_vertices, dtype=bool)
    mask[plan.vertices(target, roles)] = True
    return mask


def _lip_groups(source: Rig, target: Rig, embedding: LandmarkEmbedding, groups: list) -> list:
    """The correspondence groups with the skin's split along the lip line (``rig._lips``)."""
    if len(embedding.triangle) < 468:
        return groups
    skin_faces = source.face_indices_of_part(source.skin_part)
    labels = []
    for rig, e, faces in ((source, source.embedding, skin_faces),
                          (target, embedding, target.face_indices_of_part(target.skin_part))):
        labels.append(lip_sides(rig.neutral, rig.faces, faces, e.points(rig.neutral, rig.faces), e.mask))
    return split_lips(groups, skin_faces, source.faces, *labels)


def _cut(V: np.ndarray, F: np.ndarray, face_part: np.ndarray, embedding: LandmarkEmbedding, faces: np.ndarray,
         skin: int):
    """The mesh without ``faces`` (a mouth's curtain), and the embedding on what is left: a
    landmark on a removed triangle moves to the nearest point of the kept skin."""
    keep = np.ones(len(F), dtype=bool)
    keep[faces] = False
    index = np.cumsum(keep) - 1
    F2, part2 = F[keep], face_part[keep]
    triangle, bary = index[embedding.triangle], embedding.bary.copy()
    lost = ~keep[embedding.triangle]
    if lost.any():
        kept_skin = np.flatnonzero(part2 == skin)
        tri, b = closest_points(V, F2[kept_skin], embedding.points(V, F)[lost])
        triangle[lost], bary[lost] = kept_skin[tri], b
    return F2, part2, replace(embedding, triangle=triangle, bary=bary)


def carry_embedding(embedding: LandmarkEmbedding, source: Rig, warp, target_V: np.ndarray,
                    target_F: np.ndarray, target_skin: np.ndarray, target_part: np.ndarray | None = None,
                    plan: PartPlan | None = None) -> tuple[LandmarkEmbedding, np.ndarray]:
    """The source's landmark embedding on the target: each landmark's source point warped,
    then snapped to the nearest point of the target's skin triangles (``target_skin``), or,
    for a landmark on a source eye (the irises'), of the target parts the ``plan`` takes
    from that eye (``target_part``: each target triangle's part), where there are any.
    Also returns the warped points (L, 3), before snapping."""
    P = warp(embedding.points(source.neutral, source.faces))
    onto = np.zeros(len(P), dtype=np.int64)  # 0: the skin; k: the k-th group of eye triangles
    groups = [target_skin]
    if plan is not None and target_part is not None:
        on = source.face_part[embedding.triangle]
        for s in np.unique(on):
            parts = [k for k, r in enumerate(plan.role) if r == "eye" and plan.source_part[k] == s]
            faces = np.flatnonzero(np.isin(target_part, parts))
            if part_role(source.part_names[s]) == "eye" and len(faces):
                onto[on == s] = len(groups)
                groups.append(faces)
    triangle, bary = np.zeros(len(P), dtype=np.int64), np.zeros((len(P), 3))
    for k, faces in enumerate(groups):
        ids = np.flatnonzero(onto == k)
        tri, b = closest_points(target_V, target_F[faces], P[ids])
        triangle[ids], bary[ids] = faces[tri], b
    carried = LandmarkEmbedding(triangle, bary, embedding.mask.copy(),
                                None if embedding.contour is None else embedding.contour.copy())
    return carried, P


def clone_rig(source: Rig, target: Rig, source_points: np.ndarray, target_points: np.ndarray,
              options: CloneOptions = CloneOptions(), landmarks: LandmarkEmbedding | None = None) -> CloneResult:
    """Give ``target`` (a rig or a bare mesh as a rig with no shapes) ``source``'s blendshapes.

    Parameters
    ----------
    source : Rig
        The rig whose expressions are cloned (metres, +Y up, facing +Z).
    target : Rig
        The character's neutral (same conventions); its own blendshapes, if any, are replaced.
    source_points, target_points : ndarray, float64, (m, 3)
        Corresponding points on the two neutrals, metres, ``m >= 4``.
    landmarks : LandmarkEmbedding, optional
        The tracker's landmarks on the target's neutral, where it was tracked: each
        eyeBlink is scaled to close its lids by them (:func:`rig._lids.close_lids`).

    Raises
    ------
    CorrespondenceError
        If the correspondences cannot determine a warp.
    """
    seconds = {}
    clock = time.perf_counter()
    warp = rbf_warp(source_points, target_points, options.kernel, options.epsilon)
    D = warp(source.neutral)
    affine = fit_affine(np.asarray(source_points, float), np.asarray(target_points, float))
    seconds["warp"] = time.perf_counter() - clock

    clock = time.perf_counter()
    T, TF = target.neutral, target.faces
    T_normals, _ = vertex_normals(T, TF)
    centre = D.mean(axis=0)
    plan = plan_parts(source, target, D)
    groups = part_groups(source, TF, target.face_part, plan.source_part, len(T))
    target_skin = target.face_indices_of_part(target.skin_part)
    embedding = None
    if source.embedding is not None:
        embedding, P = carry_embedding(source.embedding, source, warp, T, TF, target_skin, target.face_part, plan)
        if options.lip_line:
            groups = _lip_groups(source, target, embedding, groups)
    smap = surface_map(D, source.faces, T, T_normals, groups, centre, options.max_angle_deg, options.max_distance)
    seconds["correspondence"] = time.perf_counter() - clock

    clock = time.perf_counter()
    maps = local_maps(source.neutral, D, source.faces, options.frames)
    deltas = motion_vector_transfer(source.deltas, maps, source.faces, smap)
    if options.method == "dt":
        deltas = _transfer_dt(source, target, groups, D, maps, smap, deltas, options)
    deltas = rigid_parts(source, target, plan, D, affine[:, :3], deltas)
    # Only the surface parts fade; the rigid and following parts' rows are set on their own.
    deltas = fade_uncovered(T, TF, deltas, smap.covered | ~_on_roles(target, plan, SURFACE_ROLES), options.fade)
    deltas = follow_skin(target, plan, deltas)
    deltas = close_lids(deltas, source.names, T, TF, landmarks)
    seconds["transfer"] = time.perf_counter() - clock

    residual = float("nan")
    if embedding is not None:
        mask = source.embedding.mask
        residual = float(np.sqrt(np.mean(np.sum((P[mask] - embedding.points(T, TF)[mask]) ** 2, axis=1))))
    face_part = target.face_part
    curtain = np.zeros(0, dtype=np.int64)
    if options.open_mouth and embedding is not None and len(embedding.triangle) >= 468 and "jawOpen" in source.names:
        curtain = mouth_curtain(T, TF, target_skin, deltas[source.names.index("jawOpen")], embedding.points(T, TF))
        if len(curtain):
            TF, face_part, embedding = _cut(T, TF, face_part, embedding, curtain, target.part_names.index(target.skin_part))
    if options.lip_line and embedding is not None and len(embedding.triangle) >= 468:
        skin_faces = np.flatnonzero(face_part == target.part_names.index(target.skin_part))
        embedding = inner_lips_on_their_lips(T, TF, skin_faces, embedding)
    if options.unfold:
        clock = time.perf_counter()
        surface = np.isin(face_part, [k for k, name in enumerate(target.part_names) if plan.role[k] in SURFACE_ROLES])
        source_surface = np.isin(source.face_part, [k for k, name in enumerate(source.part_names)
                                                    if part_role(name) in SURFACE_ROLES])
        deltas = unfold_clone(T, TF[surface], deltas, source.neutral, source.faces, source.deltas,
                              smap.triangle, smap.covered, source_surface)
        seconds["unfold"] = time.perf_counter() - clock
    rig = Rig(T, deltas, list(source.names), TF, face_part, list(target.part_names), embedding)
    return CloneResult(rig, smap, D, affine, residual, seconds, plan, curtain)
