"""The loaders against 2,000 mutated files of each format (tests/fuzzing.py): every load
succeeds or raises a PhysrigError (no other exception: no traceback at the command line),
none takes over 5 s, and the memory peak grows by under 1 GB."""

import pytest

from tests.fuzzing import FORMATS, _real_inputs, fuzz, seeds


@pytest.fixture(scope="module")
def seed_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    track, perf = _real_inputs(root)
    return seeds(root, track, perf), root


@pytest.mark.slow
@pytest.mark.parametrize("kind", FORMATS)
def test_loaders_survive_mutated_files(kind, seed_files):
    files, root = seed_files
    stats = fuzz(kind, files[kind], count=2000, seed=20261216, workdir=root / kind)
    assert stats["loads"] == 2000
    assert stats["failures"] == 0, stats["examples"]
    assert stats["hangs"] == 0
    assert stats["slowest_s"] <= 5.0
    assert stats["peak_growth_mb"] <= 1024
    assert stats["refused"] >= 200  # the mutations do reach the checks (most files are damaged)
