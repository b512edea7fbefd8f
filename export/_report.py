"""The run's report: a JSON document of what a command did and how fast."""

from __future__ import annotations

import json
from pathlib import Path

from physrig.io import atomic_output


def write_report(path: str | Path, report: dict) -> None:
    """Write ``report`` (JSON-serializable) indented, atomically."""
    text = json.dumps(report, indent=2)
    with atomic_output(path, "report") as tmp:
        tmp.write_text(text)
