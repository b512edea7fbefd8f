"""What a process reports of its own use (animate's report, the memory tests)."""

import subprocess
import sys

import numpy as np

from physrig.usage import peak_rss_mb, usage
from tests.conftest import REPO


def test_a_process_reports_its_own_peak_memory_not_its_parents():
    # animate's render process is started by the main one. A child of a process holding
    # 400 MB must report its own few tens of MB (getrusage's ru_maxrss would say 400: it
    # carries the parent's size across exec), while the parent's peak includes what it holds.
    held = np.ones(50_000_000)  # 400 MB, touched
    code = "from physrig.usage import peak_rss_mb; print(peak_rss_mb())"
    child = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                 cwd=str(REPO)).stdout)
    assert child < 100
    assert peak_rss_mb() >= 400
    assert usage()["cpu_s"] > 0
    del held
