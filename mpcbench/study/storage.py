"""Storage of a study's runs: one JSON record and one trace file per run, written atomically.

``runs/<id>.json`` holds a run's identity, status, reason and metrics; ``runs/<id>.npz``
its compact trace (for figures: position, attitude and reference, solve times and the
per-step numbers, every one sampled at :data:`TRACE_RATE` and stored as float32, so that
the committed results stay small: about 30 kB per minute of flight); ``runs.csv`` is the
table of all records, a derived view rebuilt from them. Every file is written to a temporary
name and renamed, so a reader never sees half a file and an interrupted study loses nothing
finished; leftover temporary files are removed by the next run. Every record is validated when
read (:func:`load_store`): one that cannot be read or does not have the shape of a record is
named, left out of tables and run again by ``--resume``. A lock file (``.mpcbench.lock``) keeps
two runners out of one directory.
"""

from __future__ import annotations

import io
import json
import math
import os
import socket
import time
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["ID_COLUMNS", "LOCK_FILE", "STATUSES", "TRACE_CRC", "TRACE_RATE", "RunsIndex",
           "atomic_write", "clean_temporary", "load_rows", "load_store", "load_trace", "read_runs",
           "runs_table", "store_result", "study_lock", "trace_of_log", "write_runs_csv"]

ID_COLUMNS = ["run_id", "controller", "preset", "backend", "scenario", "seed"]
#: samples per second of the stored traces (inner-rate and controller-rate arrays alike)
TRACE_RATE = 20.0
#: the record's key holding the CRC-32 of its trace file's bytes (hex), popped on reading: it
#: is the store's check, not a column of the run table
TRACE_CRC = "trace_crc32"


def trace_of_log(log, rate: float = TRACE_RATE) -> dict[str, np.ndarray]:
    """The arrays of a :class:`~mpcbench.simulation.simulate.SimLog` stored for figures, every
    one decimated to about ``rate`` samples per second and stored as float32: ``t``, ``pos``,
    ``att``, ``ref`` (inner rate), ``outer_t``, ``solve_time`` and ``info_<name>`` (controller
    rate)."""
    if hasattr(log, "x_ref"):  # a flight of a system of mpcbench.systems
        return _system_trace(log, rate)
    inner = slice(None, None, max(1, round(1.0 / (rate * log.dt))))
    outer = slice(None, None, max(1, round(1.0 / (rate * log.period))))
    out = {"t": log.t[inner], "pos": log.state[inner, :3], "att": log.state[inner, 3:6],
           "ref": log.reference.pos[inner], "outer_t": log.outer_t[outer],
           "solve_time": log.solve_time[outer]}
    for k, v in log.info.items():
        out[f"info_{k}"] = v[outer]
    with np.errstate(over="ignore"):  # a diverged run's last samples may exceed float32: inf
        return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


def _system_trace(log, rate: float) -> dict[str, np.ndarray]:
    """A :class:`~mpcbench.simulation.system_loop.SystemLog` for figures: ``t`` (the states'
    times), ``x``, ``x_ref``, ``outer_t`` and ``u`` (the steps'), ``solve_time`` and
    ``info_<name>``, decimated to about ``rate`` samples per second, float32."""
    dt = float(log.t[1] - log.t[0]) if log.t.size > 1 else 1.0
    every = slice(None, None, max(1, round(1.0 / (rate * dt))))
    n = log.x.shape[0]
    out = {"t": (np.arange(n) * dt)[every], "x": log.x[every], "x_ref": log.x_ref[every],
           "outer_t": log.t[every], "u": log.u[every],
           "solve_time": log.info.get("solve_time", np.full(log.t.size, np.nan))[every]}
    for k, v in log.info.items():
        if k != "solve_time":
            out[f"info_{k}"] = v[every]
    with np.errstate(over="ignore"):
        return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


def atomic_write(path: Path, data: bytes, sync: bool = True) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename
    (with ``sync``, the file is on the disk before the rename: it survives a power cut too;
    without, a killed process still leaves the old file or the new one, never a part)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            if sync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk, say: no temporary file left, the target named
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def write_table(df, path: Path, index: bool = False, sync: bool = False) -> None:
    """``df`` as CSV at ``path``, replaced whole (:func:`atomic_write`, by default without
    fsync): a table rewritten as work finishes is never seen half-written, by a reader or after
    a kill."""
    atomic_write(Path(path), df.to_csv(index=index).encode(), sync=sync)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _parse_row(text: str | bytes) -> dict:
    data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"a record is a JSON object, this is a {type(data).__name__}")
    return {k: (float(v) if v in ("inf", "-inf") else v) for k, v in data.items()}


#: the statuses a stored run can have: the simulator's (completed, diverged, controller_error,
#: time_limit) and the runner's (error: the run failed outside the simulation; crashed: its
#: process died; memory: its process passed the per-run memory limit)
STATUSES = ("completed", "diverged", "controller_error", "time_limit", "error", "crashed",
            "memory")
#: the metrics every completed run has, finite (its metric window lies inside the flight)
_COMPLETED_FINITE = ("rmse_x", "rmse_y", "rmse_z", "max_position_error")
#: those of a completed run of a system of mpcbench.systems (its spec names the system)
_COMPLETED_FINITE_SYSTEM = ("tracking_rmse", "stage_cost")
_TEXT = {"run_id", "controller", "preset", "backend", "scenario", "status", "reason", "traceback",
         "spec_hash", TRACE_CRC}


def _check_row(row: Any, run_id: str) -> None:
    """Raise ValueError unless ``row`` has the shape of a stored run record of ``run_id``."""
    if not isinstance(row, dict):
        raise ValueError(f"a record is a JSON object, this is a {type(row).__name__}")
    if "run_id" not in row:
        raise ValueError("not a run record (no run_id)")
    if row.get("run_id") != run_id:
        raise ValueError(f"run_id {row.get('run_id')!r} does not match the file name")
    if row.get("status") not in STATUSES:
        raise ValueError(f"status {row.get('status')!r} is not one of {', '.join(STATUSES)}")
    for key, value in row.items():
        _check_value(key, value)
    if row["status"] == "completed":  # a completed flight has its tracking errors
        spec = row.get("spec")
        system = spec.get("scenario", {}).get("system") if isinstance(spec, dict) else None
        for key in _COMPLETED_FINITE if system is None else _COMPLETED_FINITE_SYSTEM:
            value = row.get(key)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"completed run without a finite '{key}' ({value!r})")


def _check_value(key: str, value: Any) -> None:
    """Raise ValueError unless ``value`` has the type a record's ``key`` holds: text, the seed,
    the failure messages, the spec, or else a metric (a number or null, never NaN)."""
    if key in _TEXT:
        if not isinstance(value, str):
            raise ValueError(f"'{key}' is {value!r}, not a string")
    elif key == "seed":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"'seed' is {value!r}, not an integer")
    elif key == "failure_messages":
        if not (isinstance(value, list) and all(isinstance(m, str) for m in value)):
            raise ValueError("'failure_messages' is not a list of strings")
    elif key == "spec":
        if not isinstance(value, dict):
            raise ValueError("'spec' is not a JSON object")
    elif value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise ValueError(f"metric '{key}' is {value!r}, not a number")
    elif isinstance(value, float) and math.isnan(value):  # the store writes NaN as null
        raise ValueError(f"metric '{key}' is NaN, which the store never writes (null)")


def load_store(out: Path) -> tuple[dict[str, dict], list[str]]:
    """The valid run records under ``out/runs`` by run id, and one line per file that is not one
    (unreadable, not JSON, or not shaped like a record: see :func:`_check_row`; or a record whose
    trace file is there but damaged). A run named there is left out, and ``--resume`` runs it
    again."""
    rows: dict[str, dict] = {}
    corrupt: list[str] = []
    for p in sorted((Path(out) / "runs").glob("*.json")):
        try:
            row = _parse_row(p.read_bytes().decode("utf-8"))
            _check_row(row, p.name.removesuffix(".json"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
            corrupt.append(f"{p.name}: {exc}")
            continue
        trace = p.with_suffix(".npz")
        crc = row.pop(TRACE_CRC, None)
        problem = _trace_problem(trace, crc) if trace.exists() else None
        if problem:
            corrupt.append(f"{trace.name}: {problem}")
            continue
        rows[row["run_id"]] = row
    return rows, corrupt


def _trace_problem(path: Path, crc: str | None = None) -> str | None:
    """Why the trace file ``path`` cannot be read back (None: it can). With ``crc``, the
    checksum its record holds of the file's bytes (:data:`TRACE_CRC`), the file is read and
    checksummed (zlib's CRC-32, no decompression: 0.35 ms per trace where decompressing every
    member took 0.25 s per thousand more, 35 s of a `report` at 100,000 runs); without one (a
    store of an older mpcbench), every member's own CRC is checked by decompressing it."""
    if isinstance(crc, str):
        try:
            data = path.read_bytes()
        except OSError as exc:
            return f"not a readable trace ({type(exc).__name__}: {exc})"
        if f"{zlib.crc32(data):08x}" != crc:
            return "damaged: its bytes do not match the checksum in its record"
        return None
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, zlib.error) as exc:
        return f"not a readable trace ({type(exc).__name__}: {exc})"
    return f"member {bad} is damaged" if bad else None


def load_rows(out: Path) -> dict[str, dict]:
    """The valid stored rows under ``out/runs`` by run id (see :func:`load_store`)."""
    return load_store(out)[0]


def clean_temporary(out: Path) -> list[Path]:
    """Remove the temporary files an interrupted write left in ``out`` and ``out/runs`` (call it
    while holding the directory's lock); returns them."""
    out = Path(out)
    left = [p for d in (out, out / "runs") if d.is_dir() for p in d.glob(".*.tmp")]
    for p in left:
        p.unlink(missing_ok=True)
    return left


LOCK_FILE = ".mpcbench.lock"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def study_lock(out: Path) -> Iterator[None]:
    """Hold ``out``'s lock while the block runs: a second runner on the same directory gets a
    :class:`~mpcbench.errors.StudyError` naming the holder. A lock whose process is gone (on this
    host) is taken over."""
    from mpcbench.errors import StudyError

    out = Path(out)
    path = out / LOCK_FILE
    me: dict[str, Any] = {"pid": os.getpid(), "host": socket.gethostname(),
                          "since": datetime.now(UTC).isoformat()}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                holder = json.loads(path.read_text())
                pid, host, since = int(holder["pid"]), str(holder["host"]), holder.get("since", "?")
            except (OSError, ValueError, KeyError, TypeError):  # half-written by a killed run
                pid, host, since = -1, me["host"], "?"
            if host == me["host"] and (pid < 0 or not _alive(pid)):
                path.unlink(missing_ok=True)  # stale: its runner is gone
                continue
            raise StudyError(f"{out}: in use by another mpcbench run (pid {pid} on {host}, since "
                             f"{since}); wait for it, or remove {path} if that process is "
                             f"gone") from None
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    else:  # pragma: no cover - the lock kept reappearing
        raise StudyError(f"{out}: could not take the lock {path}")
    try:
        yield
    finally:
        try:
            if json.loads(path.read_text()).get("pid") == me["pid"]:
                path.unlink()
        except (OSError, ValueError):
            pass


def runs_table(rows: dict[str, dict]) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame(columns=ID_COLUMNS)
    df = pd.DataFrame(list(rows.values()))
    first = [c for c in [*ID_COLUMNS, "status", "reason"] if c in df.columns]
    last = [c for c in ("spec", "traceback") if c in df.columns]
    df = df[first + sorted(c for c in df.columns if c not in first and c not in last) + last]
    return df.sort_values("run_id").reset_index(drop=True)


def read_runs(out: Path) -> pd.DataFrame:
    """All valid runs stored under ``out/runs`` as a table (one row per run)."""
    return runs_table(load_rows(Path(out)))


def store_result(out: Path, result: dict, rows: dict[str, dict],
                 index: RunsIndex | None = None) -> None:
    """Write one finished run (trace, then row, each by rename), add it to ``rows`` (the rows
    stored so far, kept in memory so that the disk is not re-read per run) and bring runs.csv
    up to date: through ``index`` (at its pace), or at once without one."""
    row = result["row"]
    runs = out / "runs"
    record = {k: _clean(v) for k, v in row.items()}
    if result["trace"]:
        buf = io.BytesIO()
        np.savez_compressed(buf, **result["trace"])
        atomic_write(runs / f"{row['run_id']}.npz", buf.getvalue(), sync=index is None)
        record[TRACE_CRC] = f"{zlib.crc32(buf.getvalue()):08x}"  # checked by load_store
    else:  # the trace of an earlier run of this id (rerun by --resume) is not this run's
        (runs / f"{row['run_id']}.npz").unlink(missing_ok=True)
    data = json.dumps(record, default=_json_default, indent=1).encode()
    try:
        atomic_write(runs / f"{row['run_id']}.json", data, sync=index is None)
    except OSError:  # the record did not make it: no trace without its record either
        if result["trace"]:
            (runs / f"{row['run_id']}.npz").unlink(missing_ok=True)
        raise
    rows[row["run_id"]] = _parse_row(data)  # exactly what reading the file back gives
    rows[row["run_id"]].pop(TRACE_CRC, None)  # as load_store: the checksum is not a column
    if index is None:
        write_runs_csv(out, rows)
    else:
        index.update()


class RunsIndex:
    """runs.csv while a study runs: a view derived from the records (``report`` and
    ``--resume`` rebuild it from them), so it need not follow every record. It is written at
    most every ``max(MIN_INTERVAL, 10 x its last write's time)`` seconds, and at the end, an
    interrupted end included (:meth:`update` with ``force``): the coordinator's cost per run
    stays flat as the study grows (a 50,000-run table takes seconds to write), runs arriving
    back to back spending at most a tenth of their time on the index (``mpcbench bench
    store``). The records stored through an index are synced to the disk with it (one
    ``os.sync`` per index write, not two ``fsync`` per run: 7 of a record's 8 ms here); a kill
    loses none of them, a power cut at most those since the last index write, and a record or
    trace it damaged is named and rerun by ``--resume``."""

    MIN_INTERVAL = 2.0

    def __init__(self, out: Path, rows: dict[str, dict]) -> None:
        self.out, self.rows = Path(out), rows
        self._next = time.monotonic() + self.MIN_INTERVAL
        self.writes = 0

    def update(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self._next:
            return
        if hasattr(os, "sync"):
            os.sync()  # the records stored since the last write, on the disk
        write_runs_csv(self.out, self.rows)
        self.writes += 1
        took = time.monotonic() - now
        self._next = time.monotonic() + max(self.MIN_INTERVAL, 10.0 * took)


def write_runs_csv(out: Path, rows: dict[str, dict]) -> None:
    """Rewrite ``out/runs.csv``, the table of the records ``rows`` (a derived view: never read
    back by the runner), without their tracebacks and full definitions (in the records)."""
    df = runs_table(rows).drop(columns=["traceback", "spec"], errors="ignore")
    write_table(df, Path(out) / "runs.csv", sync=True)


def load_trace(out: Path, run_id: str) -> dict[str, np.ndarray] | None:
    """The stored trace of run ``run_id`` under ``out``, or None if there is none or it cannot be
    read (a truncated or foreign file)."""
    p = Path(out) / "runs" / f"{run_id}.npz"
    if not p.exists():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error):
        return None
