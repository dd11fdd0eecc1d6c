"""Horizon scaling (issue 12, item 2): the open-loop bench, its fits, and the worker threads."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

from mpcbench.bench.horizon import (
    bench_horizon,
    crossovers,
    fit_exponents,
    format_horizon,
    plot_horizon,
)
from mpcbench.cli import main
from mpcbench.study.executors import THREAD_VARIABLES, worker_threads


def _synthetic(exponent_c=2.0, exponent_s=1.0):
    rows = []
    for Np in (5, 10, 20, 50, 100):
        for f, k, a in (("condensed", exponent_c, 1.0), ("sparse", exponent_s, 20.0)):
            rows.append({"backend": "x", "formulation": f, "nc": "Np", "Np": Np,
                         "step_median_us": a * Np ** k, "steps_done": 10, "status": "ok"})
    return pd.DataFrame(rows)


def test_the_growth_exponent_is_the_log_log_slope():
    fits = fit_exponents(_synthetic(2.0, 1.0)).set_index("formulation")
    assert fits.loc["condensed", "exponent"] == pytest.approx(2.0)
    assert fits.loc["sparse", "exponent"] == pytest.approx(1.0)
    assert (fits["largest_ok_Np"] == 100).all()


def test_too_few_horizons_give_no_exponent():
    df = _synthetic().query("Np <= 10")
    assert fit_exponents(df)["exponent"].isna().all()


def test_the_crossover_is_where_sparse_stays_faster():
    # condensed N^2, sparse 20 N: sparse faster from N = 50 on (20 N < N^2 for N > 20)
    cross = crossovers(_synthetic(2.0, 1.0))
    assert cross.loc[0, "sparse_faster_from_Np"] == 50
    never = crossovers(_synthetic(1.0, 1.0))  # sparse always 20x slower
    assert np.isnan(never.loc[0, "sparse_faster_from_Np"])


def test_bench_horizon_runs_every_configuration_and_records_the_budget():
    df = bench_horizon(["daqp", "hpipm"], horizons=(5, 10), steps=4, cap=30.0, workers=1)
    # per backend: N_c = 5 at N_p 5 and 10, N_c = N_p at 10 only (5 is the same), two forms
    assert len(df) == 2 * (2 * 2 + 2)
    assert (df["status"] == "ok").all(), df[["backend", "status"]]
    assert (df["steps_done"] == 4).all()
    sparse = df[df.formulation == "sparse"]
    assert (sparse["n"] == 6 * sparse["Nc"] + 12 * sparse["Np"]).all()
    cond = df[df.formulation == "condensed"]
    assert (cond["n"] == 6 * cond["Nc"]).all() and (df["qp_bytes"] > 0).all()
    text = format_horizon(df, fit_exponents(df), crossovers(df), steps=4, cap=30.0)
    assert "Growth exponents" in text and "hpipm" in text
    short = bench_horizon(["daqp"], horizons=(20, 50), steps=6, cap=1e-9, workers=1)
    first, later = short[short.Np == 20], short[short.Np == 50]
    assert (first["status"] == "time_limit").all() and (first["steps_done"] == 1).all()
    # a larger horizon after one over the budget: recorded with the reason, not run, not dropped
    assert len(later) == 4 and (later["steps_done"] == 0).all()
    assert later["status"].str.fullmatch(r"skipped: N_p = 20 did not finish \(time_limit\)").all()
    assert "n" not in later or later["n"].isna().all()
    assert list(short.Np) == [20, 20, 50, 50] * 2  # the fixed order of the jobs


def test_an_unknown_backend_is_recorded_not_dropped():
    df = bench_horizon(["daqp", "no-such-backend"], horizons=(5,), steps=2, cap=10.0, workers=1)
    bad = df[df.backend == "no-such-backend"]
    assert len(bad) == 2 and bad["status"].str.startswith("error").all()


def test_a_sweep_where_every_configuration_fails_is_still_summarised(tmp_path):
    """Every configuration failing (here: a backend that is not installed) leaves the fits, the
    crossovers, the tables and the figure standing on NaN, each failure recorded."""
    df = bench_horizon(["no-such-backend"], horizons=(5, 10), steps=2, cap=10.0, workers=1)
    assert len(df) == 6 and df["status"].str.match(r"error|skipped").all()
    fits, cross = fit_exponents(df), crossovers(df)
    assert len(fits) == 4 and fits["exponent"].isna().all()
    assert "no-such-backend" in format_horizon(df, fits, cross, steps=2, cap=10.0)
    plot_horizon(df, tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 0


def test_a_worker_over_the_memory_limit_is_recorded_as_memory():
    """A limit below what a worker needs at all (60 MB): every configuration's worker is ended
    by its watchdog and recorded as memory, the larger horizons skipped, nothing lost."""
    df = bench_horizon(["daqp"], horizons=(5, 10), steps=2, cap=10.0, workers=1,
                       memory_limit=60_000_000)
    assert len(df) == 6
    assert df["status"].str.match(r"memory: .*memory limit of 0\.06 GB|skipped: .*\(memory\)").all()
    assert df["status"].str.startswith("memory").any()


@pytest.mark.bad_input
@pytest.mark.parametrize("argv, needle", [
    (["bench-horizon", "--horizons", "5,x"], "comma-separated integers"),
    (["bench-horizon", "--horizons", "0"], "comma-separated integers"),
    (["bench-horizon", "--backends", "nope"], "nope"),
    (["bench-horizon", "--backends", ","], "--backends: expected comma-separated backend names"),
    (["bench-horizon", "--backends", "daqp,nmpc-ipopt"], "nmpc-ipopt is a nonlinear program"),
])
def test_bench_horizon_arguments_are_checked(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and needle in err[-1]


def test_worker_threads_set_and_restore_the_thread_variables(monkeypatch):
    for v in THREAD_VARIABLES:
        monkeypatch.delenv(v, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "7")  # the user's choice is kept
    with worker_threads(2):
        assert os.environ["OMP_NUM_THREADS"] == "7"
        n = str(max(1, (os.cpu_count() or 1) // 2))
        assert os.environ["OPENBLAS_NUM_THREADS"] == n == os.environ["MKL_NUM_THREADS"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "7"


def test_the_steps_toward_reality_figure_is_drawn(tmp_path):
    from mpcbench.study.figures import plot_by_scenario

    df = pd.DataFrame({"controller": ["smc"] * 3 + ["se3"] * 3, "preset": ["tuned"] * 3 + ["-"] * 3,
                       "backend": ["-"] * 6, "scenario": ["ideal", "lag", "noise"] * 2,
                       "rmse_norm": [1e-3, 2e-3, 5e-3, 1e-9, 0.0, 4e-3]})
    path = plot_by_scenario(df, "rmse_norm", ["ideal", "lag", "noise"], tmp_path / "f.png")
    assert path.exists() and path.stat().st_size > 1000


def test_a_warm_up_covers_the_controller_settings_too():
    """Another formulation runs other kernels: it gets its own untimed warm-up."""
    from mpcbench.study.parse import parse_study
    from mpcbench.study.runner import warm_key

    study = parse_study("""
[study]
name = "w"
duration = 1.0
[[controllers]]
type = "mpc-smc"
backends = ["riccati"]
sweep = { formulation = ["condensed", "sparse"], prediction_horizon = [5, 10] }
[[scenarios]]
name = "h"
reference = "helix"
[[tables]]
name = "t"
metrics = ["rmse_x"]
""")
    keys = {warm_key(r) for r in study.runs()}
    assert len(keys) == 2 and all(k[:3] == ("mpc-smc", "tuned", "riccati") for k in keys)
    # the warm-up flies each key at the smallest sizes, keeping the code-selecting settings
    from mpcbench.study.runner import _warm_spec

    warm = {tuple(sorted(_warm_spec(r).options.items())) for r in study.runs()}
    assert warm == {(("control_horizon", 5), ("formulation", f), ("prediction_horizon", 5))
                    for f in ("condensed", "sparse")}
