"""Progress display for long work (rich), with frames per second."""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.text import Text


class _FpsColumn(ProgressColumn):
    def render(self, task) -> Text:
        speed = task.finished_speed or task.speed
        return Text(f"{speed:5.1f} fps" if speed else "  ... fps")


@contextlib.contextmanager
def progress_bar(label: str, total: int | None) -> Iterator[Callable[[], None]]:
    """A progress bar on stderr; yields a function that advances it by one frame (``total`` None: unknown)."""
    console = Console(file=sys.stderr)
    # Only on a terminal: in logs and pipes a progress bar is noise before the real message.
    with Progress(TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(), _FpsColumn(),
                  TimeRemainingColumn(), console=console, transient=False,
                  disable=not console.is_terminal) as progress:
        task = progress.add_task(label, total=total)
        yield lambda: progress.advance(task)
