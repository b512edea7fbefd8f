"""Folds a clone makes that the source does not: smoothed out.

Motion-vector transfer carries each source triangle's motion to the target vertices on it.
Where a finer or differently shaped target packs several small triangles into a region
where the motion turns sharply (the top of a raised brow, a mouth corner), some of them
turn over at full weight: a fold, lit back to front in every render. Such a shape's motion
is smoothed where it folds: the flipped triangles' corners and their neighbours take a
step towards the mean motion of their neighbours, the neighbourhood growing by a ring
every few rounds while a fold persists, until no triangle is turned over or the rounds
run out (a shape then left with more folds than some round had goes back to that round:
at a pressed mouth's corner the widening smoothing can turn more over than it rights).
Everywhere else the motion is left exactly as transferred.

Cloning (:func:`unfold_clone`) smooths every fold of a shape whose source folds nothing on
its own mesh. A shape that folds on the source too (a closing lid, pressed lips) keeps the
folds over and beside the source's own, and is smoothed elsewhere (a double chin that
jawOpen creases) only where that turns fewer triangles over and changes the shape by no
more than :data:`MOST_CHANGE`: smoothing a coarse mesh's closing lid stops the lids meeting.
Where such a shape still folds more of the target's surface than the source's own folds do
of the source's (by count and by area, past :data:`OVER` times), it is smoothed over its
folds too, the source's included, down to that share, again by no more than MOST_CHANGE.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp

from rig._falloff import _edges

#: Rounds of smoothing per shape, the step towards the neighbours' mean each takes, and
#: the rounds after which the smoothed neighbourhood grows by a ring.
ROUNDS = 40
STEP = 0.5
GROW = 4
#: The largest change (relative RMS) smoothing may make to a shape that folds on the source too.
MOST_CHANGE = 0.1
#: How many times the source's own folds (by count or by area) a clone's shape may fold.
OVER = 1.1


def _normals(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    return np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])


def turned_over(V: np.ndarray, F: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Mask (m,) of the triangles of ``F`` whose normal turns by more than 90 degrees when
    ``V`` moves by ``delta`` (at weight 1)."""
    return _Surface(V, F).turned(delta)


def near_source_folds(source_F: np.ndarray, folded: np.ndarray, triangle: np.ndarray) -> np.ndarray:
    """Mask (K, n) of the target vertices lying (``triangle``: each one's source triangle)
    on or beside a source triangle that the same shape turns over on the source itself
    (``folded``, (K, m) per shape): a fold the source makes (a closing lid, lips pressed
    together) is the expression's own."""
    out = np.zeros((len(folded), len(triangle)), dtype=bool)
    for k, f in enumerate(folded):
        if f.any():
            out[k] = np.isin(source_F, np.unique(source_F[f])).any(axis=1)[triangle]
    return out


class _Surface:
    """Triangles ``F`` of the mesh ``V`` with what testing and smoothing their folds needs:
    the normals at rest and each triangle's share of the area, and, built when first
    smoothed, the edge graph (``A``, ``degree``) and each vertex's triangles (``incident``)."""

    def __init__(self, V: np.ndarray, F: np.ndarray):
        self.V, self.F = V, F
        self.rest = _normals(V, F)
        area = np.linalg.norm(self.rest, axis=1)
        self.share = area / max(float(area.sum()), 1e-30)

    @cached_property
    def A(self) -> sp.csr_matrix:
        e, n = _edges(self.F), len(self.V)
        return sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))

    @cached_property
    def degree(self) -> np.ndarray:
        return np.maximum(np.asarray(self.A.sum(axis=1)).ravel(), 1.0)

    @cached_property
    def incident(self) -> sp.csr_matrix:
        m = len(self.F)
        return sp.csr_matrix((np.ones(3 * m), (self.F.ravel(), np.repeat(np.arange(m), 3))), shape=(len(self.V), m))

    def turned(self, D: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """Mask of the triangles (all, or ``faces``) that turn over when the mesh moves by ``D``."""
        if faces is None:
            X, rest = (self.V + D)[self.F], self.rest
        else:
            F = self.F[faces]
            X, rest = self.V[F] + D[F], self.rest[faces]
        return (np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]) * rest).sum(axis=1) < 0

    def over(self, D: np.ndarray, allowed: np.ndarray) -> bool:
        """Whether ``D`` turns over more triangles than ``allowed`` (count, area share) lets by both."""
        flipped = self.turned(D)
        return bool(flipped.sum() > allowed[0] and self.share[flipped].sum() > allowed[1])


def unfold(V: np.ndarray, F: np.ndarray, deltas: np.ndarray, keep: np.ndarray | None = None,
           rounds: int = ROUNDS, allowed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``deltas`` (K, n, 3) with each shape smoothed where it turns triangles of ``F`` over
    (see the module's text), and the triangles still turned over per shape (K,).

    ``keep`` (K, n): per shape, vertices left as they are; a triangle turned over with a
    corner among them is the expression's own fold and is left too (:func:`near_source_folds`).
    ``allowed`` (K, 2): per shape, a count of turned-over triangles and a share of ``F``'s
    area at or under either of which the shape is left as it is (None: no fold is allowed).
    Only vertices in the turned-over triangles' neighbourhoods change, through the edges of
    ``F``; rows of vertices on no triangle of ``F`` are returned unchanged.
    """
    if len(F) == 0:
        return np.array(deltas, dtype=np.float64, copy=True), np.zeros(len(deltas), dtype=np.int64)
    return _unfold(_Surface(V, F), deltas, keep, rounds, allowed)


def _unfold(mesh: _Surface, deltas, keep=None, rounds: int = ROUNDS, allowed=None):
    out = np.array(deltas, dtype=np.float64, copy=True)
    left = np.zeros(len(out), dtype=np.int64)
    F, A, n = mesh.F, mesh.A, len(mesh.V)
    for k in range(len(out)):
        D = out[k]
        kept = np.zeros(n, dtype=bool) if keep is None else keep[k]
        own = kept[F].any(axis=1)
        if own.all():  # every triangle is the expression's own: nothing to smooth
            continue
        count, most = (-1, -1.0) if allowed is None else allowed[k]
        turned = mesh.turned(D)
        flipped = turned & ~own
        best = (int(flipped.sum()), D.copy())
        for r in range(rounds):
            if not flipped.any() or flipped.sum() <= count or mesh.share[flipped].sum() <= most:
                break
            region = np.zeros(n, dtype=bool)
            region[F[flipped].ravel()] = True
            for _ in range(1 + r // GROW):  # the neighbourhood widens while a fold persists
                region |= (A @ region.astype(np.float64)) > 0
            rows = np.flatnonzero(region & ~kept)
            mean = (A[rows] @ D) / mesh.degree[rows, None]
            D[rows] += STEP * (mean - D[rows])
            moved = np.unique(mesh.incident[rows].indices)  # only their triangles can have turned
            turned[moved] = mesh.turned(D, moved)
            flipped = turned & ~own
            if flipped.sum() < best[0]:
                best = (int(flipped.sum()), D.copy())
        if flipped.sum() > best[0]:
            D[:] = best[1]
            flipped = mesh.turned(D) & ~own
        left[k] = int(flipped.sum())
    return out, left


def unfold_clone(V: np.ndarray, F: np.ndarray, deltas: np.ndarray, source_V: np.ndarray, source_F: np.ndarray,
                 source_deltas: np.ndarray, triangle: np.ndarray, covered: np.ndarray,
                 source_surface: np.ndarray | None = None) -> np.ndarray:
    """A clone's ``deltas`` (K, n, 3) unfolded on the target's surface triangles ``F`` (see
    the module's text); ``triangle`` (n,) is each target vertex's source triangle, valid
    where ``covered``; ``source_surface`` (m,) marks the source's surface triangles, whose
    area the source's folds are measured against (None: all of ``source_F``)."""
    source = _Surface(source_V, source_F)
    folded = np.array([source.turned(d) for d in source_deltas]).reshape(len(source_deltas), -1)
    own = folded.any(axis=1)
    if len(F) == 0:
        return np.array(deltas, dtype=np.float64, copy=True)
    mesh = _Surface(V, F)
    out, _ = _unfold(mesh, deltas, np.repeat(own[:, None], len(V), axis=1))
    if not own.any():
        return out
    near = near_source_folds(source_F, folded, triangle) & np.asarray(covered, dtype=bool)
    near[~own] = True
    trial, _ = _unfold(mesh, deltas, near)
    for k in np.flatnonzero(own):
        fewer = mesh.turned(trial[k]).sum() < mesh.turned(deltas[k]).sum()
        if fewer and _change(trial[k], deltas[k]) <= MOST_CHANGE:
            out[k] = trial[k]
    # A finer or reshaped mesh can fold more of its skin than the source does even over the
    # source's own folds: those are smoothed down to the source's share (by count or by
    # area), while that changes the shape by no more than MOST_CHANGE.
    surface = np.ones(len(source_F), dtype=bool) if source_surface is None else np.asarray(source_surface, dtype=bool)
    area = np.linalg.norm(source.rest, axis=1) * surface
    allowed = np.stack([np.floor(OVER * folded[:, surface].sum(axis=1)),
                        OVER * (folded * area).sum(axis=1) / max(float(area.sum()), 1e-30)], axis=1)
    over = [k for k in np.flatnonzero(own) if mesh.over(out[k], allowed[k])]
    if over:
        trial, _ = _unfold(mesh, out[over], allowed=allowed[over])
        for j, k in enumerate(over):
            if _change(trial[j], deltas[k]) <= MOST_CHANGE:
                out[k] = trial[j]
    return out


def _change(D: np.ndarray, D0: np.ndarray) -> float:
    """The relative RMS change from ``D0`` to ``D``."""
    return float(np.sqrt(np.sum((D - D0) ** 2) / max(float(np.sum(D0 ** 2)), 1e-30)))
