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

from mpcbench.bench.targets import verdict
from mpcbench.study.storage import RunsIndex, store_result

__all__ = ["SIZES", "bench_large_store", "bench_store", "bench_study_scale", "tiny_study"]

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
    last = ""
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
            last = (f"{verdict(now, TARGET)}: {1e3 * now:.2f} ms per run at {n:,} records "
                    f"(target <= {1e3 * TARGET:g} ms)")
    return "\n".join([*lines, "", last])


#: a study of tiny runs (the standalone SMC, 0.05 s of flight with sensor noise, so one run
#: per seed and scenario): the runner's own cost per run dominates
_TINY_HEAD = """
[study]
name = "tiny"
duration = 0.05
seeds = {seeds}

[[controllers]]
type = "smc"
presets = ["tuned"]

[[tables]]
name = "t"
metrics = ["rmse_z"]
"""


def tiny_study(scenarios: int, seeds: int) -> str:
    """The text of a study of ``scenarios x seeds`` tiny runs (hovers at distinct heights)."""
    return _TINY_HEAD.format(seeds=list(range(seeds))) + "".join(
        f"\n[[scenarios]]\nname = \"h{i:03d}\"\nreference = {{ name = \"hover\", position = "
        f"[0.0, 0.0, {0.2 + 0.01 * i:.2f}] }}\nsensors = {{ position = 0.01 }}\n"
        for i in range(scenarios))


#: the issue's bound on the difference of the time per run between the two study sizes
SCALE_TOLERANCE = 0.30


def bench_study_scale(seeds: tuple[int, int] = (100, 1000), workers: int = 2) -> str:
    """The wall time per run of a study of ``3 x seeds[0]`` tiny runs against one of
    ``3 x seeds[1]`` (the local executor, ``workers`` processes, the tables and figures of the
    report excluded: what grows with the study is the runner's per-run store work), in one run
    of the command; PASS when the larger study's time per run is within 30 % of the smaller's."""
    from mpcbench.study.parse import parse_study
    from mpcbench.study.runner import run_study

    per_run = {}
    lines = ["# bench store --study: the runner's time per run against the study's size", "",
             "Steady: the time between the results of the first tenth of the runs and the last, "
             "per run (the pool's start and the warm-ups, a fixed cost per study, left out); "
             "whole: the study's wall time per run.", "",
             "| runs | wall (s) | whole, per run (ms) | steady, per run (ms) |",
             "|---|---|---|---|"]
    with tempfile.TemporaryDirectory(prefix="mpcbench-bench-scale-") as tmp:
        # one small study first: imports and numba cache loads out of both
        warm = parse_study(tiny_study(3, 4), "<tiny>")
        run_study(warm, Path(tmp) / "warm", workers=workers, progress=False)
        for n in seeds:
            study = parse_study(tiny_study(3, n), "<tiny>")
            stamps: list[float] = []

            def stamp(_result: dict, stamps: list[float] = stamps) -> None:
                stamps.append(time.perf_counter())

            t0 = time.perf_counter()
            table = run_study(study, Path(tmp) / f"s{n}", workers=workers, progress=False,
                              on_result=stamp)
            wall = time.perf_counter() - t0
            runs, first = len(table), len(stamps) // 10
            steady = (stamps[-1] - stamps[first]) / max(1, len(stamps) - 1 - first)
            per_run[runs] = steady
            lines.append(f"| {runs:,} | {wall:.1f} | {1e3 * wall / runs:.2f} | "
                         f"{1e3 * steady:.2f} |")
    small, large = (per_run[k] for k in sorted(per_run))
    ratio = large / small
    mark = verdict(abs(ratio - 1.0), SCALE_TOLERANCE)
    return "\n".join([*lines, "", f"{mark}: {ratio:.3g}x the steady time per run at "
                       f"{max(per_run):,} runs against {min(per_run):,} (target: within "
                       f"{100 * SCALE_TOLERANCE:g} %)"])


def bench_large_store(runs: int = 100_000, workers: int = 2) -> str:
    """A study of ``runs`` tiny runs (100 scenarios x ``runs / 100`` seeds) stored, then what a
    user does with the store, each as the command line does it (a new process, timed from
    start to exit): ``run`` itself, ``report``, ``run --resume`` with nothing left to run (the
    store read and checked, the report rewritten) and ``frontier``. Workable: each of the
    three readers within minutes."""
    import subprocess
    import sys

    seeds = max(1, runs // 100)
    lines = [f"# bench store --large: a study of {100 * seeds:,} stored runs", "",
             "| command | wall (s) | exit |", "|---|---|---|"]
    with tempfile.TemporaryDirectory(prefix="mpcbench-bench-large-") as tmp:
        study = Path(tmp) / "large.toml"
        study.write_text(tiny_study(100, seeds))
        out = str(Path(tmp) / "out")
        cap = str(100 * seeds)
        for label, args in (
                ("run", ["run", str(study), "--max-runs", cap, "--workers", str(workers),
                         "--quiet", "--out", out]),
                ("report", ["report", out]),
                ("run --resume (nothing to run)", ["run", str(study), "--max-runs", cap,
                                                    "--resume", "--quiet", "--out", out]),
                ("frontier", ["frontier", out])):
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "mpcbench.cli", *args],
                                  capture_output=True, text=True)
            lines.append(f"| {label} | {time.perf_counter() - t0:.1f} | {done.returncode} |")
    return "\n".join(lines)
