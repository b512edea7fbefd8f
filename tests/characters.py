"""Second characters for the cloning tests, made from real meshes.

``remesh`` gives a surface another topology with every vertex still on the original
surface (so the exact answer at each new vertex is known): a √3-subdivision (Kobbelt
2000: a vertex at each triangle's centroid, every interior edge flipped), after which each
original vertex slides to a point inside one of its triangles, so no vertex of the new
mesh is a vertex of the old.
"""

from __future__ import annotations

import numpy as np


def remesh(V: np.ndarray, F: np.ndarray, slide: float = 0.15):
    """Another triangulation of the surface ``(V, F)``.

    Returns
    -------
    V2 : ndarray, float64, (n + m, 3)
    F2 : ndarray, int64, (m2, 3)
    triangle : ndarray, int64, (n + m,)
        The original triangle each new vertex lies in.
    bary : ndarray, float64, (n + m, 3)
        Its barycentric coordinates there.
    face_of : ndarray, int64, (m2,)
        The original triangle each new triangle came from (for parts).
    """
    n, m = len(V), len(F)
    centre = n + np.arange(m)
    # Directed edges (a, b) of triangle t; the twin (b, a) belongs to the neighbour.
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    t = np.repeat(np.arange(m), 3)
    key = a * n + b
    twin_key = b * n + a
    order = np.argsort(key)
    pos = np.searchsorted(key[order], twin_key)
    pos = np.minimum(pos, len(key) - 1)
    has_twin = key[order][pos] == twin_key
    twin_t = np.where(has_twin, t[order][pos], -1)
    faces, face_of = [], []
    # Boundary edges keep the triangle (a, b, centre).
    bnd = twin_t < 0
    faces.append(np.stack([a[bnd], b[bnd], centre[t[bnd]]], axis=1))
    face_of.append(t[bnd])
    # Each interior edge once (a < b): flipped to the two centres, triangles (a, m2, m1), (m2, b, m1).
    inner = ~bnd & (a < b)
    m1, m2 = centre[t[inner]], centre[twin_t[inner]]
    faces.append(np.stack([a[inner], m2, m1], axis=1))
    face_of.append(t[inner])
    faces.append(np.stack([m2, b[inner], m1], axis=1))
    face_of.append(twin_t[inner])
    F2 = np.concatenate(faces)
    face_of = np.concatenate(face_of)
    tri = np.concatenate([np.zeros(n, dtype=np.int64), np.arange(m)])
    bary = np.concatenate([np.zeros((n, 3)), np.full((m, 3), 1.0 / 3.0)])
    # Slide each original vertex into the first triangle that holds it.
    first = np.full(n, -1, dtype=np.int64)
    for c in (2, 1, 0):
        first[F[:, c]] = np.arange(m)
    corner = np.argmax(F[first] == np.arange(n)[:, None], axis=1)
    tri[:n] = first
    bary[:n] = slide / 2
    bary[np.arange(n), corner] = 1 - slide
    V2 = np.einsum("ij,ijk->ik", bary, V[F[tri]])
    return V2, F2, tri, bary, face_of


def smooth_deformation(X: np.ndarray) -> np.ndarray:
    """A known smooth, non-affine reshaping of a head in metres (+Y up, facing +Z): a
    rotation, non-uniform scale and shear, a wider jaw, a fuller nose and a gentle twist."""
    X = np.asarray(X, dtype=np.float64)
    th = np.radians(15.0)
    R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    A = R @ np.array([[1.12, 0.06, 0.0], [0.0, 0.93, 0.05], [0.04, 0.0, 1.06]])
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    low = 0.5 * (1 + np.tanh((-y - 0.03) / 0.03))  # smooth: 0 above the mouth, 1 at the chin
    nose = np.exp(-(x ** 2 + (y + 0.01) ** 2) / (2 * 0.02 ** 2)) * 0.5 * (1 + np.tanh((z - 0.06) / 0.01))
    Y = np.stack([x * (1 + 0.1 * low) + 0.01 * np.sin(8 * y), y, z + 0.006 * nose], axis=1)
    return Y @ A.T + np.array([0.01, -0.02, 0.03])


def deformed_target(source, deform=smooth_deformation):
    """The source remeshed (√3, every vertex off the source's) and carried by ``deform``:
    a target whose right answer is known. Returns the target rig (no shapes, the source's
    parts) and the true deltas (K, n, 3): ``deform(x + δ) − deform(x)`` at each new vertex."""
    from rig import Rig

    V2, F2, tri, bary, face_of = remesh(source.neutral, source.faces)
    moved = np.einsum("ij,kijl->kil", bary, (source.neutral + source.deltas)[:, source.faces[tri]])
    base = deform(V2)
    truth = np.stack([deform(m) - base for m in moved])
    return Rig(base, np.zeros((0, len(V2), 3)), [], F2, source.face_part[face_of], source.part_names), truth


def extend_neck(V: np.ndarray, F: np.ndarray, face_part: np.ndarray, length: float = 0.06, rings: int = 8):
    """The surface with its lowest open boundary (a head's neck cut) extruded straight down
    by ``length`` metres in ``rings`` rings of quads (two triangles each, in part 0): a
    longer neck than the source reaches. Returns ``V, F, face_part``."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = {tuple(x) for x in e.tolist()}
    boundary = [(a, b) for a, b in e.tolist() if (b, a) not in key]  # directed as the faces run
    nxt = dict(boundary)
    loops, seen = [], set()
    for a, _ in boundary:
        if a in seen:
            continue
        loop = [a]
        seen.add(a)
        while nxt[loop[-1]] not in seen:
            loop.append(nxt[loop[-1]])
            seen.add(loop[-1])
        loops.append(np.array(loop))
    loop = min(loops, key=lambda ids: V[ids, 1].mean())
    n, m = len(V), len(loop)
    new_V, new_F = [V], [F]
    prev = loop
    for r in range(1, rings + 1):
        ring = n + (r - 1) * m + np.arange(m)
        new_V.append(V[loop] - [0.0, length * r / rings, 0.0])
        a, b = prev, np.roll(prev, -1)  # boundary edge a -> b; the new ring sits below it
        c, d = ring, np.roll(ring, -1)
        new_F.append(np.stack([b, a, c], axis=1))
        new_F.append(np.stack([b, c, d], axis=1))
        prev = ring
    F2 = np.concatenate(new_F)
    return np.concatenate(new_V), F2, np.concatenate([face_part, np.zeros(len(F2) - len(F), dtype=face_part.dtype)])


#: Upper-lid landmarks of FaceMesh between the corners, outer to inner, per eye (the character's left first).
UPPER_LIDS = ((466, 388, 387, 386, 385, 384, 398), (246, 161, 160, 159, 158, 157, 173))


def multipart_head(source, deform=smooth_deformation):
    """A production-style character from the default head: the skin remeshed and reshaped by
    ``deform``, separate spherical eyeballs (rigidly placed where ``deform`` takes the
    source's eye centres), teeth in two pieces and the tongue reshaped alike, and lash strips
    along both upper lids; parts named as artists name them.

    Returns ``(V, F, face_part, names)``: names ``Head, Eyeball_L, Eyeball_R, Teeth, Tongue,
    Eyelashes``.
    """
    from scipy.spatial import cKDTree

    from rig import vertex_normals

    skin = source.part_names.index("skin")
    keep = source.face_part == skin
    V2, F2, _, _, _ = remesh(source.neutral, source.faces[keep])
    used = np.unique(F2)
    remap = np.full(len(V2), -1)
    remap[used] = np.arange(len(used))
    Vs, Fs, parts = [deform(V2[used])], [remap[F2]], [np.zeros(len(F2), dtype=np.int64)]
    # The deformation's rotation at the eyes, for rigid eyeballs.
    c = source.neutral[source.vertices_of_part("eye_left")].mean(axis=0)
    J = np.stack([(deform(c[None] + 1e-4 * e) - deform(c[None] - 1e-4 * e))[0] / 2e-4 for e in np.eye(3)], axis=1)
    U, _, Wt = np.linalg.svd(J)
    Q = U @ Wt
    offset = sum(len(v) for v in Vs)
    for k, part in enumerate(("eye_left", "eye_right", "teeth", "tongue"), start=1):
        v = source.vertices_of_part(part)
        local = np.full(source.n_vertices, -1)
        local[v] = np.arange(len(v))
        P = source.neutral[v]
        if part.startswith("eye"):
            centre = P.mean(axis=0)
            P = (P - centre) @ Q.T + deform(centre[None])[0]
        else:
            P = deform(P)
        faces = source.faces[source.face_part == source.part_names.index(part)]
        Vs.append(P)
        Fs.append(local[faces] + offset)
        parts.append(np.full(len(faces), k))
        offset += len(v)
    marks = deform(source.embedding.points(source.neutral, source.faces))
    skin_normals, _ = vertex_normals(Vs[0], Fs[0])
    for lid in UPPER_LIDS:
        root = marks[list(lid)] + Q @ [0.0, 0.0005, 0.0005]
        # Out along the lid's normal and up: a lash stands off the skin.
        normal = skin_normals[cKDTree(Vs[0]).query(root)[1]]
        tip = root + 0.005 * normal + Q @ [0.0, 0.002, 0.0]
        n = len(root)
        Vs.append(np.concatenate([root, tip]))
        i = offset + np.arange(n - 1)
        strip = np.concatenate([np.stack([i, i + 1, i + n + 1], 1), np.stack([i, i + n + 1, i + n], 1)])
        a, b, c = (Vs[-1][strip[0, j] - offset] for j in range(3))
        if (Q.T @ np.cross(b - a, c - a))[2] < 0:  # face forward whichever way the lid runs
            strip = strip[:, ::-1]
        Fs.append(strip)
        parts.append(np.full(2 * (n - 1), 5))
        offset += 2 * n
    names = ["Head", "Eyeball_L", "Eyeball_R", "Teeth", "Tongue", "Eyelashes"]
    return np.concatenate(Vs), np.concatenate(Fs), np.concatenate(parts), names


def quads(F: np.ndarray) -> list[list[int]]:
    """The triangles ``F`` as polygons, pairs that share an edge merged into quads (greedily,
    each triangle once), as a quad-dominant export has them. Each quad starts at an end of
    the shared edge, so a reader's fan cuts it back along that edge: the remeshed surface's
    quads are far from planar, and the other diagonal would fold them."""
    edge_of = {}
    for t, (a, b, c) in enumerate(F.tolist()):
        for u, v, w in ((a, b, c), (b, c, a), (c, a, b)):
            edge_of[(u, v)] = (t, w)
    used = np.zeros(len(F), dtype=bool)
    out = []
    for t, (a, b, c) in enumerate(F.tolist()):
        if used[t]:
            continue
        used[t] = True
        for u, v, w in ((a, b, c), (b, c, a), (c, a, b)):
            twin = edge_of.get((v, u))
            if twin is not None and not used[twin[0]]:
                used[twin[0]] = True
                out.append([u, twin[1], v, w])  # u -> the twin's far corner -> v -> w
                break
        else:
            out.append([a, b, c])
    return out


def write_obj(path, V, F, face_part, names, scale=1.0, as_quads=False) -> None:
    """An OBJ with an object (``o``) and a material (``usemtl``) per part, as DCC tools export;
    ``as_quads``: the triangles merged into quads where pairs share an edge."""
    lines = [f"v {x * scale:.6f} {y * scale:.6f} {z * scale:.6f}" for x, y, z in V]
    for k, name in enumerate(names):
        lines += [f"o {name}", f"usemtl {name}_mat"]
        polygons = quads(F[face_part == k]) if as_quads else F[face_part == k].tolist()
        lines += ["f " + " ".join(str(i + 1) for i in poly) for poly in polygons]
    path.write_text("\n".join(lines) + "\n")
