"""The character ``physrig animate`` drives: the default head, MediaPipe's canonical face,
a rig with the 52 shapes, or any mesh (cloned from the head, the clone cached)."""

from __future__ import annotations

import hashlib
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from physrig import InputNotFoundError, MeshFormatError, PhysrigError, __version__
from pipeline._cache import StageCache, cache_key, hash_file

#: The characters named rather than given as a file.
CHARACTERS = ("default", "canonical-face")


def _whole(entry: dict, n_vertices: int) -> bool:
    """Whether a cached clone's triangles fit the mesh (an entry damaged but readable is rebuilt)."""
    faces, part = entry.get("faces"), entry.get("face_part")
    return (faces is not None and part is not None and faces.ndim == 2 and faces.shape[1:] == (3,)
            and len(faces) == len(part) > 0 and 0 <= faces.min() and faces.max() < n_vertices)


def _rig_digest(rig) -> str:
    """SHA-256 of what a clone takes from its source: the neutral, the shapes, the triangles
    and their parts, and the landmark embedding's surface points."""
    h = hashlib.sha256()
    parts = [rig.neutral, rig.deltas, rig.faces, rig.face_part]
    if rig.embedding is not None:
        parts += [rig.embedding.triangle, rig.embedding.bary, rig.embedding.mask]
    for a in parts:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def load_character(spec: str | None, source, cache: StageCache, options=None):
    """The rig for ``spec`` (None or ``"default"``: ``source`` itself).

    Parameters
    ----------
    spec : str or None
        A name of :data:`CHARACTERS`, or a mesh or rig file.
    source : rig.Rig
        The default head, with its landmark embedding: what a mesh is cloned from.
    cache : StageCache
        Where clones are kept (by the file's content and the clone options).
    options : rig.CloneOptions or None

    Returns
    -------
    rig.Rig
        With ``source``'s shapes, in ``source``'s order.
    """
    from pipeline._clone import auto_correspondences, check_target, load_target
    from rig import CloneOptions, LandmarkEmbedding, Rig, clone_rig

    if spec is None or spec == "default":
        return source
    if spec == "canonical-face":
        from physrig.paths import face_model_dir
        from tracking import canonical_face

        V, F = canonical_face(face_model_dir())
        target, digest = Rig(V * 0.01, np.zeros((0, len(V), 3)), [], F), "canonical-face"
    else:
        path = Path(spec)
        if not path.exists():
            raise InputNotFoundError(f"character not found: {path} (give a mesh or rig file, or one of: "
                                     f"{', '.join(CHARACTERS)})")
        target = load_target(path)
        try:
            check_target(target, path)
        except MeshFormatError as exc:
            # animate has no --scale/--up/--forward of its own: clone's flags make the rig.
            raise MeshFormatError(f"{exc}; animate takes the character as it is: make it a rig with those flags "
                                  f"first (physrig clone --target {path} ... -o character.glb), then pass "
                                  "--character character.glb") from None
        if set(source.names) <= set(target.names):  # a rig already: its shapes in the head's order
            order = [target.names.index(n) for n in source.names]
            return replace(target, deltas=target.deltas[order], names=list(source.names))
        digest = hash_file(path)
    options = options or CloneOptions()
    # The entry holds the clone's landmark embedding too (what paints its lips and brows), so
    # a cached clone is the clone itself.
    # Its triangles too: a fused mouth comes back cut open.
    # And the source it was cloned from: a rebuilt default head (a new rig recipe, or its
    # embedding's) makes every clone anew.
    key = cache_key("clone", __version__, digest, _rig_digest(source), asdict(options), "with its embedding",
                    "parts by role", "and its triangles", "lids that meet", "folds down to the source's",
                    "inner lips on their lips", "irises on the eyes")
    hit = cache.load("clone", key)
    if hit is not None:
        try:  # the rig's own checks: an entry damaged but readable is made again, not trusted
            if _whole(hit, target.n_vertices):
                return replace(target, deltas=hit["deltas"], names=[str(n) for n in hit["names"]], faces=hit["faces"],
                               face_part=hit["face_part"], embedding=LandmarkEmbedding.from_arrays(hit))
        except (PhysrigError, KeyError, TypeError, ValueError):
            pass
        cache.status["clone"] = "damaged, rebuilt"
    src, tgt, _, landmarks = auto_correspondences(source, target)
    rig = clone_rig(source, target, src, tgt, options, landmarks).rig
    cache.save("clone", key, deltas=rig.deltas, names=np.asarray(rig.names), faces=rig.faces, face_part=rig.face_part,
               **(rig.embedding.arrays() if rig.embedding is not None else {}))
    return rig
