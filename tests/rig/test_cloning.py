"""Expression cloning: exactness under known maps, and its refusals.

The exact answer is known when the target is the source under an affine map ``A``,
remeshed so that no vertex is a source vertex: each target vertex lies at barycentric
``b`` in source triangle ``t``, so its true motion is ``A · (b · delta[t])``.
"""

import numpy as np
import pytest

from physrig import CorrespondenceError
from rig import CloneOptions, Rig, clone_rig
from rig._correspondence import cylindrical_projection
from rig._transfer import local_maps
from tests.characters import remesh

#: Stable landmarks used as correspondences (eye and mouth corners, nose, brows, chin, cheeks).
IDS = [33, 133, 362, 263, 1, 6, 168, 48, 278, 61, 291, 0, 17, 152, 10, 70, 105, 336, 334, 50, 280]


@pytest.fixture(scope="module")
def source(default_rig):
    from pipeline import ensure_embedding

    return ensure_embedding(default_rig)


def _points(rig):
    return rig.embedding.points(rig.neutral, rig.faces)[IDS]


def _affine():
    th = np.radians(20.0)
    R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    A = R @ np.array([[1.15, 0.12, 0.0], [0.0, 0.9, 0.08], [0.05, 0.0, 1.05]])  # non-uniform scale and shear
    return A, np.array([0.01, -0.02, 0.03])


def _remeshed(source, A, b):
    V2, F2, tri, bary, face_of = remesh(source.neutral, source.faces)
    target = Rig(V2 @ A.T + b, np.zeros((0, len(V2), 3)), [], F2, source.face_part[face_of], source.part_names)
    truth = np.einsum("ij,kijl->kil", bary, source.deltas[:, source.faces[tri]]) @ A.T
    return target, truth


def _surface(rig):
    """The vertices that move by transfer (skin and tongue); eyes and teeth turn rigidly."""
    return np.union1d(rig.vertices_of_part("skin"), rig.vertices_of_part("tongue"))


def _relative_rms(result, truth, rows=slice(None)):
    err = result.rig.deltas[:, rows] - truth[:, rows]
    return np.sqrt((err ** 2).sum(axis=(1, 2)) / np.maximum((truth[:, rows] ** 2).sum(axis=(1, 2)), 1e-30))


def _angle(R):
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))


@pytest.mark.parametrize("method", ["mvt", "dt"])
def test_target_equal_to_source_gets_the_source_deltas(source, method):
    P = _points(source)
    result = clone_rig(source, source, P, P, CloneOptions(method=method))
    assert len(result.uncovered) == 0
    surface = np.union1d(source.vertices_of_part("skin"), source.vertices_of_part("tongue"))
    np.testing.assert_allclose(result.rig.deltas[:, surface], source.deltas[:, surface], rtol=0, atol=1e-6)
    # Eyes and teeth move by the rigid fit of the source's motion, which its linear shapes
    # follow only to first order: within 2% of the teeth's 31 mm in jawOpen.
    rigid = np.setdiff1d(np.arange(source.n_vertices), surface)
    np.testing.assert_allclose(result.rig.deltas[:, rigid], source.deltas[:, rigid], rtol=0, atol=7e-4)
    assert result.rig.names == source.names


def test_affine_remeshed_target_gets_the_mapped_deltas(source):
    A, b = _affine()
    target, truth = _remeshed(source, A, b)
    # The mapped deltas themselves turn a few of the finer mesh's triangles over, which the
    # unfolding smooths (tested below): here the transfer alone is checked.
    result = clone_rig(source, target, _points(source), _points(source) @ A.T + b, CloneOptions(unfold=False))
    assert len(result.uncovered) == 0
    rel = _relative_rms(result, truth, _surface(target))
    assert rel.max() <= 0.02, (source.names[int(rel.argmax())], rel.max())
    # The eyeballs turn rigidly through the source's angles (an affine map would shear them).
    from rig._parts import rigid_motions

    for part in ("eye_left", "eye_right"):
        sv, tv = source.vertices_of_part(part), target.vertices_of_part(part)
        moved = np.abs(source.deltas[:, sv]).max(axis=(1, 2)) > 0
        R_s = rigid_motions(source.neutral[sv], source.deltas[moved][:, sv])[0]
        R_t = rigid_motions(target.neutral[tv], result.rig.deltas[moved][:, tv])[0]
        np.testing.assert_allclose(_angle(R_t), _angle(R_s), rtol=0.02)
    # The warp reproduces an affine map exactly (its polynomial part).
    np.testing.assert_allclose(result.deformed_source, source.neutral @ A.T + b, atol=1e-9)
    np.testing.assert_allclose(result.affine, np.hstack([A, b[:, None]]), atol=1e-9)


def test_deformation_transfer_on_the_affine_remeshed_target(source):
    """DT samples each target triangle's gradient at four points, so on another tessellation
    it is approximate: within 3% overall (measured 2.0%), against MVT's 0.02%."""
    A, b = _affine()
    target, truth = _remeshed(source, A, b)
    result = clone_rig(source, target, _points(source), _points(source) @ A.T + b, CloneOptions(method="dt"))
    rows = _surface(target)
    err = result.rig.deltas[:, rows] - truth[:, rows]
    assert np.sqrt((err ** 2).sum() / (truth[:, rows] ** 2).sum()) <= 0.03


def test_the_papers_surface_frames_are_exact_for_a_similarity(source):
    """With the paper's literal frames (normal + tangent, bounding-box ratios), a rotation
    with a uniform scale is transferred exactly: the boxes scale by s on every axis."""
    th = np.radians(30.0)
    s = 1.2
    A = s * np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    b = np.array([0.0, 0.05, 0.0])
    target, truth = _remeshed(source, A, b)
    result = clone_rig(source, target, _points(source), _points(source) @ A.T + b,
                       CloneOptions(frames="surface", unfold=False))
    assert _relative_rms(result, truth, _surface(target)).max() <= 1e-6


def _grid(cols: int, rows: int):
    """A flat grid of unit squares, two triangles each: vertices (x, y, 0), triangles and
    the (rows, cols) table of vertex indices."""
    x, y = np.meshgrid(np.arange(cols, dtype=float), np.arange(rows, dtype=float))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(x.size).reshape(rows, cols)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]), idx


def test_unfold_removes_a_fold_and_touches_only_its_neighbourhood():
    """On a flat grid, one vertex pushed 1.5 edges sideways turns its triangles over:
    unfolded, none is turned over, vertices more than a few rings away keep their motion
    exactly, and a shape whose rows are all kept is returned as it was."""
    from rig._unfold import turned_over, unfold

    V, F, idx = _grid(12, 12)
    deltas = np.zeros((2, len(V), 3))
    deltas[:, idx[6, 6]] = [1.5, 0.0, 0.0]
    deltas[:, :, 2] = 0.01 * V[:, 0]  # a gentle tilt everywhere, which must stay
    assert turned_over(V, F, deltas[0]).sum() >= 2
    keep = np.zeros((2, len(V)), dtype=bool)
    keep[1] = True
    out, left = unfold(V, F, deltas, keep)
    assert left.tolist() == [0, 0] and not turned_over(V, F, out[0]).any()
    far = np.abs(V[:, :2] - V[idx[6, 6], :2]).max(axis=1) > 6
    np.testing.assert_array_equal(out[0, far], deltas[0, far])
    np.testing.assert_array_equal(out[1], deltas[1])


def test_unfold_stops_once_a_shape_folds_no_more_than_allowed():
    """A row of six vertices pushed four edges sideways on a flat grid turns 12 triangles
    over. Allowed as many as it turns, it is left exactly as it is; allowed one fewer (by
    count, or by their share of the area), the smoothing stops at or under that, short of
    unfolding everything, and changes the shape less than unfolding it all does."""
    from rig._unfold import turned_over, unfold

    V, F, idx = _grid(16, 12)
    D = np.zeros((1, len(V), 3))
    D[0, idx[3:9, 7]] = [4.0, 0.0, 0.0]
    count = int(turned_over(V, F, D[0]).sum())
    assert count == 12
    same, left = unfold(V, F, D, allowed=np.array([[count, -1.0]]))
    np.testing.assert_array_equal(same, D)
    full, _ = unfold(V, F, D)
    area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    share = (count - 1) * area[0] / area.sum()  # the grid's triangles are all the same size
    for allowed in ([count - 1, -1.0], [-1, share]):
        out, left = unfold(V, F, D, allowed=np.array([allowed]))
        assert 0 < left[0] <= count - 1
        assert np.abs(out - D).sum() < np.abs(full - D).sum()


def test_a_clone_folds_no_more_than_the_source_where_the_source_folds_too(source):
    """On the double-chin target (the source's own mesh, reshaped 3 cm under the chin and by
    under a millimetre at the mouth) mouthClose presses the mouth corners as the source
    does: it turns over no more triangles than the source's own mouthClose (+10%), and the
    clone's mouthClose stays within 10% of the mapped motion (relative RMS)."""
    from rig._unfold import turned_over

    target = _double_chin(source)
    V, P = target.neutral, _points(source)
    plain = clone_rig(source, target, P, P, CloneOptions(unfold=False))
    result = clone_rig(source, target, P, P)
    k = source.names.index("mouthClose")
    F = source.faces[np.isin(source.face_part, [0, 4])]  # skin and tongue
    own = turned_over(source.neutral, F, source.deltas[k]).sum()
    assert own >= 10
    assert turned_over(V, F, result.rig.deltas[k]).sum() <= 1.1 * own
    change = result.rig.deltas[k] - plain.rig.deltas[k]
    assert np.sqrt((change ** 2).sum() / (plain.rig.deltas[k] ** 2).sum()) <= 0.1


def test_unfolding_smooths_only_the_folds_the_source_does_not_make(source):
    """On the finer affine target the mapped deltas turn triangles over in shapes whose
    source turns none (the mouth corner in mouthSmileRight): unfolded, those shapes turn
    none over and stay within 10% of the mapped deltas (relative RMS); shapes that fold on
    the source too (the blinks' lids) change only where that turns fewer over, and by at
    most 10%."""
    from rig._unfold import turned_over

    A, b = _affine()
    target, truth = _remeshed(source, A, b)
    P, Q = _points(source), _points(source) @ A.T + b
    plain = clone_rig(source, target, P, Q, CloneOptions(unfold=False))
    result = clone_rig(source, target, P, Q)
    F = result.rig.faces[np.isin(result.rig.face_part, [0, 4])]  # skin and tongue
    own = np.array([turned_over(source.neutral, source.faces, d).any() for d in source.deltas])
    before = np.array([turned_over(target.neutral, F, d).sum() for d in plain.rig.deltas])
    after = np.array([turned_over(target.neutral, F, d).sum() for d in result.rig.deltas])
    assert before[~own].sum() >= 3 and after[~own].sum() == 0, (before[~own].sum(), after[~own].sum())
    assert _relative_rms(result, truth, _surface(target)).max() <= 0.1
    for k in np.flatnonzero(own):  # smoothed only where that helps, and by at most 10%
        assert after[k] <= before[k]
        change = result.rig.deltas[k] - plain.rig.deltas[k]
        assert np.sqrt((change ** 2).sum() / (plain.rig.deltas[k] ** 2).sum()) <= 0.1


def test_local_maps_are_the_affine_map():
    """On a curved patch under an affine map every vertex's map is that map."""
    from rig._shapes import icosphere

    V, F = icosphere(2)
    A = np.array([[1.3, 0.2, 0.0], [0.0, 0.7, 0.1], [0.1, 0.0, 1.1]])
    maps = local_maps(V, V @ A.T, F)
    np.testing.assert_allclose(maps, np.broadcast_to(A, maps.shape), atol=1e-9)


def test_cylindrical_projection_finds_points_across_the_seam():
    """Points on a cylinder's surface, including those straddling the seam at the back
    (angle ±π), land on the triangle that holds them with the right barycentric weights."""
    n_a, n_h = 32, 6
    ang = np.linspace(-np.pi, np.pi, n_a, endpoint=False) + np.pi / n_a  # no vertex exactly on the seam
    h = np.linspace(-0.1, 0.1, n_h)
    V = np.array([[0.1 * np.sin(a), y, 0.1 * np.cos(a)] for y in h for a in ang])
    F = []
    for j in range(n_h - 1):
        for i in range(n_a):
            a, b = j * n_a + i, j * n_a + (i + 1) % n_a
            F += [[a, b, a + n_a], [b, b + n_a, a + n_a]]
    F = np.array(F)
    rng = np.random.default_rng(1)
    tri = rng.integers(0, len(F), 200)
    tri[:4] = [2 * (n_a - 1), 2 * (n_a - 1) + 1, 2 * (2 * n_a - 1), 2 * (2 * n_a - 1) + 1]  # seam triangles
    bary = rng.dirichlet(np.ones(3), 200)
    P = np.einsum("ij,ijk->ik", bary, V[F[tri]])
    found, fb, gap = cylindrical_projection(V, F, P, np.zeros(3))
    np.testing.assert_array_equal(found, tri)
    np.testing.assert_allclose(fb, bary, atol=1e-9)
    assert gap.max() < 1e-12


def test_target_vertices_the_source_does_not_cover_get_no_motion(source):
    """A vertex far from the face (a hat's brim) gets no motion and is reported."""
    V = np.vstack([source.neutral, [[0.0, 0.30, 0.0], [0.02, 0.30, 0.0], [0.0, 0.30, 0.02]]])
    n = len(source.neutral)
    F = np.vstack([source.faces, [[n, n + 1, n + 2]]])
    target = Rig(V, np.zeros((0, len(V), 3)), [], F, np.append(source.face_part, 0), source.part_names)
    P = _points(source)
    result = clone_rig(source, target, P, P)
    np.testing.assert_array_equal(result.uncovered, [n, n + 1, n + 2])
    assert np.abs(result.rig.deltas[:, n:]).max() == 0.0
    rows = _surface(source)
    np.testing.assert_allclose(result.rig.deltas[:, rows], source.deltas[:, rows], atol=1e-9)


def test_non_manifold_target_is_handled(source):
    """A fin (a third triangle on an existing edge) makes the target non-manifold; cloning
    still gives every vertex its motion."""
    V = np.vstack([source.neutral, source.neutral[source.faces[0]].mean(axis=0) + [0, 0, 0.001]])
    n = len(source.neutral)
    a, b = source.faces[0, :2]
    F = np.vstack([source.faces, [[a, b, n]]])
    target = Rig(V, np.zeros((0, len(V), 3)), [], F, np.append(source.face_part, 0), source.part_names)
    P = _points(source)
    result = clone_rig(source, target, P, P)
    rows = _surface(source)
    np.testing.assert_allclose(result.rig.deltas[:, rows], source.deltas[:, rows], atol=1e-9)
    assert np.isfinite(result.rig.deltas[:, n]).all()
    dt = clone_rig(source, target, P, P, CloneOptions(method="dt"))
    assert np.abs(dt.rig.deltas[:, :n] - source.deltas).max() < 1e-3


@pytest.mark.parametrize("make, message", [
    (lambda P: P[:3], "at least 4 correspondences"),
    (lambda P: np.vstack([P[:5], P[:1]]), "same source point"),
    (lambda P: P * [1, 1, 0], "on a plane"),
    (lambda P: np.where(np.arange(len(P))[:, None] == 2, np.nan, P), "NaN"),
])
def test_bad_correspondences(source, make, message):
    P = make(_points(source))
    with pytest.raises(CorrespondenceError, match=message):
        clone_rig(source, source, P, P)


def test_local_maps_on_a_planar_patch_keep_the_normal():
    """A flat grid says nothing about its normal: the map scales it by the mean in-plane
    ratio, orientation kept (no collapse of normal motion, no mirror)."""
    x, y = np.meshgrid(np.arange(5.0), np.arange(5.0))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(25)], axis=1) * 0.01
    F = np.array([[i * 5 + j, i * 5 + j + 1, i * 5 + j + 5] for i in range(4) for j in range(4)]
                 + [[i * 5 + j + 1, i * 5 + j + 6, i * 5 + j + 5] for i in range(4) for j in range(4)])
    A = np.diag([2.0, 0.5, 1.0])
    maps = local_maps(V, V @ A.T, F)
    np.testing.assert_allclose(maps[12], np.diag([2.0, 0.5, 1.0]), atol=1e-9)


def _double_chin(source):
    """The source's mesh with a double chin 3 cm out along the normals (a bare mesh)."""
    from rig._mesh import vertex_normals

    V = source.neutral.copy()
    N, _ = vertex_normals(V, source.faces)
    skin = source.vertices_of_part("skin")
    bump = np.exp(-np.sum((V[skin] - [0.0, -0.115, 0.04]) ** 2, axis=1) / (2 * 0.025 ** 2))
    V[skin] += 0.03 * bump[:, None] * N[skin]
    return Rig(V, np.zeros((0, len(V), 3)), [], source.faces, source.face_part, source.part_names)


def _still_step(rig, deltas):
    """The largest motion (over shapes) of a vertex joined by an edge to a vertex that does not move."""
    F = rig.faces
    e = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    n = np.linalg.norm(deltas, axis=2)
    z = n == 0
    return float(np.where(z[:, e[:, 0]] ^ z[:, e[:, 1]], np.maximum(n[:, e[:, 0]], n[:, e[:, 1]]), 0).max())


def test_motion_fades_out_where_the_source_does_not_reach(source):
    """A double chin 3 cm out from the source's: the vertices there are beyond reach, and the
    jaw's motion fades into them instead of stopping at a crease."""
    target = _double_chin(source)
    P = _points(source)
    # Unfolding would smooth the crease at the chin too: the fade alone is checked here.
    still = clone_rig(source, target, P, P, CloneOptions(fade=0.0, unfold=False))
    faded = clone_rig(source, target, P, P, CloneOptions(unfold=False))
    covered = faded.surface_map.covered
    assert len(faded.uncovered) >= 10
    # Without the fade a vertex at rest sits beside one that moves centimetres.
    assert _still_step(target, still.rig.deltas) > 0.02
    # With it the largest step is no larger than the source's own (its blink's lid edge).
    assert _still_step(target, faded.rig.deltas) <= _still_step(source, source.deltas) + 1e-9
    np.testing.assert_array_equal(faded.rig.deltas[:, covered], still.rig.deltas[:, covered])
    jaw = faded.rig.deltas[source.names.index("jawOpen")]
    assert np.linalg.norm(jaw[~covered], axis=1).max() > 0.002  # the uncovered chin does move


def test_fade_is_harmonic_and_reaches_zero_at_its_radius():
    """On a strip of unit squares whose first column is covered with a motion of 1, the
    fade is exactly the smootherstep of the distance (the harmonic extension of a constant is
    that constant), zero from the radius on."""
    from rig._falloff import fade_uncovered, smootherstep

    cols, rows = 12, 3
    V, F, idx = _grid(cols, rows)
    covered = V[:, 0] == 0
    deltas = np.zeros((1, len(V), 3))
    deltas[0, covered] = [0.0, 0.0, 1.0]
    out = fade_uncovered(V, F, deltas, covered, radius=8.0)
    np.testing.assert_allclose(out[0, :, 2], smootherstep(1 - V[:, 0] / 8.0), atol=1e-12)
    assert (out[0, V[:, 0] >= 8, 2] == 0).all()
    assert smootherstep(np.array([0.0, 0.5, 1.0])).tolist() == [0.0, 0.5, 1.0]


def test_soften_supports_fades_each_shape_into_its_own_still_vertices():
    """On the strip, a shape moving its first column by 1 gets exactly the smootherstep of
    the distance beyond it (the harmonic extension of a constant), one moving the last column
    the same from the other end, and one that moves nothing stays still: each shape softens
    only where its own motion stops. Moving rows and fixed rows are left as they were."""
    from rig._falloff import smootherstep, soften_supports

    cols, rows = 12, 3
    V, F, idx = _grid(cols, rows)
    first, last = V[:, 0] == 0, V[:, 0] == cols - 1
    deltas = np.zeros((3, len(V), 3))
    deltas[0, first] = [0.0, 0.0, 1.0]
    deltas[2, last] = [1.0, 0.0, 0.0]
    out = soften_supports(V, F, deltas, radius=8.0)
    np.testing.assert_allclose(out[0, :, 2], smootherstep(1 - V[:, 0] / 8.0), atol=1e-12)
    np.testing.assert_array_equal(out[1], 0.0)
    np.testing.assert_allclose(out[2, :, 0], smootherstep(1 - (cols - 1 - V[:, 0]) / 8.0), atol=1e-12)
    np.testing.assert_array_equal(out[0, first], deltas[0, first])
    fixed = (V[:, 0] == 3) & (V[:, 1] == 1)
    held = soften_supports(V, F, deltas, radius=8.0, fixed=fixed)
    assert (held[:, fixed] == 0).all() and (held[0, V[:, 0] == 2, 2] > 0).all()
    np.testing.assert_array_equal(held[0, first], deltas[0, first])


@pytest.fixture(scope="module")
def multipart(source):
    from tests.characters import multipart_head, smooth_deformation

    V, F, part, names = multipart_head(source)
    target = Rig(V, np.zeros((0, len(V), 3)), [], F, part, names)
    return target, clone_rig(source, target, _points(source), smooth_deformation(_points(source)))


def test_multipart_character_parts_get_their_roles(multipart, source):
    target, result = multipart
    assert result.plan.role == ["skin", "eye", "eye", "teeth", "tongue", "lash"]
    assert [source.part_names[s] for s in result.plan.source_part] == [
        "skin", "eye_left", "eye_right", "teeth", "tongue", "skin"]
    assert len(result.uncovered) == 0


def test_multipart_eyeballs_turn_about_their_own_centres(multipart, source):
    """eyeLook* turns the eyeball of its side by the source's angle (within 10%), rigidly,
    and leaves the other eye still."""
    from rig._parts import rigid_motions

    target, result = multipart
    for shape, moved, still in (("eyeLookUpLeft", "Eyeball_L", "Eyeball_R"), ("eyeLookInRight", "Eyeball_R", "Eyeball_L")):
        k = source.names.index(shape)
        sv = source.vertices_of_part("eye_left" if moved.endswith("L") else "eye_right")
        tv = target.vertices_of_part(moved)
        R_s, t_s, _ = rigid_motions(source.neutral[sv], source.deltas[[k]][:, sv])
        R_t, t, _ = rigid_motions(target.neutral[tv], result.rig.deltas[[k]][:, tv])
        assert abs(_angle(R_t)[0] - _angle(R_s)[0]) <= 0.1 * _angle(R_s)[0]
        # About its own centre: the eyeball travels no farther than the source's does.
        assert np.linalg.norm(t) <= 1.2 * np.linalg.norm(t_s) + 1e-5
        assert np.abs(result.rig.deltas[k, target.vertices_of_part(still)]).max() == 0.0


def test_the_clones_iris_landmarks_sit_on_its_eyeballs(multipart, source):
    """The source's iris landmarks (468-477) lie on its eyes; the clone's lie on the eyeball
    of the same side, not on the lids in front of it (which a blink moves and the eyes'
    turn does not); on the source itself they come back exactly."""
    target, result = multipart
    side = {"eye_left": "Eyeball_L", "eye_right": "Eyeball_R"}
    iris = np.arange(468, 478)
    want = [side[source.part_names[p]] for p in source.face_part[source.embedding.triangle[iris]]]
    got = [result.rig.part_names[p] for p in result.rig.face_part[result.rig.embedding.triangle[iris]]]
    assert got == want
    own = clone_rig(source, source, _points(source), _points(source)).rig
    np.testing.assert_allclose(own.embedding.points(own.neutral, own.faces)[iris],
                               source.embedding.points(source.neutral, source.faces)[iris], atol=1e-9)


def test_multipart_teeth_follow_the_jaw_and_lashes_the_lids(multipart, source):
    from rig._parts import rigid_motions
    from tests.characters import UPPER_LIDS

    target, result = multipart
    jaw = source.names.index("jawOpen")
    teeth = target.vertices_of_part("Teeth")
    motion = np.linalg.norm(result.rig.deltas[jaw, teeth], axis=1)
    lower, upper = teeth[motion > 0.005], teeth[motion <= 0.005]
    assert len(lower) and len(upper)  # the lower teeth move with the jaw, the upper ones stay
    assert motion[motion <= 0.005].max() == 0.0
    src_teeth = source.vertices_of_part("teeth")
    src_lower = src_teeth[np.linalg.norm(source.deltas[jaw, src_teeth], axis=1) > 0.005]
    R_s = rigid_motions(source.neutral[src_lower], source.deltas[[jaw]][:, src_lower])[0]
    R_t = rigid_motions(target.neutral[lower], result.rig.deltas[[jaw]][:, lower])[0]
    np.testing.assert_allclose(_angle(R_t), _angle(R_s), rtol=0.1)
    # A blink carries the lashes' roots down with the lid: as far as the lid points they sit on.
    blink = source.names.index("eyeBlinkLeft")
    lashes = target.vertices_of_part("Eyelashes")
    roots = lashes[: len(UPPER_LIDS[0])]
    lid = result.rig.embedding.points(target.neutral + result.rig.deltas[blink], target.faces)[list(UPPER_LIDS[0])]
    lid0 = result.rig.embedding.points(target.neutral, target.faces)[list(UPPER_LIDS[0])]
    np.testing.assert_allclose(result.rig.deltas[blink, roots, 1], (lid - lid0)[:, 1], atol=0.0015)
    assert (lid - lid0)[:, 1].min() < -0.005
    # Each strand's tip rides with its root, so the lash keeps its shape over the closed lid.
    tips = lashes[len(roots): 2 * len(roots)]
    np.testing.assert_allclose(result.rig.deltas[blink, tips], result.rig.deltas[blink, roots], atol=1e-12)


def test_a_fused_mouth_is_cut_open_along_the_lips(source):
    """MediaPipe's canonical face closes its mouth with triangles from lip rim to lip rim;
    cloned, jawOpen stretched them into a curtain. They are cut: one hole opens at the mouth,
    no vertex is left off the mesh, and the lips part without crossing."""
    from physrig.paths import face_model_dir
    from rig import boundary_loops
    from tracking import canonical_face

    V, F = canonical_face(face_model_dir())
    target = Rig(V * 0.01, np.zeros((0, len(V), 3)), [], F)
    result = clone_rig(source, target, _points(source), target.neutral[IDS])  # vertex i is landmark i
    rig = result.rig
    assert 5 <= len(result.curtain) <= 20
    assert len(rig.faces) == len(F) - len(result.curtain)
    assert np.unique(rig.faces).size == len(V)
    loops = boundary_loops(rig.faces)
    assert len(loops) == len(boundary_loops(F)) + 1
    mouth = min(loops, key=len)
    # The inner lips' midpoints (landmarks 13 and 14) are on the hole's rim and move apart.
    assert {13, 14} <= set(np.asarray(mouth).tolist())
    jaw = rig.deltas[source.names.index("jawOpen")]
    X = rig.neutral + jaw
    rim = np.asarray(mouth)
    lower = np.linalg.norm(jaw[rim], axis=1) > 0.5 * np.linalg.norm(jaw[rim], axis=1).max()
    upper = rim[~lower][np.argsort(X[rim[~lower], 0])]
    inside = (X[rim[lower], 0] > X[upper, 0].min()) & (X[rim[lower], 0] < X[upper, 0].max())
    gap = np.interp(X[rim[lower], 0][inside], X[upper, 0], X[upper, 1]) - X[rim[lower], 1][inside]
    assert gap.min() > 0.005
    # The embedding is carried onto the kept triangles.
    assert rig.embedding.triangle.max() < len(rig.faces)
    np.testing.assert_allclose(rig.embedding.points(rig.neutral, rig.faces)[13], rig.neutral[13], atol=0.003)
    # A mouth that is open already (the default head's, with its mouth bag) is not cut.
    assert len(clone_rig(source, source, _points(source), _points(source)).curtain) == 0


def test_the_clones_inner_lip_landmarks_part_with_its_lips(source):
    """On MediaPipe's canonical face, whose vertex i is landmark i, the clone's embedding puts
    each inner-lip landmark on its own lip: in jawOpen the upper and lower landmarks of each
    pair from the middle to the corners part by at least a quarter as much as the pair's own
    vertices do, the middle pair (13, 14) within 10%. (Carried onto the closed mouth, the
    lower lip's rim landmarks had landed on the upper lip and stayed with it.)"""
    from physrig.paths import face_model_dir
    from rig._lips import LOWER_INNER, UPPER_INNER
    from tracking import canonical_face

    V, F = canonical_face(face_model_dir())
    target = Rig(V * 0.01, np.zeros((0, len(V), 3)), [], F)
    rig = clone_rig(source, target, _points(source), target.neutral[IDS]).rig
    X = rig.neutral + rig.deltas[source.names.index("jawOpen")]
    P = rig.embedding.points(X, rig.faces)
    pairs = [(13, 14), (82, 87), (312, 317), (81, 178), (311, 402), (80, 88), (310, 318)]
    assert {u for u, _ in pairs} <= set(UPPER_INNER) and {lo for _, lo in pairs} <= set(LOWER_INNER)
    for upper, lower in pairs:
        true_gap = X[upper, 1] - X[lower, 1]
        assert true_gap > 0.01
        assert P[upper, 1] - P[lower, 1] >= 0.25 * true_gap, (upper, lower)
    np.testing.assert_allclose(P[13, 1] - P[14, 1], X[13, 1] - X[14, 1], rtol=0.1)


def _torn(rig, shape, names):
    """Skin triangles whose corners ``shape`` moves apart by more than half its largest motion."""
    F = rig.faces[rig.face_part == rig.part_names.index(rig.skin_part)]
    d = rig.deltas[names.index(shape)]
    m = d[F]
    spread = np.max([np.linalg.norm(m[:, i] - m[:, j], axis=1) for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
    return int((spread > 0.5 * np.linalg.norm(d, axis=1).max()).sum())


def test_each_lip_takes_its_own_motion_though_the_warp_is_off(source):
    """Closed lips touch: with the warp 1.5 mm off at the lips' midpoints, vertices of one lip
    fell on the other's source triangles and jawOpen tore the lips apart. With the lip line
    each lip's vertices land on the source's same lip."""
    from tests.characters import deformed_target, smooth_deformation

    target, _ = deformed_target(source)
    Q = smooth_deformation(_points(source))
    Q[[IDS.index(0), IDS.index(17)]] += [0.0, 0.0015, 0.0]
    off = clone_rig(source, target, _points(source), Q, CloneOptions(lip_line=False))
    on = clone_rig(source, target, _points(source), Q)
    assert _torn(off.rig, "jawOpen", source.names) > 20
    assert _torn(on.rig, "jawOpen", source.names) == 0
    assert _torn(source, "jawOpen", source.names) == 0


def test_a_blink_that_would_pass_through_is_scaled_to_close_the_lids_exactly():
    """An eye 40 mm wide with its lid pairs 10 mm apart: a blink that brings the outer
    upper lid 12 mm down and the inner 8 mm is scaled by 10/12 at the outer pairs (which
    then close exactly), left as it is at the inner ones, and linearly in between, by each
    vertex's place along the eye; a blink that passes nowhere, and any without the
    tracker's landmarks, is unchanged."""
    from rig import LandmarkEmbedding, arkit_names
    from rig._lids import close_lids

    n = 480
    V = np.zeros((n, 3))
    V[33], V[133] = (0.05, 0.005, 0.0), (0.01, 0.005, 0.0)  # the eye's outer and inner corners
    pairs = ((161, 163), (160, 144), (159, 145), (158, 153), (157, 154))
    xs = (0.045, 0.04, 0.03, 0.02, 0.015)
    for (upper, lower), x in zip(pairs, xs):
        V[upper], V[lower] = (x, 0.01, 0.0), (x, 0.0, 0.0)
    V[478] = (0.035, 0.01, 0.0)  # a lid vertex halfway between the 2nd and 3rd pairs
    V[479] = (0.035, 0.03, 0.0)  # and one above it, in the brow
    F = np.repeat(np.arange(n)[:, None], 3, axis=1)  # a point triangle per vertex
    landmarks = LandmarkEmbedding(np.arange(478), np.tile([1.0, 0.0, 0.0], (478, 1)), np.ones(478, bool))
    names = arkit_names()
    deltas = np.zeros((len(names), n, 3))
    right, left = names.index("eyeBlinkRight"), names.index("eyeBlinkLeft")
    for (upper, _), travel in zip(pairs, (0.012, 0.012, 0.008, 0.008, 0.008)):
        deltas[right, upper] = (0.0, -travel, 0.0)
    deltas[right, 478] = (0.0, -0.01, 0.0)
    deltas[right, 479] = (0.0, -0.002, 0.0)
    deltas[left, 159] = (0.0, -0.008, 0.0)  # stops short everywhere
    out = close_lids(deltas, names, V, F, landmarks)
    for upper, lower in pairs[:2]:
        np.testing.assert_allclose((V + out[right])[upper], V[lower], atol=1e-12)
    np.testing.assert_array_equal(out[right, [p[0] for p in pairs[2:]]], deltas[right, [p[0] for p in pairs[2:]]])
    halfway = 0.5 * (10 / 12 + 1)
    np.testing.assert_allclose(out[right, [478, 479]], halfway * deltas[right, [478, 479]])
    np.testing.assert_array_equal(out[left], deltas[left])
    np.testing.assert_array_equal(close_lids(deltas, names, V, F, None), deltas)
