"""Fair comparisons: the invariance sets, the hold floor, equal budgets, SSA's two variants, and a
ranking that must survive a change that should not matter (issue 10)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mpcbench import Kind, Status, get_solver, make_mpc_smc, simulate
from mpcbench.bench.meta import bench_metaheuristics
from mpcbench.core.problems import synthetic_mpc_qps
from mpcbench.core.scoring import score
from mpcbench.core.transform import COORDINATES, Coordinates, variable_box
from mpcbench.errors import ParameterError, StudyError
from mpcbench.model.references import Helix
from mpcbench.study.parse import load_study


@pytest.fixture(scope="module")
def qps_and_optima():
    qps = synthetic_mpc_qps(8, seed=11)
    daqp = get_solver("daqp")
    return qps, [daqp.solve(q).x for q in qps]


# ----------------------------------------------------------------------------- the transforms
@pytest.mark.parametrize("kind", ["shifted", "rotated"])
def test_the_invariance_set_keeps_the_optimal_cost_and_moves_the_optimum(kind, qps_and_optima):
    qps, optima = qps_and_optima
    clarabel = get_solver("clarabel")
    rng = np.random.default_rng(0)
    for qp, x_star in zip(qps, optima, strict=True):
        c = Coordinates.make(kind, qp, seed=3)
        posed = c.pose(qp)
        # the same function and the same constraints, point by point
        for _ in range(3):
            y = rng.normal(size=qp.n)
            assert posed.cost(y) == pytest.approx(qp.cost(c.to_x(y)), rel=1e-10, abs=1e-8)
            assert posed.violation(y) == pytest.approx(qp.violation(c.to_x(y)), abs=1e-9)
        assert np.allclose(c.to_y(c.to_x(y)), y, atol=1e-12)
        # the same optimal cost; the optimum, mapped back, is the same point
        res = clarabel.solve(posed)
        assert res.status is Status.OPTIMAL
        assert res.cost == pytest.approx(qp.cost(x_star), rel=1e-6, abs=1e-6)
        assert np.abs(c.to_x(res.x) - x_star).max() < 1e-3
        # ... and it moved: the posed optimum is far from where the original one was
        lo, hi = variable_box(qp)
        half = 0.5 * (hi - lo)
        assert np.linalg.norm(c.to_y(x_star) - x_star) >= 0.5 * np.linalg.norm(0.5 * half) - 1e-9
        assert posed.cost(c.to_y(np.zeros(qp.n))) == pytest.approx(qp.cost(np.zeros(qp.n)))


def test_shifted_keeps_bounds_as_bounds_and_rotated_does_not(qps_and_optima):
    qp = qps_and_optima[0][0]
    shifted = Coordinates.make("shifted", qp).pose(qp)
    rotated = Coordinates.make("rotated", qp).pose(qp)
    lo, hi = variable_box(qp)
    lo_s, hi_s = variable_box(shifted)
    assert np.isfinite(lo_s).all() and np.allclose(hi_s - lo_s, hi - lo)
    assert not np.isfinite(variable_box(rotated)[0]).any()
    assert Coordinates.make("as-posed", qp).pose(qp) is qp
    assert COORDINATES == ("as-posed", "shifted", "rotated")


@pytest.mark.bad_input
def test_unknown_coordinates_refused(qps_and_optima):
    with pytest.raises(ParameterError, match="coordinates must be one of"):
        Coordinates.make("mirrored", qps_and_optima[0][0])


# ----------------------------------------------------------------------------- what it shows
def test_ga_and_pso_are_shift_invariant_ssa_is_not(qps_and_optima):
    """GA's and PSO's operators commute with a translation (same draws, same relative moves), so
    their cost gaps on the shifted set equal those as posed; SSA's producer rule contracts towards
    the origin, which the shift moves away from the optimum: its gap grows."""
    from mpcbench.bench.qp import record_qps

    seq = record_qps(600, "seed")  # the seed's QPs along the helix
    qps = [seq.qps[i] for i in np.linspace(100, 599, 8).astype(int)]
    df = bench_metaheuristics(qps, ("ssa", "ga", "pso", "hold"),
                              coordinates=("as-posed", "shifted"))
    for name in ("ga", "pso"):
        a, b = df.loc[(name, "as-posed"), "median_gap"], df.loc[(name, "shifted"), "median_gap"]
        assert b == pytest.approx(a, rel=1e-6)
    ssa_posed = df.loc[("ssa", "as-posed"), "median_gap"]
    assert df.loc[("ssa", "shifted"), "median_gap"] > 5 * ssa_posed  # measured: 12 times
    # the floor: hold's gap is the same in every coordinate system (it gets the QP as posed)
    assert df.loc[("hold", "as-posed"), "median_gap"] == df.loc[("hold", "shifted"), "median_gap"]
    assert (df.loc[("hold", "shifted"), ["median_hold_gap", "p95_hold_gap"]] == 1.0).all()


def test_hold_gap_is_one_at_the_hold_point_and_zero_at_the_optimum(qps_and_optima):
    for qp, x_star in zip(*qps_and_optima, strict=True):
        assert score(qp, np.zeros(qp.n), x_star, 6).hold_gap == pytest.approx(1.0)
        assert abs(score(qp, x_star, x_star, 6).hold_gap) < 1e-9


# ----------------------------------------------------------------------------- hold
def test_hold_returns_the_previous_command(qps_and_optima):
    hold = get_solver("hold")
    assert hold.kind is Kind.BASELINE and not hold.stochastic
    qp = qps_and_optima[0][0]
    res = hold.solve(qp, warm_start=np.ones(qp.n))
    assert res.status is Status.ITERATION_LIMIT and res.ok
    assert np.array_equal(res.x, np.zeros(qp.n)) and res.evaluations == 0


def test_hold_flies_in_the_cascade_and_ignores_the_coordinates():
    logs = [simulate(make_mpc_smc("tuned-attitude", "hold", score_against="daqp",
                                  coordinates=c), Helix(), duration=1.0)
            for c in ("as-posed", "rotated")]
    assert logs[0].status.value == "completed"
    assert np.array_equal(logs[0].state, logs[1].state)
    assert np.allclose(logs[0].info["hold_gap"][1:], 1.0)


# ----------------------------------------------------------------------------- the closed loop
def test_an_exact_backend_flies_the_same_trajectory_in_every_coordinate_system():
    ref = simulate(make_mpc_smc("tuned", "daqp"), Helix(), duration=2.0)
    for kind in ("shifted", "rotated"):
        log = simulate(make_mpc_smc("tuned", "daqp", coordinates=kind), Helix(), duration=2.0)
        assert log.status.value == "completed"
        assert np.abs(log.state[:, :3] - ref.state[:, :3]).max() < 1e-6
        assert np.nanmax(log.info["violation"]) < 1e-6


def test_study_scenarios_take_coordinates(tmp_path):
    text = """
[study]
name = "c"
duration = 1.0
[[controllers]]
type = "{ctype}"
{backends}
[[scenarios]]
name = "s"
reference = "helix"
coordinates = "{coords}"
[[tables]]
name = "t"
metrics = ["rmse_x"]
"""
    p = tmp_path / "c.toml"
    p.write_text(text.format(ctype="mpc-smc", backends='backends = ["daqp"]', coords="shifted"))
    study = load_study(p)
    assert study.runs()[0].scenario.coordinates == "shifted"
    p.write_text(text.format(ctype="mpc-smc", backends='backends = ["daqp"]', coords="flipped"))
    with pytest.raises(StudyError, match=r"scenarios\[0\]\.coordinates"):
        load_study(p)
    p.write_text(text.format(ctype="smc", backends="", coords="rotated"))
    with pytest.raises(StudyError, match="solves no QP"):
        load_study(p)


# ----------------------------------------------------------------------------- SSA's variants
def test_ssa_reference_variant_same_budget_reproducible_and_different(qps_and_optima):
    differ = 0
    for qp in synthetic_mpc_qps(6, seed=8, far_fraction=0.0):
        a = get_solver("ssa", variant="reference", seed=4)
        b = get_solver("ssa", variant="reference", seed=4)
        phased = get_solver("ssa", seed=4)
        ra, rb, rp = a.solve(qp), b.solve(qp), phased.solve(qp)
        assert ra.evaluations == rp.evaluations == 1120
        assert np.array_equal(ra.x, rb.x) and ra.violation < 1e-3
        differ += not np.array_equal(ra.x, rp.x)
    assert differ >= 3


@pytest.mark.bad_input
def test_ssa_unknown_variant_refused():
    from mpcbench import OptionError

    with pytest.raises(OptionError, match="variant"):
        get_solver("ssa", variant="original")


# ----------------------------------------------------------------------------- the deadline mode
@pytest.mark.parametrize("name", ["ssa", "ga", "pso"])
def test_the_deadline_mode_stops_within_the_limit(name):
    from mpcbench.control.cascade import mpc_qp

    qp = mpc_qp(np.zeros(12), Helix(), preset="tuned")
    limit = 0.004
    backend = get_solver(name, evaluations=10_000_000, time_limit=limit)
    backend.solve(qp)  # compilation
    # a solve descheduled by a busy machine (as under pytest-xdist beside other tests, or on a
    # machine with fewer cores than processes) overruns in wall time whatever the code does: the
    # solves judged are those that kept the CPU, whose wall time is within 0.5 ms of this
    # thread's CPU time (on a loaded clean-clone run all of 5 consecutive solves overran)
    undisturbed, results = [], []
    while len(undisturbed) < 5 and len(results) < 1000:
        wall, cpu = time.perf_counter(), time.thread_time()
        r = backend.solve(qp)
        wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
        results.append(r)
        if wall - cpu < 5e-4:
            undisturbed.append(r)
    for r in results:  # a solve descheduled before its first generation may make none
        assert r.status is Status.TIME_LIMIT and r.ok
        assert 0 <= r.iterations < backend.options.iterations
        assert r.evaluations == backend.options.evaluations_for(r.iterations)
    assert undisturbed, "no solve kept the CPU in 1000 (4 s)"
    assert all(r.iterations > 0 for r in undisturbed)
    # stops at the limit, not long before nor after it: within three of its own iterations
    best = min(undisturbed, key=lambda r: r.wall_time)
    per_iteration = best.wall_time / best.iterations
    assert 0.5 * limit < best.wall_time < limit + max(1e-3, 3 * per_iteration)
    # without a limit the budget ends the search, as before
    assert get_solver(name).solve(qp).status is Status.ITERATION_LIMIT


@pytest.mark.bad_input
def test_time_limit_refused_where_it_cannot_hold():
    from mpcbench import OptionError

    with pytest.raises(OptionError, match="time_limit"):
        get_solver("ssa", time_limit=-1.0)
    if "mealpy:originalssa" in __import__("mpcbench").available_solvers():
        with pytest.raises(OptionError, match="not supported by the mealpy adapter"):
            get_solver("mealpy:originalssa", time_limit=0.01)


# ----------------------------------------------------------------------------- sweeps
_SWEEP_STUDY = """
[study]
name = "sw"
duration = 1.0
seeds = [0, 1]
[[controllers]]
type = "mpc-smc"
presets = ["tuned-attitude"]
backends = ["ssa", "daqp"]
{extra}
[[scenarios]]
name = "s"
reference = "helix"
[[tables]]
name = "t"
metrics = ["rmse_x"]
"""


def test_a_sweep_runs_each_backend_per_point_and_names_the_runs(tmp_path):
    p = tmp_path / "sw.toml"
    p.write_text(_SWEEP_STUDY.format(
        extra="sweep = { time_limit = [0.0, 0.005], use_nothing = [1] }"))
    with pytest.raises(StudyError, match=r"controllers\[0\]\.sweep "
                                         r"\(ssa\[time_limit=0,use_nothing=1\]\)"
                                         r".*no option 'use_nothing'"):
        load_study(p)
    p.write_text(_SWEEP_STUDY.format(extra="sweep = { time_limit = [0.0, 0.005] }")
                 .replace('"ssa", "daqp"', '"ssa", "osqp"'))
    runs = load_study(p).runs()
    labels = [r.key()["backend"] for r in runs]
    assert labels == ["ssa[time_limit=0]"] * 2 + ["ssa[time_limit=0.005]"] * 2 \
        + ["osqp[time_limit=0]", "osqp[time_limit=0.005]"]
    assert runs[2].run_id == "mpc-smc.tuned-attitude.ssa_time_limit_0.005_.s.s0"
    assert runs[2].backend == "ssa" and runs[2].options == {"time_limit": 0.005}


@pytest.mark.bad_input
@pytest.mark.parametrize("sweep,fragment", [
    ("sweep = { evaluations = [] }", "a non-empty array"),
    ("sweep = { evaluations = [110, 110] }", "distinct values"),
    ("sweep = [1, 2]", "a table of option name"),
    ("sweep = { evaluations = [[1]] }", "a non-empty array of numbers"),
    ("sweep = { evaluations = [5] }", "does not cover the initial population"),
])
def test_bad_sweeps_are_one_line_errors(tmp_path, sweep, fragment):
    p = tmp_path / "sw.toml"
    p.write_text(_SWEEP_STUDY.format(extra=sweep).replace('"ssa", "daqp"', '"ssa"'))
    with pytest.raises(StudyError, match=fragment) as exc:
        load_study(p)
    assert "\n" not in str(exc.value)


def test_entries_differing_only_in_options_are_told_to_sweep(tmp_path):
    p = tmp_path / "sw.toml"
    text = _SWEEP_STUDY.format(extra="").replace('"ssa", "daqp"', '"ssa"')
    text = text.replace("[[scenarios]]", '[[controllers]]\ntype = "mpc-smc"\npresets = '
                        '["tuned-attitude"]\nbackends = ["ssa"]\noptions = { ssa = { population = '
                        '10 } }\n\n[[scenarios]]', 1)
    p.write_text(text)
    with pytest.raises(StudyError, match="need a sweep"):
        load_study(p)


# ----------------------------------------------------------------------------- the frontier
def test_frontier_finds_the_smallest_budget_that_flies_every_seed(tmp_path):
    from mpcbench.study.frontier import frontier_table, smallest_budgets, write_frontier
    from mpcbench.study.runner import run_study

    p = tmp_path / "fr.toml"
    p.write_text(_SWEEP_STUDY.format(extra="sweep = { evaluations = [40, 1120] }")
                 .replace('"ssa", "daqp"', '"ssa"')
                 .replace("duration = 1.0", "duration = 0.5\ntraces = false"))
    out = tmp_path / "out"
    run_study(load_study(p), out, workers=1, progress=False)
    assert len(list((out / "runs").glob("*.json"))) == 4
    assert not list((out / "runs").glob("*.npz"))  # traces = false: records only
    table = frontier_table(out)
    assert set(table["label"]) == {"ssa[evaluations=40]", "ssa[evaluations=1120]"}
    assert set(table["evaluations"]) == {40, 1120} and set(table["population"]) == {20}
    small = smallest_budgets(table)
    assert len(small) == 1 and small.iloc[0]["smallest"] == 40  # 0.5 s: everything flies
    assert small.iloc[0]["under_Ts"]
    text = write_frontier(out, figures=True)
    assert "Smallest budget that flies every seed" in text
    assert (out / "frontier.csv").exists() and (out / "figures" / "frontier_tuned-attitude.png"
                                               ).exists()
