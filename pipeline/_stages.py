"""Concurrent stages joined by bounded queues: the slowest stage, not the sum, sets the speed.

Each stage is a thread (or shares the thread of the stage before it) that takes items
from its input queue, transforms them (one item may yield none, one or several: a stage
may hold items back), and puts the results on its output queue; ``None`` marks the end.
A stage's failure stops them all and is reported with the stage's name; so is Ctrl-C.
Each stage records its busy time (not the time it waits on its queues, except that a
first stage's source counts its own waits), so the overlap can be measured.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from physrig import PhysrigError

_END = None


@dataclass
class StageStats:
    """Busy seconds of a stage (a sum: memory stays flat however long the video), the
    items it produced, and when it produced its first and its last
    (``time.perf_counter()``, which on Linux is one clock for every process)."""

    name: str
    busy: float = 0.0
    items: int = 0
    first: float | None = None
    last: float | None = None

    def produced(self) -> None:
        self.last = time.perf_counter()
        if self.first is None:
            self.first = self.last
        self.items += 1


class StageError(Exception):
    """A stage failed: ``stage`` names it, ``error`` is what it raised."""

    def __init__(self, stage: str, error: BaseException):
        super().__init__(f"{stage}: {error}")
        self.stage = stage
        self.error = error


class Background:
    """``make()`` run in a thread of its own from now (a resource a stage will want, made
    while other work goes on): :meth:`result` waits for it and returns what it made, or
    raises what it raised."""

    def __init__(self, make: Callable[[], object], name: str):
        self._made, self._failed = None, None
        self._thread = threading.Thread(target=self._run, args=(make,), name=name, daemon=True)
        self._thread.start()

    def _run(self, make) -> None:
        try:
            self._made = make()
        except BaseException as exc:  # noqa: BLE001 - raised again by result(), in the thread that wants it
            self._failed = exc

    def result(self):
        self._thread.join()
        if self._failed is not None:
            raise self._failed
        return self._made

    def wait(self) -> None:
        """Wait for ``make()`` to end, whatever it made (a run that ends leaves no thread behind)."""
        self._thread.join()

    @property
    def error(self) -> BaseException | None:
        """What ``make()`` raised (None while it runs, or when it raised nothing)."""
        return self._failed


@dataclass
class Stage:
    """One stage.

    Attributes
    ----------
    name : str
    work : callable
        ``work(item) -> iterable of items``; for the first stage, ``work(None)`` is called
        once and yields every item (the source).
    flush : callable or None
        ``flush() -> iterable of items`` at the end of the input (what was held back).
    close : callable or None
        ``close(ok)`` at the very end, in the stage's thread, whatever happened (``ok``:
        the whole pipeline succeeded so far from this stage's view).
    setup : callable or None
        Called first, in the stage's thread (for resources bound to a thread, like an
        OpenGL context).
    """

    name: str
    work: Callable[[object], Iterable[object]]
    flush: Callable[[], Iterable[object]] | None = None
    close: Callable[[bool], None] | None = None
    setup: Callable[[], None] | None = None

    @classmethod
    def of(cls, name: str, obj) -> "Stage":
        """The stage of an object's ``work`` and, where it has them, its ``flush``, ``close``
        and ``setup`` methods."""
        return cls(name, obj.work, getattr(obj, "flush", None), getattr(obj, "close", None), getattr(obj, "setup", None))


class Pipeline:
    """Runs stages in threads joined by queues of ``depth`` items; ``depths`` gives the queue
    into a named stage another size (a stage that holds items back for a while, like the
    solve's warm-up, needs a deeper one so that the stages before it keep working)."""

    def __init__(self, stages: list[Stage], depth: int = 6, on_item: Callable[[str], None] | None = None,
                 depths: dict[str, int] | None = None, together: tuple[str, ...] = ()):
        self.stages = stages
        self.stats = {s.name: StageStats(s.name) for s in stages}
        depths = depths or {}
        # Threads: each runs a run of consecutive stages; a stage named in ``together`` joins
        # the thread of the stage before it (two GIL-bound stages gain nothing from two threads
        # but the switching between them).
        self._segments: list[list[int]] = []
        for k, stage in enumerate(stages):
            if k and stage.name in together:
                self._segments[-1].append(k)
            else:
                self._segments.append([k])
        self._queues = [queue.Queue(maxsize=depths.get(stages[seg[0]].name, depth)) for seg in self._segments[1:]]
        self._stop = threading.Event()
        #: Set when the pipeline stops early (a failure, Ctrl-C): work that waits on
        #: something outside the pipeline should give up when it is.
        self.stopping = self._stop
        self._errors: list[StageError] = []
        self._on_item = on_item
        self.wall = 0.0

    def _put(self, q: queue.Queue, item) -> bool:
        while not self._stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _get(self, q: queue.Queue):
        while not self._stop.is_set():
            try:
                return True, q.get(timeout=0.1)
            except queue.Empty:
                continue
        return False, None

    def _run(self, j: int) -> None:
        """The thread of segment ``j``: its stages, an item passed from one to the next in turn."""
        segment = self._segments[j]
        inbox = self._queues[j - 1] if j > 0 else None
        out = self._queues[j] if j < len(self._queues) else None
        ok = False

        def emit(k: int, items) -> bool:
            """Run what stage ``k`` yields through the rest of the segment, then out."""
            stats = self.stats[self.stages[k].name]
            t0 = time.perf_counter()
            produced = iter(items)
            while True:
                try:
                    item = next(produced)
                except StopIteration:
                    break
                except StageError:
                    raise
                except BaseException as exc:  # named by the stage whose code raised it
                    raise StageError(self.stages[k].name, exc) from None
                finally:
                    stats.busy += time.perf_counter() - t0
                if k < segment[-1]:
                    if not emit(k + 1, self.stages[k + 1].work(item)):
                        return False
                elif out is not None and not self._put(out, item):
                    return False
                stats.produced()
                if self._on_item is not None:
                    self._on_item(self.stages[k].name)
                t0 = time.perf_counter()
            return True

        current = self.stages[segment[0]].name  # the stage being set up (emit names the others)
        try:
            for k in segment:
                current = self.stages[k].name
                if self.stages[k].setup is not None:
                    self.stages[k].setup()
            first = segment[0]
            if inbox is None:
                if not emit(first, self.stages[first].work(None)):
                    return
            else:
                while True:
                    got, item = self._get(inbox)
                    if not got:
                        return
                    if item is _END:
                        break
                    if not emit(first, self.stages[first].work(item)):
                        return
            for k in segment:
                if self.stages[k].flush is not None and not emit(k, self.stages[k].flush()):
                    return
            if out is not None:
                self._put(out, _END)
            ok = True
        except BaseException as exc:  # noqa: BLE001 - reported with the stage's name, re-raised by run()
            # A StageError already names its stage (the render process reports its own).
            self._errors.append(exc if isinstance(exc, StageError) else StageError(current, exc))
            self._stop.set()
        finally:
            for k in segment:
                stage = self.stages[k]
                if stage.close is not None:
                    try:
                        stage.close(ok and not self._stop.is_set())
                    except BaseException as exc:  # noqa: BLE001
                        self._errors.append(exc if isinstance(exc, StageError) else StageError(stage.name, exc))
                        self._stop.set()

    def run_sequential(self) -> None:
        """Run every stage in this thread, one item at a time through all of them: the
        baseline whose time is the sum of the stages (benchmarks/animate.py)."""
        t0 = time.perf_counter()
        ok = False

        def timed(k, items):
            stats = self.stats[self.stages[k].name]
            produced = iter(items)
            while True:
                t = time.perf_counter()
                try:
                    item = next(produced)
                except StopIteration:
                    stats.busy += time.perf_counter() - t
                    return
                except StageError:
                    raise
                except Exception as exc:  # reported with the stage that raised it
                    raise StageError(self.stages[k].name, exc) from None
                stats.busy += time.perf_counter() - t
                stats.produced()
                if k + 1 < len(self.stages):
                    timed(k + 1, self.stages[k + 1].work(item))

        try:
            for stage in self.stages:
                if stage.setup is not None:
                    try:
                        stage.setup()
                    except StageError:
                        raise
                    except Exception as exc:  # named as run() names it
                        raise StageError(stage.name, exc) from None
            timed(0, self.stages[0].work(None))
            for k, stage in enumerate(self.stages):
                if stage.flush is not None:
                    timed(k, stage.flush())
            ok = True
        finally:
            for stage in self.stages:
                if stage.close is not None:
                    stage.close(ok)
            self.wall = time.perf_counter() - t0

    def run(self) -> None:
        """Run to the end. Raises :class:`StageError` for the first stage that failed, or
        ``KeyboardInterrupt`` (after every stage has stopped and closed)."""
        threads = [threading.Thread(target=self._run, args=(j,), daemon=True,
                                    name="physrig-" + "+".join(self.stages[k].name for k in seg))
                   for j, seg in enumerate(self._segments)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        try:
            for t in threads:
                while t.is_alive():
                    t.join(timeout=0.2)
        except KeyboardInterrupt:
            self._stop.set()
            for t in threads:
                t.join()
            raise
        finally:
            self.wall = time.perf_counter() - t0
        if self._errors:
            first = self._errors[0]
            if isinstance(first.error, KeyboardInterrupt):
                raise KeyboardInterrupt
            raise first


def named_error(error: StageError) -> BaseException:
    """The stage's error with the stage named in its message (same class for physrig's errors)."""
    inner = error.error
    if isinstance(inner, PhysrigError):
        try:
            return type(inner)(f"{error.stage} stage: {inner}")
        except TypeError:
            return inner
    return inner
