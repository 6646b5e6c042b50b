"""The mission's figures drawn by a worker process forked before the mission runs.

Importing matplotlib and drawing the two figures take longer than the paper mission itself.
``FigureWorker()`` forks one process (``multiprocessing``, fork start method) that imports
``ground_station.figures`` at once, on the machine's other core while this process runs the
mission; ``draw(jobs)`` hands it every figure job at the end and waits (``start(jobs)`` hands
them over and returns, ``finish()`` waits: the caller writes its other outputs meanwhile), and
the worker forks one child per job (each inherits the imported matplotlib) so the figures are
drawn side by side.

A job is ``(name, series, path, kwargs)`` with ``name`` a ``plot_*`` function of
``ground_station.figures``; ``draw`` (``finish``) returns the paths written and raises
FigureError naming the figure and carrying the worker's traceback when one fails. If the worker
is gone (it could not start, or died), they are drawn in this process instead: the same
figures, only later.
``close()`` (or leaving ``with``) ends a worker that got no job; leaving ``with`` on an exception
(a KeyboardInterrupt from a signal) kills the worker and the figures it draws at once.
Fork it only from a process with no threads that the figures need and no Zenoh session open (``cpf simulate``; ``cpf
launch`` before its supervisor opens one: the worker then imports matplotlib while the services
start and the mission runs).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cpf.errors import CpfError

Job = tuple[str, Any, Path, dict]


class FigureError(CpfError):
    """A figure could not be drawn; the message names it and holds the worker's traceback."""


from ground_station.outputs import draw_here  # noqa: E402,F401 - the jobs drawn in this process


def _run_child(figures, job: Job, out_fd: int) -> None:
    """In a forked child: draw one job, write "ok" or the traceback to ``out_fd``, exit."""
    name, ts, path, kw = job
    try:
        getattr(figures, name)(ts, path, **kw)
        message = b"ok"
    except BaseException:       # noqa: BLE001 - reported to the parent, whatever it is
        message = traceback.format_exc().encode()
    view = memoryview(message)
    while view:
        view = view[os.write(out_fd, view):]
    os._exit(0)


def _read_all(fd: int) -> bytes:
    chunks = []
    while chunk := os.read(fd, 65536):
        chunks.append(chunk)
    os.close(fd)
    return b"".join(chunks)


def _serve(conn, parent_end) -> None:
    """The worker: import the figures now, then draw the jobs it is given, one child each."""
    parent_end.close()              # the fork's copy of the parent's end: EOF when it closes
    for sig in (signal.SIGINT, signal.SIGTERM):     # not the parent's handlers: a signal ends it
        signal.signal(sig, signal.SIG_DFL)
    try:
        os.setpgid(0, 0)            # its own group: ``kill`` ends it and the figures it draws
    except OSError:
        pass
    import ground_station.figures as figures       # overlaps the parent's mission

    try:
        jobs = conn.recv()
    except EOFError:          # closed without a job
        return
    children = []
    for job in jobs:
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:                                # pragma: no cover - in the child
            os.close(read_fd)
            _run_child(figures, job, write_fd)
        os.close(write_fd)
        children.append((job[0], pid, read_fd))
    results = []
    for name, pid, read_fd in children:
        message = _read_all(read_fd)
        os.waitpid(pid, 0)
        results.append((name, message.decode(errors="replace")))
    try:
        conn.send(results)
    except OSError:           # the parent stopped waiting (an error of its own): nobody to tell
        pass


class FigureWorker:
    """See the module docstring; use as ``with FigureWorker() as worker: ... worker.draw(jobs)``."""

    def __init__(self) -> None:
        ctx = mp.get_context("fork")
        sys.stdout.flush()
        sys.stderr.flush()
        self._jobs: list[Job] = []
        self._conn, child_conn = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(child_conn, self._conn),
                                    name="cpf-figures", daemon=True)
        self._process.start()
        child_conn.close()

    def draw(self, jobs: Sequence[Job]) -> list[Path]:
        """Draw every job (in parallel in the worker); the paths written, in job order."""
        self.start(jobs)
        return self.finish()

    def start(self, jobs: Sequence[Job]) -> None:
        """Hand the worker its jobs and return at once (``finish`` waits for them): this
        process can write its other outputs while the figures are drawn."""
        self._jobs = list(jobs)
        if self._conn is None:
            return
        try:
            self._conn.send(self._jobs)
        except (EOFError, OSError):
            self.close()                        # the worker is gone: finish draws them here

    def finish(self) -> list[Path]:
        """Wait for the jobs given to ``start``; the paths written, in job order. FigureError
        names a figure that could not be drawn."""
        jobs, self._jobs = self._jobs, []
        if self._conn is None:
            return draw_here(jobs)
        try:
            results = self._conn.recv()
        except (EOFError, OSError):
            self.close()
            return draw_here(jobs)             # the worker is gone: draw them here
        self.close()
        failed = [f"{name}: {message.strip()}" for name, message in results if message != "ok"]
        if failed:
            raise FigureError("a figure could not be drawn: " + "\n".join(failed))
        return [Path(path) for _, _, path, _ in jobs]

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self._process.join(timeout=10.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()

    def kill(self) -> None:
        """End the worker and the figures it is drawing at once (SIGKILL to its group)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._process.is_alive():
            try:
                os.killpg(self._process.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self._process.kill()
        self._process.join()

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, exc_type, *_) -> None:
        if exc_type is None:
            self.close()
        else:                       # an error or a signal: the figures are not awaited
            self.kill()
