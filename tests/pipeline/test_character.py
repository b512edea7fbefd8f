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


def test_a_clone_of_another_source_is_not_taken_from_the_cache(default_rig, tmp_path):
    """A rebuilt default head (other shapes) clones the character anew rather than reusing
    the clone of the old one: the same mask, the source's shapes at half size, half the
    motion."""
    from dataclasses import replace

    from pipeline import ensure_embedding
    from pipeline._cache import StageCache
    from pipeline._character import load_character

    embedded = ensure_embedding(default_rig)
    first = load_character("canonical-face", embedded, StageCache(tmp_path))
    halved = load_character("canonical-face", replace(embedded, deltas=0.5 * embedded.deltas), StageCache(tmp_path))
    jaw = embedded.names.index("jawOpen")
    ratio = np.abs(halved.deltas[jaw]).max() / np.abs(first.deltas[jaw]).max()
    assert 0.4 <= ratio <= 0.6, ratio
    assert len(list(tmp_path.glob("clone-*.npz"))) == 2


def test_a_damaged_cached_clone_is_made_again_not_trusted(default_rig, tmp_path):
    """A clone entry that still reads but whose arrays no longer make a rig (landmarks past
    its triangles, a NaN in a shape, a shape list cut short, an array gone) must be made
    again, the same clone as before, and said so in the cache's status; not fail the run
    with the rig's error, nor be used."""
    from pipeline import ensure_embedding
    from pipeline._cache import StageCache
    from pipeline._character import load_character

    embedded = ensure_embedding(default_rig)
    first = load_character("canonical-face", embedded, StageCache(tmp_path))
    [entry] = tmp_path.glob("clone-*.npz")
    pristine = dict(np.load(entry))

    def nan_in_a_shape(z):
        z["deltas"] = z["deltas"].copy()
        z["deltas"][3, 5, 1] = np.nan

    damages = {
        "triangles": lambda z: z.update(landmark_triangle=z["landmark_triangle"] + 10 ** 7),
        "nan shape": nan_in_a_shape,
        "names": lambda z: z.update(names=z["names"][:5]),
        "mask gone": lambda z: z.pop("landmark_mask"),
    }
    for what, damage in damages.items():
        z = dict(pristine)
        damage(z)
        with open(entry, "wb") as fh:
            np.savez(fh, **z)
        cache = StageCache(tmp_path)
        again = load_character("canonical-face", embedded, cache)
        assert cache.status["clone"] == "damaged, rebuilt", what
        np.testing.assert_allclose(again.deltas, first.deltas, err_msg=what)
        np.testing.assert_array_equal(again.embedding.triangle, first.embedding.triangle, err_msg=what)
