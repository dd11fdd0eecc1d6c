"""Every answer is checked by the problem's own violation, and failures keep their messages.

The QP type refuses problems no backend should receive (rows that can never hold, entries
that are not real numbers, an indefinite H); the cascade logs the QP's own violation of the
backend's point at every step for every backend and the NMPC controller the NLP's own; a
usable point that violates its QP by more than ``VIOLATION_TOL`` is not applied by the
cascade and counted by the metric ``solver_failures``; the simulator keeps the first distinct
failure messages of a run and the study report lists them. No test depends on wall-clock
thresholds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.sparse as sp
from test_backends import USABLE_BUT_VIOLATING

import mpcbench
import mpcbench.core.qp as qp_module
from mpcbench import Backend, Kind, ProblemError, RawSolution, Status
from mpcbench.backends.registry import solver_class
from mpcbench.control.cascade import MPCSMC, mpc_qp
from mpcbench.control.mpc import MPCSettings, QPBuilder
from mpcbench.control.registry import controller_type
from mpcbench.core.problems import infeasible_qp
from mpcbench.core.qp import VIOLATION_TOL
from mpcbench.model.references import Helix, Hover
from mpcbench.simulation.metrics import compute_metrics
from mpcbench.simulation.simulate import MAX_FAILURE_MESSAGES, simulate
from mpcbench.study.parse import parse_study
from mpcbench.study.report import write_report

EXACT = [n for n in mpcbench.available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
I2 = np.eye(2)
BASE = {"H": I2, "g": [0.0, 0.0], "A": I2, "lb": [0.0, 0.0], "ub": [1.0, 1.0]}


@pytest.mark.bad_input
# ------------------------------------------------------------------ what a QP refuses
@pytest.mark.parametrize("lb, ub, name", [
    ([np.inf, 0.0], [np.inf, 1.0], r"lb\[0\] = \+inf"),
    ([0.0, -np.inf], [1.0, -np.inf], r"ub\[1\] = -inf"),
])
def test_a_row_that_can_never_hold_is_refused(lb, ub, name):
    with pytest.raises(ProblemError, match=name):
        mpcbench.QP(I2, [0.0, 0.0], I2, lb, ub)
    with pytest.raises(ProblemError, match=name):
        mpcbench.QP(sp.csc_matrix(I2), [0.0, 0.0], sp.csc_matrix(I2), lb, ub)


@pytest.mark.bad_input
@pytest.mark.parametrize("change, needle", [
    ({"H": np.ones((2, 3))}, r"H must have shape \(2, 2\) \(n = len\(g\) = 2\), got \(2, 3\)"),
    ({"H": np.ones(2)}, r"H must be a 2-D array"),
    ({"H": np.array([[1.0, 0.5], [0.0, 1.0]])}, r"H must be symmetric"),
    ({"H": np.array([[np.nan, 0.0], [0.0, 1.0]])}, r"H must be finite"),
    ({"H": sp.csc_matrix(np.array([[np.inf, 0.0], [0.0, 1.0]]))}, r"H must be finite"),
    ({"H": None}, r"H must be an array of real numbers, got None"),
    ({"g": [0.0, 0.0, 0.0]}, r"H must have shape \(3, 3\) \(n = len\(g\) = 3\), got \(2, 2\)"),
    ({"g": [np.nan, 0.0]}, r"g must be finite"),
    ({"g": np.zeros((2, 2))}, r"g must be a vector"),
    ({"g": None}, r"g must be an array of real numbers, got None"),
    ({"A": np.ones((2, 3))}, r"A must have 2 columns \(n = len\(g\)\), got shape \(2, 3\)"),
    ({"A": np.array([[np.nan, 1.0], [0.0, 1.0]])}, r"A must be finite"),
    ({"lb": [0.0, 0.0, 0.0]}, r"lb must have shape \(2,\)"),
    ({"ub": [1.0]}, r"ub must have shape \(2,\)"),
    ({"lb": [2.0, 0.0]}, r"lb must be <= ub, but lb\[0\] = 2 > ub\[0\] = 1"),
    ({"lb": [np.nan, 0.0]}, r"lb must not contain NaN"),
    ({"A": None}, r"lb/ub given without A"),
    ({"offset": math.inf}, r"offset must be finite"),
    ({"offset": math.nan}, r"offset must be finite"),
], ids=["H-shape", "H-1d", "H-asymmetric", "H-nan", "H-sparse-inf", "H-none", "g-length", "g-nan",
        "g-matrix", "g-none", "A-columns", "A-nan", "lb-length", "ub-length", "lb-above-ub",
        "lb-nan", "bounds-without-A", "offset-inf", "offset-nan"])
def test_malformed_qp_input_is_refused_naming_the_array(change, needle):
    with pytest.raises(ProblemError, match=needle):
        mpcbench.QP(**{**BASE, **change})


def test_free_and_one_sided_rows_are_still_accepted():
    qp = mpcbench.QP(I2, [0.0, 0.0], I2, [-np.inf, 0.0], [np.inf, np.inf])
    assert qp.m == 2 and qp.violation(np.array([5.0, 0.0])) == 0.0


@pytest.mark.bad_input
@pytest.mark.parametrize("field, make", [
    ("H", lambda a: {"H": a * (1 + 0j)}),
    ("g", lambda a: {"g": [1j, 0.0]}),
    ("A", lambda a: {"A": a * 1j}),
    ("A", lambda a: {"A": sp.csc_matrix(a * 1j)}),
    ("lb", lambda a: {"lb": np.array([0.0, 0.0]) + 0j}),
    ("ub", lambda a: {"ub": [1.0 + 0j, 1.0]}),
])
def test_complex_entries_are_refused_not_cast(field, make):
    args = BASE | make(I2)
    with pytest.raises(ProblemError, match=rf"^{field} must .*(complex|real entries)"):
        mpcbench.QP(**args)


@pytest.mark.bad_input
@pytest.mark.parametrize("field, value", [
    ("g", ["1", "2"]), ("g", "12"), ("H", [["1", "0"], ["0", "1"]]), ("lb", ["0", "0"]),
    ("ub", np.array([b"1", b"1"])), ("A", [["1", "0"], ["0", "1"]]),
])
def test_strings_are_refused_not_parsed(field, value):
    args = BASE | {field: value}
    with pytest.raises(ProblemError, match=rf"^{field} must be an array of real numbers"):
        mpcbench.QP(**args)


@pytest.mark.bad_input
@pytest.mark.parametrize("field, value", [
    ("H", [[1.0, 0.0], [0.0]]), ("A", [[1.0, 0.0], [1.0]]), ("g", [1.0, [2.0, 3.0]]),
    ("lb", [0.0, [0.0]]), ("g", np.array([1.0, None], dtype=object)),
])
def test_ragged_and_object_arrays_are_refused(field, value):
    args = BASE | {field: value}
    with pytest.raises(ProblemError, match=rf"^{field} must be a"):
        mpcbench.QP(**args)


@pytest.mark.bad_input
@pytest.mark.parametrize("offset", ["1.0", 1j])
def test_an_offset_that_is_not_a_real_number_is_refused(offset):
    with pytest.raises(ProblemError, match="offset must be a real number"):
        mpcbench.QP(I2, [0.0, 0.0], offset=offset)


def test_integer_and_list_input_is_still_converted():
    qp = mpcbench.QP([[2, 0], [0, 2]], [1, 1], [[1, 0]], [0], [1], offset=np.float32(0.5))
    assert qp.H.dtype == qp.g.dtype == qp.A.dtype == qp.lb.dtype == np.float64
    assert qp.offset == 0.5


@pytest.mark.bad_input
@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
@pytest.mark.parametrize("eigenvalues", [(1.0, -1.0), (4.0, -1e-3), (1.0, 2.0, -5.0)])
def test_an_indefinite_H_is_refused(eigenvalues, sparse):
    n = len(eigenvalues)
    Q = np.linalg.qr(np.random.default_rng(0).standard_normal((n, n)))[0]
    H = Q @ np.diag(eigenvalues) @ Q.T
    H = 0.5 * (H + H.T)
    with pytest.raises(ProblemError, match=r"H must be positive semi-definite.*smallest eigen"):
        mpcbench.QP(sp.csc_matrix(H) if sparse else H, np.zeros(n))


@pytest.mark.parametrize("H", [np.zeros((3, 3)), np.diag([1.0, 0.0, 2.0]),
                               np.diag([1.0, 1.0, -1e-10]), np.ones((3, 3))],
                         ids=["zero", "singular", "within-tolerance", "rank-one"])
def test_a_positive_semi_definite_H_is_accepted(H):
    assert mpcbench.QP(H, np.ones(3)).n == 3
    assert mpcbench.QP(sp.csc_matrix(H), np.ones(3)).n == 3


def test_the_mpc_qps_are_convex_and_the_trusted_path_skips_every_check(monkeypatch):
    calls = []
    check = qp_module._check_convex
    monkeypatch.setattr(qp_module, "_check_convex", lambda H, n: calls.append(n) or check(H, n))
    for preset in ("seed", "tuned"):
        mpc_qp(np.zeros(12), Helix(), 0.0, preset=preset)  # validating constructor: convex
    assert calls == [30, 30]
    builder = QPBuilder(MPCSettings.tuned(), validate=False)
    qps = [builder.build(np.full(6, 0.1 * k), np.zeros(6), np.zeros(6), np.ones(6))
           for k in range(4)]
    assert len(calls) == 3  # the first QP of the builder only
    assert all(q.A is qps[0].A for q in qps)


# ---------------------------------------------- conformance: no usable violating point
def _ill_conditioned(seed: int, n: int = 10, m: int = 20) -> mpcbench.QP:
    """Normalised rows, a feasible box around A x0; eigenvalues of H from 1e-9 to 1e3."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    H = Q @ np.diag(10.0 ** np.linspace(-9.0, 3.0, n)) @ Q.T
    A = rng.standard_normal((m, n))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    r = A @ rng.uniform(-1.0, 1.0, n)
    w = rng.uniform(0.0, 0.5, m)
    return mpcbench.QP(0.5 * (H + H.T), rng.standard_normal(n) * 1e6, A, r - w, r + w)


CASES = {
    "ill-conditioned": lambda: [_ill_conditioned(s) for s in (12, 13, 26, 27)],
    "infeasible": lambda: [infeasible_qp(np.random.default_rng(s), sparse=sparse)
                           for s in range(4) for sparse in (False, True)],
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", EXACT)
def test_a_usable_status_comes_with_a_feasible_point(name, case):
    """What the cascade would apply (``result.ok``) satisfies the QP to VIOLATION_TOL; a backend
    that cannot solve a QP says so with a status that has no solution."""
    lies = []
    for i, qp in enumerate(CASES[case]()):
        r = mpcbench.get_solver(name).solve(qp)
        if r.ok and not r.violation <= VIOLATION_TOL:
            lies.append(f"#{i}: {r.status.value} with violation {r.violation:.3g} "
                        f"({r.extras.get('raw_status')})")
    if lies and (name, case) in USABLE_BUT_VIOLATING:
        pytest.xfail(f"known: {USABLE_BUT_VIOLATING[name, case]}; now: {'; '.join(lies)}")
    assert not lies, lies


# ------------------------------------------------------ backends that lie or fail
class _Wrapped(Backend):
    """DAQP's answer, altered by ``alter(x) -> RawSolution``."""

    kind = Kind.EXACT_QP

    def __init__(self, alter):
        super().__init__()
        self.inner = mpcbench.get_solver("daqp")
        self.alter = alter

    def reset(self):
        self.inner.reset()

    def _solve(self, qp, warm_start):
        return self.alter(self.inner.solve(qp, warm_start=warm_start).x)


def _bump(x, by):
    """``x`` with the second move's first increment ``by`` beyond its bound (1.0): that row is
    violated by ``by``, and the applied first move is the honest one."""
    y = x.copy()
    y[6] = 1.0 + by
    return y


def _fly(backend, duration=0.3):
    ctrl = MPCSMC(backend, MPCSettings.tuned())
    log = simulate(ctrl, Hover(position=(0.5, 0.0, 1.0)), duration=duration)
    return log, compute_metrics(log)


@pytest.mark.fault
@pytest.mark.parametrize("status", [Status.OPTIMAL, Status.ITERATION_LIMIT, Status.INACCURATE])
def test_a_usable_status_with_a_violating_point_is_a_failure_and_not_applied(status):
    log, m = _fly(_Wrapped(lambda x: RawSolution(_bump(x, 0.01), status,
                                                 extras={"raw_status": "ok"})))
    steps = log.outer_t.size
    v = log.info["violation"]
    assert v.shape == (steps,) and np.allclose(v, 0.01)
    assert np.all(log.info["fallback"] == 1.0)  # the previous command held, as on a failure
    assert m["solver_failures"] == steps
    # a claim of optimality that the point's certificate refutes reads inaccurate, with the claim
    said = "inaccurate (claimed optimal)" if status is Status.OPTIMAL else status.value
    assert log.failure_messages == [
        f"{steps} x {said} with a point violating the QP by more than 0.001"]

@pytest.mark.fault

def test_a_point_far_outside_the_bounds_claimed_optimal_is_not_flown():
    log, m = _fly(_Wrapped(lambda x: RawSolution(x + 1e3, Status.OPTIMAL)), duration=2.0)
    assert log.status.value == "completed" and log.outer_t.size == 200
    assert np.min(log.info["violation"]) > 999.0
    assert m["solver_failures"] == 200.0 and m["fallback_mean"] == 1.0
    assert np.abs(log.state[:, :3]).max() < 0.1  # the zero command held: nothing 1e3 m/s off


def test_an_honest_backend_logs_its_violation_at_every_step_and_no_failure():
    log, m = _fly(mpcbench.get_solver("daqp"))
    v = log.info["violation"]
    assert v.shape == log.outer_t.shape and np.all(v <= 1e-9)
    assert m["solver_failures"] == 0.0 and log.failure_messages == []
    assert m["violation_max"] == float(v.max())


def test_a_violation_within_the_tolerance_is_no_failure():
    log, m = _fly(_Wrapped(lambda x: RawSolution(_bump(x, 1e-5), Status.OPTIMAL)))
    assert np.allclose(log.info["violation"], 1e-5)
    assert m["solver_failures"] == 0.0 and m["fallback_mean"] == 0.0


def test_the_per_step_violations_are_declared():
    names = {t: {i.name for i in controller_type(t).step_info} for t in ("mpc-smc", "nmpc")}
    assert "violation" in names["mpc-smc"] and "nlp_violation" in names["nmpc"]
    assert "violation" not in names["nmpc"]  # an NLP's defects are not the QP's rule


def test_the_nmpc_logs_the_violation_of_its_problem_but_does_not_count_it():
    ctrl = mpcbench.make_nmpc("rti", horizon=8)
    results = []
    step = ctrl.step

    def spy(t, state, reference):
        cmd = step(t, state, reference)
        results.append(cmd.solve)
        return cmd

    ctrl.step = spy
    log = simulate(ctrl, Hover(position=(0.3, 0.0, 1.0)), duration=0.5)
    v = log.info["nlp_violation"]
    assert v.size == log.outer_t.size == len(results)
    assert all(r.ok for r in results)
    np.testing.assert_array_equal(v, [r.violation for r in results])
    assert compute_metrics(log)["solver_failures"] == 0.0


# ----------------------------------------------------------------- failure messages
class _Raises(Backend):
    kind = Kind.EXACT_QP

    def __init__(self, message=lambda k: "solver exploded"):
        super().__init__()
        self.message, self.calls = message, 0

    def _solve(self, qp, warm_start):
        self.calls += 1
        raise RuntimeError(self.message(self.calls))

@pytest.mark.fault

def test_a_backend_that_always_raises_leaves_its_message_and_count():
    log, m = _fly(_Raises(), duration=2.5)
    assert m["solver_failures"] == 250.0
    assert log.failure_messages == ["250 x RuntimeError: solver exploded"]


def test_only_the_first_distinct_messages_are_kept_with_their_counts():
    log, m = _fly(_Raises(lambda k: f"failure {min(k, 8)}"), duration=0.2)
    assert m["solver_failures"] == 20.0
    assert len(log.failure_messages) == MAX_FAILURE_MESSAGES == 5
    assert log.failure_messages == [f"1 x RuntimeError: failure {k}" for k in range(1, 6)]


@pytest.mark.parametrize("extras, expected", [
    ({"error": "ValueError: bad", "raw_status": "x"}, "ValueError: bad"),
    ({"raw_status": "primal  infeasible\n(detected)"}, "primal infeasible (detected)"),
    ({}, "infeasible"),
])
def test_a_message_is_the_error_else_the_raw_status_else_the_status(extras, expected):
    log, _ = _fly(_Wrapped(lambda x: RawSolution(None, Status.INFEASIBLE, extras=dict(extras))),
                  duration=0.1)
    assert log.failure_messages == [f"10 x {expected}"]


def _write_study(out, records):
    study = parse_study('[study]\nname = "msgs"\nduration = 1.0\n[[controllers]]\n'
                        'type = "mpc-smc"\nbackends = ["daqp"]\n[[scenarios]]\nname = "hover"\n'
                        'reference = "hover"\n[[tables]]\nname = "t"\n'
                        'metrics = ["solver_failures"]\n')
    (out / "runs").mkdir(parents=True)
    for r in records:
        row = {"controller": "mpc-smc", "preset": "tuned", "backend": "daqp", "scenario": "hover",
               "seed": 0, "status": "completed", "reason": "", "rmse_x": 0.1, "rmse_y": 0.1,
               "rmse_z": 0.1, "max_position_error": 0.2, **r}
        (out / "runs" / f"{r['run_id']}.json").write_text(json.dumps(row))
    return study


def test_the_report_lists_the_failure_messages_of_the_runs_that_have_any(tmp_path):
    study = _write_study(tmp_path, [
        {"run_id": "a", "solver_failures": 250.0,
         "failure_messages": ["249 x RuntimeError: solver exploded", "1 x error | bad"]},
        {"run_id": "b", "solver_failures": 0.0, "failure_messages": []},
        {"run_id": "c", "solver_failures": 0.0},  # a record written before the key existed
        {"run_id": "d", "solver_failures": None, "failure_messages": []},
    ])
    summary = write_report(tmp_path, study, figures=False)
    text = (tmp_path / "summary.md").read_text()
    section = text.split("## Solver failure messages", 1)[1]
    assert "| a | 250 | 249 x RuntimeError: solver exploded; 1 x error / bad |" in section
    assert "| b |" not in section and "| c |" not in section and "| d |" not in section
    assert "failure_messages" not in summary.columns


@pytest.mark.parametrize("records", [
    [{"run_id": "a", "solver_failures": 0.0}],
    [{"run_id": "a", "failure_messages": []}, {"run_id": "b", "solver_failures": None}],
], ids=["absent", "empty"])
def test_the_report_has_no_message_section_without_messages(tmp_path, records):
    write_report(tmp_path, _write_study(tmp_path, records), figures=False)
    assert "failure messages" not in (tmp_path / "summary.md").read_text()
