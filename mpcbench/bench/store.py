"""What storing a run costs the study's coordinator as the store grows (``mpcbench bench store``).

The coordinator (the runner's process) stores each finished run: its trace and its record, each
written to a temporary file, synced and renamed (:func:`mpcbench.study.storage.store_result`),
and the index ``runs.csv``. The record's cost does not depend on the store's size; the index's
does (a pandas table of every record). Before :class:`~mpcbench.study.storage.RunsIndex` the
index was rewritten after every run: 88 ms per run at 1,000 records, 4.5 s at 50,000. It is now
rewritten at most every ``max(2 s, 10 x its last write's time)``.

Measured here, per store size N (synthetic records of 60 numbers, a small trace, N records on
disk beside them): the record's cost (median over ``runs`` stores), one index write (the
records synced, then ``runs.csv``), and from
them the coordinator's cost per run when runs arrive back to back (the worst case: the index is
then written once per interval, so a run pays ``record x (1 + write / interval)``), against the
cost per run of rewriting the index after every run (``record + write``), as a ratio.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from mpcbench.study.storage import RunsIndex, store_result

__all__ = ["SIZES", "bench_store"]

#: the store sizes measured
SIZES = (1_000, 10_000, 100_000)
#: the coordinator's cost per run the issue asks for at 100,000 records (s)
TARGET = 5e-3
_METRICS = 60


def _row(i: int) -> dict:
    row: dict = {"run_id": f"mpc-smc.tuned.ssa_evaluations_{i}_.helix.s{i % 5}",
                 "controller": "mpc-smc", "preset": "tuned", "backend": "ssa",
                 "scenario": "helix", "seed": i % 5, "status": "completed", "reason": ""}
    rng = np.random.default_rng(i)
    row.update({f"metric_{k:02d}": float(v) for k, v in enumerate(rng.random(_METRICS))})
    return row


def _prefill(out: Path, n: int) -> dict[str, dict]:
    """``n`` records on disk (written plainly: this is the set-up, not what is measured)."""
    runs = out / "runs"
    runs.mkdir(parents=True)
    rows = {}
    for i in range(n):
        row = _row(i)
        (runs / f"{row['run_id']}.json").write_text(json.dumps(row))
        rows[row["run_id"]] = row
    return rows


class _NoIndex(RunsIndex):
    """The record alone (its index is measured apart)."""

    def update(self, force: bool = False) -> None:
        return None


def bench_store(sizes=SIZES, runs: int = 200) -> str:
    """The table described in the module doc, and the verdict against the target."""
    trace = {"t": np.linspace(0.0, 60.0, 600), "pos": np.zeros((600, 3), np.float32)}
    lines = ["# bench store: the coordinator's cost per stored run against the store's size",
             "",
             "| records | record (ms) | runs.csv write (s) | index interval (s) | per run now, "
             "back to back (ms) | per run before: index every run (ms) | before / now |",
             "|---|---|---|---|---|---|---|"]
    verdict = ""
    for n in sizes:
        with tempfile.TemporaryDirectory(prefix="mpcbench-bench-store-") as tmp:
            out = Path(tmp)
            rows = _prefill(out, n)
            index = _NoIndex(out, rows)
            times = []
            for k in range(runs):
                result = {"row": _row(n + k), "trace": trace}
                t0 = time.perf_counter()
                store_result(out, result, rows, index)
                times.append(time.perf_counter() - t0)
            record = float(np.median(times))
            t0 = time.perf_counter()
            RunsIndex(out, rows).update(force=True)  # the records synced, runs.csv written
            write = time.perf_counter() - t0
        interval = max(RunsIndex.MIN_INTERVAL, 10.0 * write)
        now = record * (1.0 + write / interval)
        before = record + write
        lines.append(f"| {n:,} | {1e3 * record:.2f} | {write:.3g} | {interval:.3g} | "
                     f"{1e3 * now:.2f} | {1e3 * before:.1f} | {before / now:.3g} |")
        if n == max(sizes):
            mark = "PASS" if now <= TARGET else "FAIL"
            verdict = (f"{mark}: {1e3 * now:.2f} ms per run at {n:,} records "
                       f"(target <= {1e3 * TARGET:g} ms)")
    return "\n".join([*lines, "", verdict])
