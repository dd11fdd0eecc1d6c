"""Silence C-level output written to the process's stdout (file descriptor 1).

Some solver libraries print from C whatever their verbosity setting says
(OSQP's "Polishing not needed" line). Python's ``contextlib.redirect_stdout``
cannot catch that, so the descriptor itself is pointed at ``/dev/null`` for the
duration of the call. The descriptors are opened once per process.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

_DEVNULL: int | None = None


@contextmanager
def silenced_stdout():
    global _DEVNULL
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured): nothing to do
        yield
        return
    if _DEVNULL is None:
        _DEVNULL = os.open(os.devnull, os.O_WRONLY)
    sys.stdout.flush()
    saved = os.dup(fd)
    os.dup2(_DEVNULL, fd)
    try:
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
