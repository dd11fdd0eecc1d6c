"""The thin DAQP path and the raw references of ``bench-qp`` (issue 12, item 5).

What must hold: the DAQP backend's answers are, bit for bit, those of the library driven the way
the backend drove it before its wrapper was thinned (bounds clipped to DAQP's 1e30, the warm
start's working set built by the original flag rule); the references ``bench-qp`` measures the
wrapper against really are the library's calls (``daqp.solve``, ``daqp.Model``); and the
overhead row reports both, in us and as ratios.
"""

from __future__ import annotations

import numpy as np
import pytest

import mpcbench
from mpcbench import Status, get_solver
from mpcbench.backends.registry import solver_class
from mpcbench.bench.raw_calls import PlainDAQP, make_plain, make_raw, measure_overhead

daqp = pytest.importorskip("daqp")


@pytest.fixture(scope="module")
def seed_sequence():
    from mpcbench.bench.qp import record_qps

    return record_qps(120, "seed")


@pytest.fixture(scope="module")
def seed_qps(seed_sequence):
    return seed_sequence.qps


def _old_sense_at(x, A, lb, ub, tol=1e-7):
    """The backend's flag rule as it was written before (the reference for the faster one)."""
    Ax = A @ x
    scale = tol * (1.0 + np.abs(Ax))
    sense = np.where(lb == ub, 5, 0).astype(np.intc)
    free = sense == 0
    at_ub = free & (np.abs(Ax - ub) <= scale)
    at_lb = free & ~at_ub & (np.abs(Ax - lb) <= scale)
    sense[at_ub] = 1
    sense[at_lb] = 3
    return sense


class _Direct:
    """daqp.Model driven as the backend did before: bounds clipped, same settings and updates."""

    def __init__(self, settings):
        self.settings, self.model = settings, None

    def solve(self, qp, warm_start=None):
        bu, bl = np.minimum(qp.ub, 1e30), np.maximum(qp.lb, -1e30)
        if self.model is None:
            self.model = daqp.Model()
            self.model.settings = self.settings
            sense = np.where(qp.lb == qp.ub, 5, 0).astype(np.intc)
            self.model.setup(qp.H, qp.g, qp.A, bu, bl, sense, primal_start=warm_start)
        else:
            kw = {} if warm_start is None else {
                "sense": _old_sense_at(warm_start, qp.A, qp.lb, qp.ub)}
            self.model.update(H=qp.H, f=qp.g, bupper=bu, blower=bl, **kw)
        x, _, flag, info = self.model.solve()
        return x, flag, info["iterations"]


def _sequence_with_infinite_bounds(n=8, m=14, steps=40, seed=3):
    """Feasible QPs sharing one A whose rows are two-sided, one-sided, free and one equality."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    qps = []
    for _ in range(steps):
        M = rng.standard_normal((n, n))
        Ax0 = A @ rng.standard_normal(n)
        lb, ub = Ax0 - rng.uniform(0.0, 1.0, m), Ax0 + rng.uniform(0.0, 1.0, m)
        lb[[1, 5]], ub[[2, 6]] = -np.inf, np.inf
        lb[9], ub[9] = -np.inf, np.inf
        lb[3] = ub[3] = Ax0[3]
        qps.append(mpcbench.QP(M @ M.T + np.eye(n), rng.standard_normal(n), A, lb, ub))
    return qps


@pytest.mark.parametrize("mode", ["state", "warm start", "cold"])
@pytest.mark.parametrize("qps_name", ["seed", "infinite bounds"])
def test_daqp_answers_are_bit_identical_to_the_library_driven_as_before(mode, qps_name, seed_qps):
    qps = seed_qps if qps_name == "seed" else _sequence_with_infinite_bounds()
    backend = get_solver("daqp")
    direct = _Direct(backend._settings)
    x_prev = None
    for qp in qps:
        if mode == "cold":
            backend.reset()
            direct.model = None
        ws = None
        if mode == "warm start" and x_prev is not None:
            ws = np.concatenate([x_prev[6:], np.zeros(6)])
        r = backend.solve(qp, warm_start=ws)
        x, flag, iterations = direct.solve(qp, ws)
        assert flag in (1, 2) and r.status is Status.OPTIMAL and r.extras["raw_status"].endswith(
            f"({flag})")
        assert r.x.tobytes() == x.tobytes() and r.iterations == iterations
        x_prev = r.x


def test_the_warm_start_flags_are_those_of_the_original_rule():
    rng = np.random.default_rng(7)
    backend = get_solver("daqp")
    for _ in range(300):
        n, m = 5, 12
        A = rng.standard_normal((m, n))
        x = rng.standard_normal(n)
        Ax = A @ x
        gaps = [0.0, 1e-9, 1e-3, 1.0]  # on the side, within the tolerance, near, far
        lb, ub = Ax - rng.choice(gaps, m), Ax + rng.choice(gaps, m)
        lb[rng.random(m) < 0.2] = -np.inf
        ub[rng.random(m) < 0.2] = np.inf
        eq = rng.choice(m, rng.integers(0, 4), replace=False)
        lb[eq] = ub[eq] = Ax[eq]  # x is feasible, so the QP is
        qp = mpcbench.QP(np.eye(n), np.zeros(n), A, lb, ub)
        backend.reset()
        assert backend.solve(qp).ok  # sets up the workspace, whose flags the rule starts from
        assert np.array_equal(backend._sense_at(x, A, lb, ub), _old_sense_at(x, A, lb, ub))


def test_the_plain_reference_calls_daqp_solve_and_finds_the_backends_optimum(seed_qps, monkeypatch):
    calls = []
    original = daqp.solve

    def counting(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(daqp, "solve", counting)
    backend = get_solver("daqp")
    plain = make_plain("daqp", backend.options)
    assert isinstance(plain, PlainDAQP)
    for qp in seed_qps[:40]:
        x = plain.solve(qp)
        assert np.max(np.abs(x - backend.solve(qp).x)) <= 1e-9
    assert len(calls) == 40 and calls[0]["primal_tol"] == backend.options.primal_tol


def test_the_update_api_reference_gives_the_backends_answer(seed_qps):
    backend = get_solver("daqp")
    raw = make_raw("daqp", backend.options)
    for qp in seed_qps[:40]:
        assert raw.solve(qp).tobytes() == backend.solve(qp).x.tobytes()


def test_the_overhead_row_reports_the_wrapper_against_both_references(seed_qps):
    backend = get_solver("daqp")
    row = measure_overhead("daqp", backend, seed_qps[:30], repeats=2, warmup=5)
    assert row is not None and row["qps"] == 30 and row["repeats"] == 2
    for ref in ("update_api", "plain"):
        assert 0 < row[f"{ref}_us"] < np.inf
        assert row[f"wrapper_vs_{ref}_us"] == pytest.approx(row["mpcbench_us"] - row[f"{ref}_us"])
        assert row[f"ratio_vs_{ref}"] == pytest.approx(row["mpcbench_us"] / row[f"{ref}_us"])
        assert row[f"worst_pass_vs_{ref}_us"] >= row[f"wrapper_vs_{ref}_us"] - 1e-9  # of 2 passes
    osqp_row = measure_overhead("osqp", get_solver("osqp"), seed_qps[:10], repeats=1, warmup=2) \
        if solver_class("osqp").is_installed() else None
    if osqp_row is not None:  # no plain call measured for OSQP: its columns are absent
        assert "plain_us" not in osqp_row and osqp_row["update_api_us"] > 0
    assert measure_overhead("quadprog-none", backend, seed_qps[:5]) is None


def test_bench_qp_prints_the_wrapper_against_both_references_in_one_run(seed_sequence):
    from mpcbench.bench.qp import bench_qp, format_report

    table, overhead, steps = bench_qp(seed_sequence, ["daqp"])
    assert list(overhead["backend"]) == ["daqp"] and list(overhead.columns[-2:]) == [
        "target", "verdict"]
    assert overhead["verdict"].iloc[0] in ("PASS", "MISS")
    text = format_report(seed_sequence, table, overhead, steps)
    # every line stating a target says whether it was met
    targeted = [line for line in text.splitlines() if "(target" in line]
    assert len(targeted) == 2 and all(line.startswith(("PASS ", "MISS ")) for line in targeted)
    for column in ("update_api_us", "wrapper_vs_update_api_us", "ratio_vs_update_api", "plain_us",
                   "wrapper_vs_plain_us", "ratio_vs_plain"):
        assert column in text and np.isfinite(overhead[column].iloc[0])
