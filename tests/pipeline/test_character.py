"""animate's character (pipeline._character): a clone from the stage cache is the clone."""

import numpy as np

from rig import face_paint


def test_a_cached_clone_keeps_its_embedding_and_paint(default_rig, tmp_path):
    """animate's character from the stage cache is the clone itself: the same landmark
    embedding, so the same lips and brows as when it was first cloned (the canonical face,
    whose vertices are MediaPipe's landmarks, gets them painted)."""
    from pipeline import ensure_embedding
    from pipeline._cache import StageCache
    from pipeline._character import load_character

    embedded = ensure_embedding(default_rig)

    first = load_character("canonical-face", embedded, StageCache(tmp_path))
    again = load_character("canonical-face", embedded, StageCache(tmp_path))
    assert StageCache(tmp_path).load("clone", next(p.stem[len("clone-"):] for p in tmp_path.glob("clone-*.npz")))
    assert again.embedding is not None
    np.testing.assert_array_equal(again.embedding.triangle, first.embedding.triangle)
    np.testing.assert_array_equal(again.deltas, first.deltas)
    paint = face_paint(again)
    np.testing.assert_allclose(paint, face_paint(first))
    assert (paint.min(axis=1) < 0.9).sum() >= 20  # lips and brows on the mask's own vertices
