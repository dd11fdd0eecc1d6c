"""SIGINT and SIGTERM stop a study, but never in the middle of storing a finished run.

A signal raises :class:`KeyboardInterrupt` in the runner's main thread (SIGTERM as Ctrl-C does),
so the executors stop their workers and the lock is released. While a finished run is being
stored (its trace, its record, then ``runs.csv``), the signal is held and raised once the store
is complete: otherwise a signal landing between the record and ``runs.csv`` left a record that
the table did not show (or no ``runs.csv`` at all after the first run). Written by hand: the
standard library has no deferred-signal section, and the handlers are a dozen lines.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["Interrupts"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupts:
    """``with interrupts.installed():`` around the study, ``with interrupts.held():`` around each
    store. Outside the main thread (a runner called from a thread) neither does anything: Python
    delivers signals to the main thread only."""

    def __init__(self) -> None:
        self._holding = False
        self._pending: int | None = None
        self._active = False

    def _handler(self, signum: int, frame: object) -> None:
        if self._holding:
            self._pending = signum
            return
        raise KeyboardInterrupt(signal.Signals(signum).name)

    @contextmanager
    def installed(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {s: signal.signal(s, self._handler) for s in SIGNALS}
        self._active = True
        try:
            yield
        finally:
            self._active = False
            for s, handler in previous.items():
                signal.signal(s, handler)

    @contextmanager
    def held(self) -> Iterator[None]:
        if not self._active:
            yield
            return
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            pending, self._pending = self._pending, None
            if pending is not None:
                raise KeyboardInterrupt(signal.Signals(pending).name)
