"""What the benchmark commands share to run backends in a supervised worker process (pebble, as
the study runner's local executor): the worker's set-up, a deadline the worker pushes forward
as it makes progress, and the one-line reason of a lost worker.

A benchmark task may legitimately run for minutes (a backend solving a 2000-QP sequence three
times), so a single timeout per task would either kill honest work or wait for hours on a hung
solve. Instead the worker moves a shared deadline forward after every solve
(:func:`allow`), and the supervisor (:func:`wait`) ends the worker once the deadline passes:
a hung solve costs ``time_limit`` plus a grace, however long the task.
"""

from __future__ import annotations

import concurrent.futures as cf
import time
from typing import Any

__all__ = ["Lost", "UserInterrupt", "allow", "failure", "new_pool", "payload", "wait"]

#: set in a supervised worker: the shared deadline (CLOCK_MONOTONIC, system-wide on Linux) and
#: what the benchmark handed every worker once (a recorded QP sequence)
_DEADLINE: Any = None
_PAYLOAD: Any = None


class UserInterrupt:
    """The user's Ctrl-C during a supervised benchmark, told apart for certain from a
    KeyboardInterrupt that a backend raised in its worker (which is that task's error).

    While active (``with UserInterrupt() as ui``, in the main thread) SIGINT sets ``ui.seen``
    before it raises KeyboardInterrupt. A benchmark loop calls :meth:`check` after every task:
    should the KeyboardInterrupt have been lost on its way (raised inside library code that
    swallowed it, or taken for a task's own), the check raises it again, so that Ctrl-C always
    ends the benchmark (seen once without it: in a full test run on one loaded core, all three
    interrupted benchmarks of the fault suite ran on after their Ctrl-C). A process that
    ignores SIGINT (a background job) keeps ignoring it."""

    def __init__(self) -> None:
        self.seen = False
        self._old: Any = None

    def _handler(self, signum, frame) -> None:
        self.seen = True
        raise KeyboardInterrupt

    def __enter__(self) -> UserInterrupt:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            old = signal.getsignal(signal.SIGINT)
            if old is not signal.SIG_IGN:
                self._old = old
                signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None

    def check(self) -> None:
        """Raise KeyboardInterrupt if the user pressed Ctrl-C."""
        if self.seen:
            raise KeyboardInterrupt("interrupted by the user")


class Lost(Exception):
    """A task that returned no result; ``reason`` is its one line (``killed: ...``,
    ``crashed: ...``, ``memory: ...`` or ``error: ...``)."""

    def __init__(self, reason: str, worker_lost: bool):
        super().__init__(reason)
        self.reason, self.worker_lost = reason, worker_lost


def _init(memory: int | None, deadline: Any, payload: Any) -> None:
    """A benchmark worker: Ctrl-C belongs to the benchmark (it ends the worker), its resident
    size watched, the deadline and payload kept."""
    import signal

    from mpcbench.study.executors import memory_watchdog

    global _DEADLINE, _PAYLOAD
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    memory_watchdog(memory)
    _DEADLINE, _PAYLOAD = deadline, payload


def new_pool(memory: int | None, payload: Any = None, workers: int = 1):
    """A supervised pool of ``workers`` processes and its shared deadline (``(pool,
    deadline)``; one deadline, so :func:`wait` serves a one-worker pool only)."""
    import multiprocessing as mp

    from pebble import ProcessPool

    ctx = mp.get_context("spawn")
    deadline = ctx.Value("d", 0.0, lock=False)
    pool = ProcessPool(max_workers=workers, context=ctx, initializer=_init,
                       initargs=(memory, deadline, payload))
    return pool, deadline


def payload() -> Any:
    """In a worker: what :func:`new_pool` was given."""
    return _PAYLOAD


def allow(seconds: float) -> None:
    """In a worker: the next progress must come within ``seconds`` (nothing outside one)."""
    if _DEADLINE is not None:
        _DEADLINE.value = time.monotonic() + seconds


def failure(exc: BaseException, memory: int | None, killed: str) -> tuple[str, bool]:
    """The one-line reason of a pebble task that raised ``exc`` (``killed``: the text of a
    timeout), and whether its worker was lost (killed, crashed, over ``memory`` bytes) rather
    than the task raising inside it (a KeyboardInterrupt from the code included)."""
    from pebble import ProcessExpired

    from mpcbench.study.executors import MEMORY_EXIT, _exit_reason, memory_reason

    if isinstance(exc, ProcessExpired):
        return (f"memory: {memory_reason(memory)}" if exc.exitcode == MEMORY_EXIT
                else f"crashed: {_exit_reason(exc.exitcode, 'its worker')}"), True
    if isinstance(exc, cf.TimeoutError):
        return killed, True
    return f"error: {type(exc).__name__}: {exc}"[:160], False


def wait(future, deadline, memory: int | None, first: float,
         interrupt: UserInterrupt | None = None) -> Any:
    """The result of ``future`` (a task of :func:`new_pool`'s pool); the worker is ended once
    the shared deadline passes (``first`` s from now until the worker first moves it), and a
    lost task raises :class:`Lost`. A Ctrl-C here is the user's: it propagates (``interrupt``
    makes sure of it)."""
    deadline.value = time.monotonic() + first
    while True:
        if interrupt is not None:
            interrupt.check()
        done, _ = cf.wait([future], timeout=0.2)
        if done:
            break
        if time.monotonic() > deadline.value:
            future.cancel()  # pebble ends the worker running it
            cf.wait([future], timeout=30)
            raise Lost("killed: no progress within its time limit (a solve did not return)",
                       True)
    if interrupt is not None:
        interrupt.check()
    exc = future.exception()
    if exc is None:
        return future.result()
    raise Lost(*failure(exc, memory, "killed: over the task's time limit"))
