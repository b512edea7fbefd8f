"""Expression cloning of a character made of parts: which source part drives each target
part, and how a part that is not skin moves.

Each target part gets a role (``rig.ROLES``): from its name (``Eyeball_L``: eye,
``upperTeeth``: teeth, ``Eyelashes``: lash; :func:`rig.part_role`), or, where the name
says nothing (``Mesh.003``, an OBJ's unnamed pieces), from where it lies: the source part
nearest most of its vertices on the warped source. Then

- **skin** and **tongue** parts take motion-vector transfer from the source part of that
  role (the same as a one-part character);
- **eye** parts turn rigidly: each shape's rotation of the source eyeball on that side
  (a least-squares rigid fit of its motion), carried into the target's frame, about the
  target eyeball's own centre (a sphere fitted to its vertices), so gaze angles are kept
  whatever the eye's size or placement;
- **teeth** (gums with them) move rigidly, each connected piece with the source's teeth piece
  nearest most of its vertices (upper teeth stay, lower teeth follow the jaw);
- **lash** and **attach** parts (lashes, brows, the lids' wet films) follow the target's
  cloned skin: an attach vertex as its nearest skin point, a lash vertex as the skin point
  under its nearest root, so strands ride the lids unbent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rig._closest import closest_points
from rig._mesh import pieces
from rig._rig import Rig, part_role

#: The roles whose parts move by motion-vector transfer from a source part.
SURFACE_ROLES = ("skin", "tongue")


@dataclass(frozen=True)
class PartPlan:
    """Per target part: its role and the source part (index) its motion comes from."""

    role: list[str]
    source_part: list[int]

    def vertices(self, target: Rig, roles: tuple[str, ...]) -> np.ndarray:
        """Target vertices on parts of any of ``roles``, sorted."""
        keep = [k for k, r in enumerate(self.role) if r in roles]
        return np.unique(target.faces[np.isin(target.face_part, keep)])


def _source_roles(source: Rig) -> list[str]:
    return [part_role(name) or "skin" for name in source.part_names]


def plan_parts(source: Rig, target: Rig, D: np.ndarray) -> PartPlan:
    """Roles and source parts of ``target``'s parts; ``D`` is the warped source (n_source, 3)."""
    from scipy.spatial import cKDTree

    src_roles = _source_roles(source)
    skin = source.part_names.index(source.skin_part)
    src_vertices = [source.vertices_of_part(p) for p in source.part_names]
    owner = np.full(len(D), skin, dtype=np.int64)
    for k, v in enumerate(src_vertices):
        if k != skin:
            owner[v] = k
    tree = cKDTree(D)
    roles, sources = [], []
    for k, name in enumerate(target.part_names):
        faces = target.face_part == k
        if not faces.any():
            roles.append("skin")
            sources.append(skin)
            continue
        v = np.unique(target.faces[faces])
        nearest = owner[tree.query(target.neutral[v])[1]]
        role = part_role(name)
        if role is None:
            role = src_roles[int(np.bincount(nearest, minlength=len(src_roles)).argmax())]
        candidates = [s for s, r in enumerate(src_roles) if r == role and len(src_vertices[s])]
        if role in ("lash", "attach") or not candidates:
            role = role if role in ("lash", "attach") else "skin"
            roles.append(role)
            sources.append(skin)
            continue
        # Of the source parts of this role, the one the part lies nearest (an eye's side).
        centre = target.neutral[v].mean(axis=0)
        best = min(candidates, key=lambda s: np.linalg.norm(D[src_vertices[s]].mean(axis=0) - centre))
        roles.append(role)
        sources.append(best)
    return PartPlan(roles, sources)


def rigid_motions(P: np.ndarray, deltas: np.ndarray):
    """Least-squares rigid motions of the points ``P`` (n, 3) under each of ``deltas`` (K, n, 3):
    ``R`` (K, 3, 3), ``t`` (K, 3) and the centre ``c`` (3,) with ``P + δ ≈ R (P − c) + c + t``."""
    c = P.mean(axis=0)
    X = P - c
    Y = X[None] + deltas - deltas.mean(axis=1, keepdims=True)
    H = np.einsum("ni,knj->kij", X, Y)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("kij,kjl->kil", U, Vt)))
    S = np.zeros_like(H)
    S[:, 0, 0] = S[:, 1, 1] = 1.0
    S[:, 2, 2] = d
    R = np.einsum("kji,kjl,klm->kim", Vt, S, np.transpose(U, (0, 2, 1)))
    return R, deltas.mean(axis=1), c


def sphere_centre(P: np.ndarray) -> np.ndarray:
    """Centre of the least-squares sphere through ``P`` (n, 3); the mean where they are too few
    or too flat for one."""
    if len(P) < 4:
        return P.mean(axis=0)
    A = np.hstack([2 * P, np.ones((len(P), 1))])
    sol, *_ = np.linalg.lstsq(A, (P * P).sum(axis=1), rcond=None)
    centre = sol[:3]
    radius = np.sqrt(max(sol[3] + centre @ centre, 0.0))
    spread = np.ptp(P, axis=0).max()
    return centre if 0 < radius < spread else P.mean(axis=0)


def _carried(R: np.ndarray, t: np.ndarray, X: np.ndarray, centre: np.ndarray, A: np.ndarray,
             moving: np.ndarray) -> np.ndarray:
    """Deltas (K, n, 3) of the points ``X`` under the rigid motions ``R, t`` carried into the
    target's frame: the rotation conjugated by the correspondences' rotation ``Q`` (the polar
    part of ``A``), about ``centre``; the translation mapped by ``A``. A shape that leaves
    the source part still (``moving`` False) leaves the target part exactly still."""
    U, _, Vt = np.linalg.svd(A)
    Q = U @ Vt
    RQ = np.einsum("ij,kjl,ml->kim", Q, R, Q)
    rel = X - centre
    out = np.einsum("kij,nj->kni", RQ, rel) - rel[None] + (t @ A.T)[:, None, :]
    out[~moving] = 0.0
    return out


def rigid_parts(source: Rig, target: Rig, plan: PartPlan, D: np.ndarray, A: np.ndarray,
                deltas: np.ndarray) -> np.ndarray:
    """``deltas`` (K, n_target, 3) with the eye and teeth parts' rows replaced by their rigid
    motions (the module's text); ``A`` is the correspondences' linear map (3, 3)."""
    from scipy.spatial import cKDTree

    out = np.array(deltas, copy=True)
    for k, role in enumerate(plan.role):
        if role not in ("eye", "teeth") or not (target.face_part == k).any():
            continue
        s = plan.source_part[k]
        sv = source.vertices_of_part(source.part_names[s])
        tv = target.vertices_of_part(target.part_names[k])
        if role == "eye":
            R, t, c = rigid_motions(source.neutral[sv], source.deltas[:, sv])
            # The source eyeball's travel measured about its own sphere's centre (where it pivots).
            pivot = sphere_centre(source.neutral[sv])
            t = t + np.einsum("kij,j->ki", R - np.eye(3), pivot - c)
            # The eyeball's centre: of all the target's eye parts on this side (sclera, cornea).
            side = [j for j, r in enumerate(plan.role) if r == "eye" and plan.source_part[j] == s]
            centre = sphere_centre(target.neutral[np.unique(target.faces[np.isin(target.face_part, side)])])
            out[:, tv] = _carried(R, t, target.neutral[tv], centre, A, np.abs(source.deltas[:, sv]).max(axis=(1, 2)) > 0)
            continue
        # Teeth: each target piece moves with the source's teeth piece nearest most of its
        # vertices (so a lower tooth near the bite does not go with the upper teeth).
        piece = pieces(source.faces, source.n_vertices)[1]
        nearest = piece[sv[cKDTree(D[sv]).query(target.neutral[tv])[1]]]
        own = pieces(target.faces, target.n_vertices)[1][tv]
        vote = {p: np.bincount(nearest[own == p]).argmax() for p in np.unique(own)}
        chosen = np.array([vote[p] for p in own])
        for label in np.unique(chosen):
            rows = tv[chosen == label]
            pv = np.flatnonzero(piece == label)
            R, t, _ = rigid_motions(source.neutral[pv], source.deltas[:, pv])
            moving = np.abs(source.deltas[:, pv]).max(axis=(1, 2)) > 0
            out[:, rows] = _carried(R, t, target.neutral[rows], D[pv].mean(axis=0), A, moving)
    return out


def follow_skin(target: Rig, plan: PartPlan, deltas: np.ndarray, root_gap: float = 0.001) -> np.ndarray:
    """``deltas`` with the lash and attach parts' rows moving with the target's skin parts: an
    attach vertex (a film on the skin) as its nearest skin point; a lash vertex as the skin
    point under the root nearest it along the skin (its piece's vertices no more than
    ``root_gap`` metres farther from the skin than the piece's nearest; the distance taken
    across the skin's normal there, since a strand stands off the skin: its tip may lie
    nearer a neighbouring strand's root than its own), so a strand keeps its shape as the
    lid carries it."""
    follow = plan.vertices(target, ("lash", "attach"))
    skin_faces = np.flatnonzero(np.isin(target.face_part, [k for k, r in enumerate(plan.role) if r == "skin"]))
    out = np.array(deltas, copy=True)
    if len(follow) == 0 or len(skin_faces) == 0:
        return out
    P = target.neutral[follow]
    tri, bary = closest_points(target.neutral, target.faces[skin_faces], P)
    corners = target.faces[skin_faces[tri]]
    gap = np.linalg.norm(np.einsum("nc,ncj->nj", bary, target.neutral[corners]) - P, axis=1)
    lash = np.isin(follow, plan.vertices(target, ("lash",)))
    if lash.any():
        piece = pieces(target.faces, target.n_vertices)[1][follow]
        nearest = np.full(piece.max() + 1, np.inf)
        np.minimum.at(nearest, piece[lash], gap[lash])
        is_root = lash & (gap <= nearest[piece] + root_gap)
        a, b, c = (target.neutral[corners[:, j]] for j in range(3))
        normal = np.cross(b - a, c - a)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        anchor = np.arange(len(follow))
        for k in np.unique(piece[lash]):  # a strand's vertices take one of its own roots
            members = np.flatnonzero(lash & (piece == k))
            roots = np.flatnonzero(is_root & (piece == k))
            d = P[members][:, None] - P[roots][None]
            along = d - np.einsum("mrj,rj->mr", d, normal[roots])[..., None] * normal[roots]
            anchor[members] = roots[np.argmin(np.linalg.norm(along, axis=2), axis=1)]
        corners, bary = corners[anchor], bary[anchor]
    out[:, follow] = np.einsum("nc,kncj->knj", bary, deltas[:, corners])
    return out
