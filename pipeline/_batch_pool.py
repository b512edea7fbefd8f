"""``physrig batch``'s run (:func:`run_batch`) and where its takes run: a local pool of
processes (one take each, in a process group of its own with its render process), or Ray
tasks on a cluster; and the progress over takes."""

from __future__ import annotations

import os
import queue as queue_module
import shutil
import signal
import sys
import time
from pathlib import Path

from physrig import UsageError
from pipeline._batch import PARTIAL, BatchConfig, collect_takes, finished_row, run_take, summary_row

#: Seconds a stopped take's process has to clean up before it is killed.
STOP_GRACE = 10.0
#: CPUs a take asks of Ray: its stages fill two.
TAKE_CPUS = 2


class BatchProgress:
    """A bar over the takes and one over each running take's frames (rich, on stderr; off
    when stderr is not a terminal)."""

    def __init__(self, total: int) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        console = Console(file=sys.stderr)
        self._progress = Progress(TextColumn("[bold]{task.description:>24s}"), BarColumn(), MofNCompleteColumn(),
                                  TimeRemainingColumn(), console=console, disable=not console.is_terminal)
        self._takes = self._progress.add_task("takes", total=total)
        self._running: dict[str, int] = {}
        self._progress.start()

    def frames(self, take: str, total: int | None) -> None:
        self._running[take] = self._progress.add_task(take[:24], total=total)

    def frame(self, take: str) -> None:
        if take in self._running:
            self._progress.advance(self._running[take])

    def done(self, take: str) -> None:
        task = self._running.pop(take, None)
        if task is not None:
            self._progress.remove_task(task)
        self._progress.advance(self._takes)

    def stop(self) -> None:
        self._progress.stop()


class _QueueProgress:
    """``physrig animate``'s progress hooks, sent to the batch: the frames its encoder wrote."""

    def __init__(self, queue, take: str) -> None:
        self.queue, self.take = queue, take

    def start(self, names, total) -> None:
        self.queue.put(("frames", self.take, total))

    def __call__(self, name: str) -> None:
        if name == "encode":
            self.queue.put(("frame", self.take, None))

    def stop(self) -> None:
        pass


def _worker(take, outdir: str, queue) -> None:
    """A local take's process: its own process group, so that the batch can stop it and its
    render process together (and a terminal's Ctrl-C reaches the batch alone)."""
    os.setpgrp()
    try:
        row = run_take(take, Path(outdir), _QueueProgress(queue, take.name))
    except KeyboardInterrupt:
        return
    queue.put(("row", take.name, row))


def _stop(processes) -> None:
    """Stop the takes' process groups: interrupted first (they clean up), killed after
    :data:`STOP_GRACE` seconds."""
    for p in processes:
        try:
            os.killpg(p.pid, signal.SIGINT)
        except (ProcessLookupError, PermissionError):
            pass
    deadline = time.monotonic() + STOP_GRACE
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        p.join()


def run_local(takes, outdir: Path, config, progress=None):
    """The takes on :attr:`BatchConfig.pool_size` processes; yields each one's summary row as
    it ends (a process that dies gives a failed row)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no fork of a process holding threads and GL state
    messages = ctx.Queue()
    pending, running, rows = list(takes), {}, {}
    try:
        while pending or running:
            while pending and len(running) < config.pool_size:
                take = pending.pop(0)
                process = ctx.Process(target=_worker, args=(take, str(outdir), messages), name=f"physrig take {take.name}")
                process.start()
                running[take.name] = (process, take)
            try:
                kind, name, payload = messages.get(timeout=0.2)
            except queue_module.Empty:
                kind = None
            if kind == "row":
                rows[name] = payload
            elif kind == "frames" and progress is not None:
                progress.frames(name, payload)
            elif kind == "frame" and progress is not None:
                progress.frame(name)
            for name, (process, take) in list(running.items()):
                if process.is_alive() and name not in rows:
                    continue
                process.join()
                while name not in rows:  # its last messages may still be in the queue
                    try:
                        kind, other, payload = messages.get(timeout=0.5)
                    except queue_module.Empty:
                        break
                    if kind == "row":
                        rows[other] = payload
                row = rows.pop(name, None) or summary_row(
                    take, None, "failed", f"the take's process died (exit code {process.exitcode})")
                del running[name]
                if progress is not None:
                    progress.done(name)
                yield row
    finally:
        if running:
            _stop([process for process, _ in running.values()])


def _ray_take(take, outdir: str) -> dict:
    """A take as a Ray task (on any node: the inputs and ``outdir`` are paths on shared storage)."""
    return run_take(take, Path(outdir))


def run_ray(takes, outdir: Path, config, progress=None):
    """The takes as Ray tasks (:data:`TAKE_CPUS` CPUs each; a task whose worker dies is run
    again, up to three times); yields each one's summary row as it ends."""
    try:
        import ray
    except ImportError:
        raise UsageError("--ray needs Ray: pip install 'physrig[ray]' (on this machine and every worker)") from None
    import logging

    started = not ray.is_initialized()  # a Ray the caller started is the caller's to shut down
    if started:
        quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
        if config.ray == "local":
            ray.init(include_dashboard=False, **quiet)
        else:
            try:
                ray.init(address=config.ray, **quiet)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise UsageError(f"cannot reach the Ray cluster at {config.ray}: {exc}") from None
    task = ray.remote(num_cpus=TAKE_CPUS, max_retries=3)(_ray_take)
    refs = {task.remote(take, str(outdir)): take for take in takes}
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            take = refs.pop(ready[0])
            try:
                row = ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                row = summary_row(take, None, "failed", f"Ray: {str(exc).splitlines()[0]}")
            if progress is not None:
                progress.done(take.name)
            yield row
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def run_batch(config: BatchConfig, progress=None) -> list[dict]:
    """Run ``physrig batch``; returns the summary rows (also written as ``summary.csv``,
    ``summary.json`` and ``index.html`` in the output folder).

    ``progress``: a :class:`BatchProgress` (or None).
    """
    from pipeline._batch_report import write_summary

    takes = collect_takes(config.inputs, config.options)
    if not takes:
        raise UsageError("the inputs hold no takes")
    outdir = Path(config.output).resolve()
    written = [outdir / t.name for t in takes] + [outdir / PARTIAL]  # replaced whole, with what is in them
    files = [outdir / name for name in ("summary.csv", "summary.json", "index.html")]
    for take in takes:
        for path in (take.video, take.physics_file, take.options.get("character"), take.options.get("beta")):
            if isinstance(path, (str, Path)) and os.path.exists(path):
                real = Path(os.path.realpath(path))
                if real in files or any(real == d or d in real.parents for d in written):
                    raise UsageError(f"the input {path} lies where the batch writes ({outdir}); move it out of the "
                                     "output folder or choose another -o")
    outdir.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(outdir / PARTIAL, ignore_errors=True)  # left by an interrupted batch: never trusted
    rows: dict[str, dict] = {}
    todo = []
    for take in takes:
        try:
            row = finished_row(take, outdir, take.key())
        except OSError as exc:  # the video vanished or cannot be read: the take fails, the rest go on
            row = summary_row(take, None, "failed", f"cannot read {take.video}: {exc.strerror or exc}")
        if row is None:
            todo.append(take)
        else:
            rows[take.name] = row
    try:
        runner = run_local if config.ray is None else run_ray
        for row in runner(todo, outdir, config, progress):
            rows[row["take"]] = row
    finally:  # the summary says what there is, an interrupted batch's too
        ordered = [rows.get(t.name) or summary_row(t, None, "not run") for t in takes]
        write_summary(outdir, ordered)
        shutil.rmtree(outdir / PARTIAL, ignore_errors=True)
    return ordered
