"""A supervised child process that may crash, hang or run out of memory without taking its
caller down: what a Dask worker runs each study run in.

Dask's worker processes are daemonic, and ``multiprocessing`` (so pebble, which the local
executor uses) refuses to start children from a daemonic process; a child started with
``subprocess`` is allowed. So :class:`Child` starts ``python -m mpcbench.study.isolated`` and
speaks to it over two pipes with ``multiprocessing.connection`` (pickled calls and results, the
same framing pebble uses; written by hand here only because no library supervises a child of a
daemonic process). The child is kept between calls (its imports, numba cache loads and
warm-ups are paid once per worker thread, as in a pebble pool) and replaced after it is lost.

What a call can end in, besides its result:

- the child dies (a segfault, ``abort()``, ``os._exit``): :class:`Lost` ``crashed`` with the
  signal or exit code;
- the child passes its memory limit (its own watchdog, :func:`executors.memory_watchdog`,
  ends it with :data:`executors.MEMORY_EXIT`): :class:`Lost` ``memory``;
- no answer within the call's timeout: the child is killed, :class:`Lost` ``time_limit``;
- the function raises (anything, a KeyboardInterrupt or SystemExit included):
  :class:`Lost` ``error`` with the exception.

The child ignores SIGINT and ends itself when its parent dies (the watchdogs of the local
workers, :func:`executors._worker_init`).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

__all__ = ["Child", "Lost"]


class Lost(Exception):
    """A call that returned no result: ``status`` (crashed, memory, time_limit, error) and a
    one-line ``reason``."""

    def __init__(self, status: str, reason: str):
        super().__init__(reason)
        self.status, self.reason = status, reason


class Child:
    """One supervised child process (started at the first call, replaced after a loss), whose
    resident size is held under ``memory_limit`` bytes (None: no limit)."""

    def __init__(self, memory_limit: int | None = None):
        self.memory_limit = memory_limit
        self._proc: subprocess.Popen | None = None
        self._to: Connection | None = None
        self._from: Connection | None = None

    def _start(self) -> None:
        down_r, down_w = os.pipe()   # parent -> child
        up_r, up_w = os.pipe()       # child -> parent
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "mpcbench.study.isolated", str(down_r), str(up_w),
                 str(os.getpid()), str(self.memory_limit or 0)],
                pass_fds=(down_r, up_w), stdin=subprocess.DEVNULL)
        finally:
            os.close(down_r)
            os.close(up_w)
        self._to = Connection(down_w, readable=False)
        self._from = Connection(up_r, writable=False)

    def close(self) -> None:
        """End the child (killed if it does not end at once) and close the pipes."""
        proc, self._proc = self._proc, None
        for conn in (self._to, self._from):
            if conn is not None:
                conn.close()
        self._to = self._from = None
        if proc is not None and proc.poll() is None:
            proc.kill()
        if proc is not None:
            proc.wait()

    def call(self, fn: Callable[..., Any], *args: Any, timeout: float | None = None) -> Any:
        """``fn(*args)`` in the child (``fn`` importable by name), its result or :class:`Lost`."""
        from mpcbench.study.executors import MEMORY_EXIT, _exit_reason, memory_reason

        if self._proc is None or self._proc.poll() is not None:
            self.close()
            self._start()
        assert self._to is not None and self._from is not None and self._proc is not None
        try:
            self._to.send((fn, args))
            answered = self._from.poll(timeout)
            message = self._from.recv() if answered else None
        except (EOFError, OSError):  # the child is gone (a broken pipe on either side)
            answered, message = True, None
        if not answered:
            self.close()
            raise Lost("time_limit", f"killed: no answer within {timeout:g} s")
        if message is None:
            proc = self._proc
            code = proc.wait()
            self.close()
            if code == MEMORY_EXIT:
                raise Lost("memory", memory_reason(self.memory_limit))
            raise Lost("crashed", _exit_reason(code))
        kind, value = message
        if kind == "error":
            raise Lost("error", value)
        return value


def _serve(inbox: Connection, outbox: Connection) -> None:
    """The child's loop: a call in, its result (or the exception's line) out, until EOF."""
    from mpcbench.study.executors import watched

    while True:
        try:
            fn, args = inbox.recv()
        except EOFError:  # the parent closed the pipe: done
            return
        try:
            message: tuple[str, Any] = ("ok", watched(fn, *args))
        except BaseException as exc:  # noqa: BLE001 - KeyboardInterrupt/SystemExit from the code
            message = ("error", f"{type(exc).__name__} raised: {exc}")
        try:
            outbox.send(message)
        except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be pickled
            outbox.send(("error", f"the result could not be sent back: {type(exc).__name__}: "
                                  f"{exc}"))


def main(argv: list[str]) -> int:
    """``python -m mpcbench.study.isolated IN_FD OUT_FD PARENT_PID MEMORY_LIMIT``."""
    from mpcbench.study.executors import _worker_init

    down, up, parent, limit = (int(a) for a in argv)
    _worker_init(parent, limit or None)
    _serve(Connection(down, writable=False), Connection(up, readable=False))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
