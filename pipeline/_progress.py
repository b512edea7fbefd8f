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


class StageProgress:
    """One progress bar per stage of a pipeline, with fps and time left; call the object
    with a stage's name to advance that bar by one frame. Thread-safe (rich's lock)."""

    def __init__(self) -> None:
        self._progress = None
        self._tasks: dict[str, int] = {}

    def start(self, names: list[str], total: int | None) -> None:
        console = Console(file=sys.stderr)
        self._progress = Progress(TextColumn("[bold]{task.description:>9s}"), BarColumn(), MofNCompleteColumn(),
                                  _FpsColumn(), TimeRemainingColumn(), console=console, transient=False,
                                  disable=not console.is_terminal)
        self._tasks = {name: self._progress.add_task(name, total=total) for name in names}
        self._progress.start()

    def __call__(self, name: str) -> None:
        self._progress.advance(self._tasks[name])

    def stop(self) -> None:
        if self._progress is not None:
            self._progress.stop()
