"""The command line's argument types and the checks ``mpcbench run`` makes before it writes
anything: each failure is an ``argparse`` error or an :class:`~mpcbench.errors.MpcbenchError`
naming the argument (one line, exit code 2)."""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from mpcbench.errors import MpcbenchError

__all__ = ["DASK_SCHEMES", "MAX_WORKERS", "backend_names", "check_out", "check_scheduler_reachable",
           "control_horizon",
           "positive_float", "positive_int", "scheduler_address", "settings_list", "workers"]


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def backend_names(text: str, *, lower: bool = False) -> list[str]:
    """``--backends``: comma-separated backend names, each installed (a one-line error else)."""
    from mpcbench.backends.registry import solver_class

    names = [n.strip().lower() if lower else n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise MpcbenchError(f"--backends: expected comma-separated backend names, got {text!r}")
    for n in names:
        solver_class(n).check_installed()
    return names


def settings_list(text: str) -> list[str]:
    """A comma-separated list of accuracy profiles (:mod:`mpcbench.backends.accuracy`)."""
    from mpcbench.backends.accuracy import PROFILES

    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in PROFILES]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of {', '.join(PROFILES)}"
                                         f", got {text!r}")
    return list(dict.fromkeys(names))


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


#: the largest --workers: 8 per CPU, at least 64 (more processes than that only oversubscribe the
#: machine, and a pool far larger fails part-way, after the study's files are written)
MAX_WORKERS = max(64, 8 * (os.cpu_count() or 1))

#: the address schemes of a Dask scheduler (``distributed.comm``; ``inproc`` is in-process only)
DASK_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_LABEL = r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_SCHEDULER = re.compile(rf"(?:(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://)?"
                        rf"(?P<host>\[[0-9A-Fa-f:.]+\]|{_LABEL}(?:\.{_LABEL})*)"
                        rf":(?P<port>[0-9]{{1,5}})")


def workers(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if not 1 <= v <= MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"expected an integer from 1 to {MAX_WORKERS}, got "
                                         f"{text!r}")
    return v


def scheduler_address(text: str) -> str:
    m = _SCHEDULER.fullmatch(text)
    if m is None or (m["scheme"] is not None and m["scheme"].lower() not in DASK_SCHEMES) \
            or not 1 <= int(m["port"]) <= 65535:
        raise argparse.ArgumentTypeError(
            f"expected host:port or <scheme>://host:port with scheme {', '.join(DASK_SCHEMES)} "
            f"(e.g. tcp://10.0.0.5:8786), got {text!r}")
    return text


def check_scheduler_reachable(address: str) -> None:
    """Open (and close) a TCP connection to the scheduler, so that a wrong host or port is one
    line before anything is written (the Dask handshake itself happens when the runs start)."""
    import socket

    m = _SCHEDULER.fullmatch(address)
    assert m is not None  # checked by scheduler_address
    if (m["scheme"] or "tcp").lower() == "ucx":  # not plain TCP: left to Dask
        return
    host, port = m["host"].strip("[]"), int(m["port"])
    try:
        socket.create_connection((host, port), timeout=5.0).close()
    except OSError as exc:
        raise MpcbenchError(f"--scheduler {address}: cannot connect to {host} port {port} "
                            f"({exc.strerror or exc or type(exc).__name__})") from None


#: the free space (bytes) a command's output folder must have before any work starts
MIN_FREE = 10 * 2 ** 20


def check_out(out: Path, label: str, *, runs: bool = True) -> None:
    """The results directory can be created and written before any work starts: not a file,
    not under a file, the directory itself (or its nearest existing parent) and, with ``runs``,
    an existing ``runs/`` in it writable, and at least :data:`MIN_FREE` bytes free on its file
    system (a disk that fills later is survived: each command ends in one line, keeping what
    finished)."""
    import shutil

    subdirs = (out / "runs",) if runs else ()
    for d in (out, *subdirs):
        if d.exists() and not d.is_dir():
            raise MpcbenchError(f"{label} {out}: expected a directory, but {d} is a file")
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise MpcbenchError(f"{label} {out}: cannot be created, {existing} is a file")
    for d in (existing, *subdirs):
        if d.exists() and not os.access(d, os.W_OK | os.X_OK):
            raise MpcbenchError(f"{label} {out}: {d} is not writable")
    try:
        free = shutil.disk_usage(existing).free
    except OSError:  # a file system that does not say: left to the writes themselves
        return
    if free < MIN_FREE:
        raise MpcbenchError(f"{label} {out}: only {free / 2 ** 20:.2g} MB free on its file "
                            f"system, expected at least {MIN_FREE // 2 ** 20} MB before any work")


def control_horizon(text: str) -> int | str:
    """``--control-horizon``: an integer >= 1 or ``full``."""
    if text == "full":
        return text
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 or 'full', got {text!r}")
    return v


def add_memory_limit(parser, what: str, workers: int | str = 1) -> None:
    """``--memory-limit GB``, the per-process limit of a benchmark's supervised workers."""
    parser.add_argument("--memory-limit", type=positive_float, default=None, metavar="GB",
                        help=f"resident memory a worker may use; {what} over it is ended and "
                             f"recorded as 'memory' (default: half the machine's memory over "
                             f"{workers} worker(s))")


def memory_bytes(gb: float | None, workers: int = 1) -> int | None:
    """``--memory-limit`` in bytes (its default for ``workers`` when not given)."""
    from mpcbench.study.executors import default_memory_limit

    return default_memory_limit(workers) if gb is None else int(gb * 1e9)
