"""physrig's fingerprint of its own code, which keys finished outputs."""

from pipeline._batch import TakeSpec


def test_the_code_fingerprint_follows_the_code_not_its_compiled_caches(tmp_path):
    from physrig.paths import code_fingerprint

    read = code_fingerprint.__wrapped__  # the cached function reads once per process
    pkg = tmp_path / "pkg"
    (pkg / "data").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "data" / "table.json").write_text("{}")
    first = read((pkg,))
    assert read((pkg,)) == first
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0compiled")
    assert read((pkg,)) == first  # a compiled cache is not code
    (pkg / "a.py").write_text("x = 2\n")
    second = read((pkg,))
    assert second != first
    (pkg / "data" / "table.json").rename(pkg / "data" / "other.json")
    assert read((pkg,)) != second  # a renamed data file counts too
    assert len(code_fingerprint()) == 64 and code_fingerprint() == code_fingerprint()


def test_a_finished_batch_take_is_not_reused_by_other_code(tmp_path, monkeypatch):
    """A batch skips a take whose outputs were made from the same inputs, options and code;
    after a change to physrig's code (no version bump) the take is made again."""
    import physrig.paths

    video = tmp_path / "a.mp4"
    video.write_bytes(b"not decoded here")
    take = TakeSpec("a", video, {"beta": 2.0})
    key = take.key()
    assert TakeSpec("a", video, {"beta": 2.0}).key() == key
    monkeypatch.setattr(physrig.paths, "code_fingerprint", lambda: "0" * 64)
    assert take.key() != key
