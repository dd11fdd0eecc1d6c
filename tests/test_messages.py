"""What the commands say: benchmark verdicts (PASS or MISS, mpcbench.bench.targets), changes
as ratios where the base is near zero, and the end-of-run summary."""

from __future__ import annotations

import math

import pandas as pd

from mpcbench.bench.nmpc import format_table
from mpcbench.bench.targets import marked, verdict


def test_a_verdict_compares_with_its_target_either_way_and_nan_misses():
    assert verdict(0.9, 1.0) == "PASS" and verdict(1.1, 1.0) == "MISS"
    assert verdict(2.0, 1.8, at_most=False) == "PASS" and verdict(1.7, 1.8, at_most=False) == "MISS"
    assert verdict(math.nan, 1.0) == "MISS" and verdict(math.inf, 1.0, at_most=False) == "MISS"
    assert marked("x 3 us (target <= 5 us)", 3.0, 5.0) == "PASS x 3 us (target <= 5 us)"


def test_bench_nmpc_marks_the_rti_targets():
    from mpcbench.bench.nmpc import TABLE_COLUMNS

    row = dict.fromkeys(TABLE_COLUMNS, 1.0)
    df = pd.DataFrame([{**row, "median_ms": 0.25, "rmse_ratio": 1.0},
                       {**row, "median_ms": 13.0, "rmse_ratio": 1.0}], index=["rti", "ipopt"])
    lines = format_table(df).splitlines()[-2:]
    assert lines[0].startswith("PASS rti median 0.25 ms") and lines[1].startswith("PASS rti RMSE")
    df.loc["rti", "median_ms"] = 0.9
    assert format_table(df).splitlines()[-2].startswith("MISS rti median 0.9 ms")


def test_a_change_against_a_base_near_zero_is_a_ratio_not_a_percentage():
    from mpcbench.study.report import _pct

    assert _pct(0.06) == "+6 %" and _pct(-0.03) == "-3 %" and _pct(4.99) == "+499 %"
    assert _pct(348.18) == "349x" and _pct(31318606905.33) == "3.1e+10x"
    assert _pct(-0.95) == "0.05x" and _pct(math.nan) == "-"


def test_run_ends_with_a_short_summary_that_separates_divergence_from_failure(tmp_path):
    from mpcbench.cli import run_summary

    runs = pd.DataFrame({"status": ["completed"] * 5 + ["diverged"] * 2 + ["crashed", "error"]})
    text = run_summary(runs, 12.34, tmp_path)
    first, second = text.splitlines()
    assert first == ("9 runs in 12.3 s: 5 completed, 2 diverged (the controller lost the "
                     "plant), failed or stopped: 1 crashed, 1 error")
    assert f"{tmp_path}/summary.md" in second
    clean = run_summary(pd.DataFrame({"status": ["completed"]}), 1.0, tmp_path)
    assert "failed or stopped: none" in clean
    bare = run_summary(pd.DataFrame({"status": ["completed"]}), 1.0, tmp_path, figures=False)
    assert f"no figures (mpcbench report {tmp_path} draws them)" in bare and "figures/" not in bare


def test_bench_nmpc_says_which_method_it_is_flying():
    from mpcbench.bench.nmpc import bench_nmpc

    lines: list[str] = []
    df = bench_nmpc(0.3, methods=("rti",), transient=0.0, progress=lines.append)
    assert lines == ["bench-nmpc: rti (1/1), 0.3 s of flight"] and list(df.index) == ["rti"]
