"""The picture end of ``physrig animate``: render, composite, encode (MP4 and PC2) — in a
process of its own.

Threads of one process share the GIL: the spring step and the render, run side by side
in two threads, each take far longer than alone, and hardly longer in two processes. So
``physrig animate`` runs this end in a child process (a fresh interpreter, so that no lock or OpenGL state is inherited and
no main module is imported again), fed one :class:`pipeline._picture.Shot` a frame through
a pipe, at most a few in flight, and answering each with an acknowledgement; the
sequential baseline runs the same :class:`pipeline._picture.Presenter` in-process.

The left panel (the input frame) does not go through the pipe, where pickling it and
writing it in pieces would cost both ends CPU time every frame. The parent copies it into a slot of a shared memory file (an anonymous ``memfd`` the child
inherits, one slot per shot in flight; nothing to clean up if either end dies) and sends the
slot's number; a slot is written again only once its shot has been acknowledged.

The child ignores Ctrl-C: the parent gets it, stops its stages and tells the child to
abort, which deletes the partial outputs. A child whose parent disappears aborts too.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import mmap
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from physrig import PhysrigError
from pipeline._picture import Presenter, PresentSpec, Shot

#: How long the parent waits for the child to start (imports, OpenGL context) or finish.
START_TIMEOUT = 120.0


class _Slots:
    """``count`` panels of ``shape`` (uint8) in the shared memory file ``fd``."""

    def __init__(self, fd: int, shape: tuple[int, int, int], count: int, create: bool):
        self.shape = shape
        self._bytes = int(np.prod(shape))
        if create:
            os.ftruncate(fd, self._bytes * count)
        self._map = mmap.mmap(fd, self._bytes * count)
        self.count = count

    def view(self, slot: int) -> np.ndarray:
        return np.ndarray(self.shape, np.uint8, buffer=self._map, offset=slot * self._bytes)

    def close(self) -> None:
        with contextlib.suppress(BufferError):  # a view still alive keeps the map until it goes
            self._map.close()


def _child(conn, panels_fd: int, parent: int) -> None:
    """The child process: two stages of its own, render (and composite) then encode, in two
    threads (x264 and llvmpipe release the GIL, so they overlap); each shot acknowledged
    once written. ``None`` ends the run (outputs kept); ``"abort"``, a closed pipe or a
    vanished parent end it with the outputs deleted."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminated)  # stop the stages, delete the partial outputs, then exit
    running = threading.Event()
    threading.Thread(target=_watch_start, args=(parent, running), daemon=True).start()
    from threadpoolctl import threadpool_limits

    from physrig.usage import usage
    from pipeline._stages import Pipeline, Stage, StageError

    threadpool_limits(limits=1, user_api="blas")
    # The heavy imports (pyrender alone over half a second) start before the spec comes:
    # the parent starts this process first thing and sends the spec once it has probed the
    # video and loaded the character. They run in a thread so that the spec is read at
    # once (a spec larger than the pipe's buffer would hold the parent up until then).
    preload = threading.Thread(target=_preload)
    preload.start()
    try:
        spec = conn.recv()
    except (EOFError, OSError):
        return
    if isinstance(spec, str):  # "abort": the parent failed before it had a spec to send (exit at once)
        return
    preload.join()
    presenter = Presenter(spec)
    slots = None
    if spec.panel_shape is not None:  # the parent sends the number of panel slots next
        count = conn.recv()
        if not isinstance(count, int):  # "abort"
            return
        slots = _Slots(panels_fd, spec.panel_shape, count, create=False)

    def open_render():
        presenter.open_render()
        conn.send(("ready",))

    def receive(_):
        while True:
            if not conn.poll(1.0):
                if os.getppid() != parent or pipeline.stopping.is_set():
                    raise _Stopped
                continue
            shot = conn.recv()
            if shot is None:
                return
            if shot == "abort":
                raise _Stopped
            if shot.slot is not None:  # read in place: the parent writes the slot again only after the acknowledgement
                shot.panel = slots.view(shot.slot)
            yield shot, presenter.render(shot)

    def encode(job):
        shot, image = job
        presenter.encode(shot, image)
        conn.send(("done", shot.index))
        yield shot

    # The render stage leaves its OpenGL context to the process's end (os._exit, once the
    # outputs are written and the parent told): deleting it only delayed that message.
    pipeline = Pipeline([Stage("render", receive, setup=open_render),
                         Stage("encode", encode, setup=presenter.open_encode, close=presenter.close_encode)])
    running.set()  # from here the stages watch the parent and delete their outputs if it goes
    try:
        pipeline.run()
    except StageError as exc:
        if not isinstance(exc.error, (_Stopped, EOFError, BrokenPipeError)):
            with contextlib.suppress(OSError):
                conn.send(("error", exc.stage, _portable(exc.error)))
        return
    except (EOFError, OSError):  # the parent is gone
        return
    busy = {name: st.busy for name, st in pipeline.stats.items()}
    times = {name: (st.first, st.last) for name, st in pipeline.stats.items()}
    conn.send(("closed", busy, usage(), times))


def _preload() -> None:
    """The picture end's heavy imports, at a low priority: they have until the first frame
    is solved, and meanwhile the tracker, which every later stage waits on, wants the cores."""
    with contextlib.suppress(OSError):  # Linux sets a thread's own nice value; elsewhere it may fail
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
    for module in ("cv2", "av"):
        importlib.import_module(module)
    import render

    render.preload()


def _watch_start(parent: int, running: threading.Event) -> None:
    """Until the stages run, end this process at once if the parent goes: a start-up stuck in
    its imports or waiting on a pipe that another process still holds open would otherwise
    outlive the run (nothing has been written yet, so nothing is left behind)."""
    while not running.wait(0.5):
        if os.getppid() != parent:
            os._exit(1)


def _terminated(signum, frame):
    # As Ctrl-C in a pipeline: every stage stops and closes (the writers delete their
    # partial files) before the process ends; SystemExit would leave its threads running.
    raise KeyboardInterrupt


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it pickles (physrig's errors do), else a PhysrigError with its message."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any exception that does not survive pickling
        return PhysrigError(f"{type(exc).__name__}: {exc}")


class PresenterProcess:
    """The parent's side: starts the child (``python -m pipeline._present``, in a session of
    its own so that Ctrl-C reaches only the parent), sends it the spec (:meth:`start`,
    once the parent has one) and shots (at most ``depth`` in flight), collects acknowledgements.

    ``stop`` is an event the caller sets to give up waiting (the pipeline stopping).
    """

    def __init__(self, depth: int = 6):
        self._conn, theirs = multiprocessing.Pipe(duplex=True)
        self._panels_fd = os.memfd_create("physrig-panels")  # sized once the panel's size is known
        self._panels: _Slots | None = None
        self._depth = depth
        self._sent = 0
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])  # where the packages are, however physrig was started
        env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        # llvmpipe rasterizes in the rendering thread itself: its own threads cost more CPU
        # time a frame, and the other stages keep the cores busy anyway.
        env.setdefault("LP_NUM_THREADS", "0")
        # The child runs BLAS on one thread (threadpoolctl), but OpenBLAS starts its whole pool
        # as numpy and scipy load it, and those threads' start costs CPU the tracker wants.
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        # PyOpenGL's glGetError after every call: a few per cent of a frame, for pyrender's
        # fixed drawing path (run with the checks on by every in-process render).
        env.setdefault("PYOPENGL_ERROR_CHECKING", "0")
        # What the child prints (a traceback, a library's complaint) is kept in an unnamed file,
        # to say why it ended if it ends unexpectedly; nothing is left behind either way.
        self._stderr = tempfile.TemporaryFile()
        self._process = subprocess.Popen([sys.executable, "-m", "pipeline._present", str(theirs.fileno()),
                                          str(self._panels_fd), str(os.getpid())],
                                         pass_fds=(theirs.fileno(), self._panels_fd), env=env, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.DEVNULL, stderr=self._stderr, start_new_session=True)
        theirs.close()
        self._in_flight = threading.Semaphore(depth)
        self.stop = threading.Event()
        self.busy = {"render": 0.0, "encode": 0.0}
        #: When the child's stages produced their first and last items (perf_counter), once it has closed.
        self.times: dict[str, tuple] = {}
        #: The child's peak resident memory (MB) and CPU seconds, once it has closed.
        self.usage = {"peak_mb": math.nan, "cpu_s": math.nan}
        self._ready = False
        self._spec_sent = False
        self._closed = False

    def start(self, spec: PresentSpec) -> None:
        """Send the child what to render and write (it imports its libraries meanwhile)."""
        try:
            if spec.panel_shape is not None:
                self._panels = _Slots(self._panels_fd, spec.panel_shape, self._depth, create=True)
            self._conn.send(spec)
            self._spec_sent = True
            if self._panels is not None:
                self._conn.send(self._panels.count)
        except OSError as exc:
            with contextlib.suppress(subprocess.TimeoutExpired):  # a closed pipe: the child has ended, say why
                raise PhysrigError(self._ended(self._process.wait(timeout=1.0))) from None
            raise PhysrigError(f"could not start the render process ({exc})") from None

    def _receive(self, timeout: float | None = None):
        """The child's next message; raises the child's error (a StageError naming its stage)."""
        from pipeline._stages import StageError

        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if self.stop.is_set():
                raise _Stopped
            closed = False
            try:
                ready = self._conn.poll(0.1)
                message = self._conn.recv() if ready else None
            except (EOFError, OSError):
                # The child's end is closed: it died (perhaps mid-message). A closed socket
                # polls readable for ever, so poll() alone cannot tell this from a message.
                message, ready, closed = None, False, True
            if not ready:
                code = self._process.poll()
                if code is None and closed:
                    try:
                        code = self._process.wait(timeout=1.0)
                    except subprocess.TimeoutExpired:
                        pass
                if code is not None and (closed or not self._conn.poll(0)):
                    raise StageError("render", PhysrigError(self._ended(code)))
                if deadline is not None and time.monotonic() > deadline:
                    raise StageError("render", PhysrigError("the render process did not answer"))
                continue
            if message[0] == "error":
                raise StageError(message[1], message[2])
            return message

    def _ended(self, code: int) -> str:
        """Why the child ended unexpectedly: its exit status and the last line it printed."""
        how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
        last = ""
        with contextlib.suppress(OSError):
            self._stderr.seek(max(0, self._stderr.seek(0, os.SEEK_END) - 4096))  # its last words are enough
            lines = self._stderr.read().decode(errors="replace").strip().splitlines()
            last = f": {lines[-1].strip()}" if lines else ""
        return f"the render process ended unexpectedly ({how}){last}"

    def wait_ready(self) -> None:
        if not self._ready:
            if self._receive(START_TIMEOUT)[0] != "ready":
                raise RuntimeError("the render process spoke out of turn")
            self._ready = True

    def send(self, shot: Shot) -> None:
        self.wait_ready()
        while not self._in_flight.acquire(timeout=0.1):
            if self.stop.is_set():
                raise _Stopped
        if shot.panel is not None and self._panels is not None:
            # At most `depth` shots are in flight and they are acknowledged in order: the slot
            # of the shot sent `depth` before this one is free again.
            slot = self._sent % self._panels.count
            np.copyto(self._panels.view(slot), shot.panel)
            shot = replace(shot, panel=None, slot=slot)
        self._sent += 1
        try:
            self._conn.send(shot)
        except OSError:  # the child is gone: say why, if it said
            self._receive(5.0)
            raise

    def acknowledged(self, index: int) -> None:
        """Wait until the child has written frame ``index``."""
        message = self._receive()
        if message[:2] != ("done", index):
            raise RuntimeError(f"the render process answered {message[:2]} for frame {index}")
        self._in_flight.release()

    def close(self, keep: bool) -> None:
        """End the child: its outputs renamed into place (``keep``) or deleted. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if not self._spec_sent:  # still starting up, nothing written: no need to wait for its imports
            self._process.kill()
        try:
            self._conn.send(None if keep else "abort")
            if keep:
                self.stop = threading.Event()  # the pipeline ended: wait for the child's last word
                message = self._receive(START_TIMEOUT)
                if message[0] == "closed":
                    self.busy, self.usage, self.times = message[1], message[2], message[3]
        except (OSError, _Stopped):
            pass
        finally:
            try:
                self._process.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                self._process.terminate()
                self._process.wait()
            self._conn.close()
            if self._panels is not None:
                self._panels.close()
            os.close(self._panels_fd)
            self._stderr.close()


class _Stopped(Exception):
    """The pipeline is stopping: a stage waiting on the child gives up."""


if __name__ == "__main__":
    from multiprocessing.connection import Connection

    try:
        # The parent says who it is: one that died before this line ran is not mistaken for
        # whichever process adopted this one.
        parent = int(sys.argv[3]) if len(sys.argv) > 3 else os.getppid()
        _child(Connection(int(sys.argv[1])), int(sys.argv[2]), parent)
    except KeyboardInterrupt:  # SIGTERM: the stages have stopped and deleted their outputs
        os._exit(1)
    # Everything is written, renamed or deleted: the interpreter's own teardown (pyrender's
    # and OpenGL's modules, which the parent would wait for) has nothing left to do, and the
    # OpenGL context goes with the process.
    os._exit(0)
