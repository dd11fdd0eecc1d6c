"""Storage of a study's runs: one JSON record and one trace file per run, written atomically.

``runs/<id>.json`` holds a run's identity, status, reason and metrics; ``runs/<id>.npz``
its compact trace (for figures: position, attitude and reference, solve times and the
per-step numbers, every one sampled at :data:`TRACE_RATE` and stored as float32, so that
the committed results stay small: about 30 kB per minute of flight); ``runs.csv`` is the
table of all records. Every file is written to a temporary name and renamed, so a reader
never sees half a file and an interrupted study loses nothing finished.
"""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["ID_COLUMNS", "TRACE_RATE", "atomic_write", "load_rows", "load_trace", "read_runs",
           "runs_table", "store_result", "trace_of_log"]

ID_COLUMNS = ["run_id", "controller", "preset", "backend", "scenario", "seed"]
#: samples per second of the stored traces (inner-rate and controller-rate arrays alike)
TRACE_RATE = 20.0


def trace_of_log(log, rate: float = TRACE_RATE) -> dict[str, np.ndarray]:
    """The arrays of a :class:`~mpcbench.simulation.simulate.SimLog` stored for figures, every
    one decimated to about ``rate`` samples per second and stored as float32: ``t``, ``pos``,
    ``att``, ``ref`` (inner rate), ``outer_t``, ``solve_time`` and ``info_<name>`` (controller
    rate)."""
    inner = slice(None, None, max(1, round(1.0 / (rate * log.dt))))
    outer = slice(None, None, max(1, round(1.0 / (rate * log.period))))
    out = {"t": log.t[inner], "pos": log.state[inner, :3], "att": log.state[inner, 3:6],
           "ref": log.reference.pos[inner], "outer_t": log.outer_t[outer],
           "solve_time": log.solve_time[outer]}
    for k, v in log.info.items():
        out[f"info_{k}"] = v[outer]
    with np.errstate(over="ignore"):  # a diverged run's last samples may exceed float32: inf
        return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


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
    return {k: (float(v) if v in ("inf", "-inf") else v) for k, v in json.loads(text).items()}


def load_rows(out: Path) -> dict[str, dict]:
    """The stored rows under ``out/runs`` by run id."""
    rows = {}
    for p in sorted((out / "runs").glob("*.json")):
        try:
            row = _parse_row(p.read_text())
        except (json.JSONDecodeError, OSError):
            continue  # a torn file cannot exist (rename is atomic), but never trust the disk
        rows[row["run_id"]] = row
    return rows


def runs_table(rows: dict[str, dict]) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame(columns=ID_COLUMNS)
    df = pd.DataFrame(list(rows.values()))
    first = [c for c in [*ID_COLUMNS, "status", "reason"] if c in df.columns]
    df = df[first + sorted(c for c in df.columns if c not in first and c != "traceback")
            + (["traceback"] if "traceback" in df.columns else [])]
    return df.sort_values("run_id").reset_index(drop=True)


def read_runs(out: Path) -> pd.DataFrame:
    """All finished runs stored under ``out/runs`` as a table (one row per run)."""
    return runs_table(load_rows(Path(out)))


def store_result(out: Path, result: dict, rows: dict[str, dict]) -> None:
    """Write one finished run (trace, then row, each by rename), add it to ``rows`` (the rows
    stored so far, kept in memory so that the disk is not re-read per run) and rewrite runs.csv."""
    row = result["row"]
    runs = out / "runs"
    if result["trace"]:
        buf = io.BytesIO()
        np.savez_compressed(buf, **result["trace"])
        atomic_write(runs / f"{row['run_id']}.npz", buf.getvalue())
    data = json.dumps({k: _clean(v) for k, v in row.items()}, default=_json_default,
                      indent=1).encode()
    atomic_write(runs / f"{row['run_id']}.json", data)
    rows[row["run_id"]] = _parse_row(data)  # exactly what reading the file back gives
    df = runs_table(rows)
    atomic_write(out / "runs.csv",
                 df.drop(columns=["traceback"], errors="ignore").to_csv(index=False).encode())


def load_trace(out: Path, run_id: str) -> dict[str, np.ndarray] | None:
    """The stored trace of run ``run_id`` under ``out``, or None if there is none."""
    p = Path(out) / "runs" / f"{run_id}.npz"
    if not p.exists():
        return None
    with np.load(p) as z:
        return {k: z[k] for k in z.files}
