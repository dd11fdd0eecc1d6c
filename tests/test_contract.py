"""The backend contract of docs/backends.md where it concerns misbehaving backends and plugins:
every solver failure is a result, every broken plugin is isolated."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

import mpcbench
from mpcbench import Backend, BackendFamily, Kind, RawSolution, Status
from mpcbench.backends import registry

QP = mpcbench.QP(np.eye(2), [-1.0, -1.0], np.eye(2), [-1.0, -1.0], [1.0, 1.0])


class _Returns(Backend):
    name = "test-returns"
    kind = Kind.EXACT_QP
    answer: object = None

    def _solve(self, qp, warm_start):
        return self.answer


@pytest.mark.parametrize("answer, needle", [
    ("not a RawSolution", "_solve returned str"),
    (RawSolution(np.ones(2), "optimal"), "not a RawSolution with a Status"),  # type: ignore[arg-type]
    (RawSolution(None, Status.OPTIMAL), "status optimal without a point"),
    (RawSolution(np.ones(3), Status.OPTIMAL), "non-finite or mis-shaped point"),
    (RawSolution(np.array([1.0, np.nan]), Status.OPTIMAL), "non-finite or mis-shaped point"),
    (RawSolution(np.array([1.0, -np.inf]), Status.OPTIMAL), "non-finite or mis-shaped point"),
    (RawSolution(np.array([1e200, 0.0]), Status.OPTIMAL), "non-finite or mis-shaped point"),
    (RawSolution(np.ones((2, 2)), Status.OPTIMAL), "non-finite or mis-shaped point"),
    (RawSolution(np.array([1.0, np.nan], dtype=np.float32), Status.OPTIMAL), "non-finite"),
])
@pytest.mark.filterwarnings("ignore:overflow encountered in dot")  # the x'x of the 1e200 point
def test_a_malformed_answer_is_an_error_result_with_its_reason(answer, needle):
    backend = _Returns()
    backend.answer = answer
    result = backend.solve(QP)  # never raises
    assert result.status is Status.ERROR and not result.ok and result.x is None
    assert needle in result.extras["error"]
    assert np.isnan(result.cost) and result.violation == np.inf


@pytest.mark.parametrize("x", [[0.5, 1.0], np.array([[0.5], [1.0]]),
                               np.array([0.5, 1.0], np.float32), np.array([1, 2]),
                               np.array([0.5, 1.0]).astype(">f8")])
def test_an_answer_of_another_float_layout_is_converted_not_refused(x):
    backend = _Returns()
    backend.answer = RawSolution(x, Status.OPTIMAL, extras={"raw_status": "ok"})
    result = backend.solve(QP)
    assert result.ok and result.x.dtype == np.float64 and result.x.shape == (2,)
    assert np.array_equal(result.x, np.asarray(x, dtype=np.float64).reshape(-1))
    assert result.extras == {"raw_status": "ok"}


class _Raises(Backend):
    name = "test-raises"
    kind = Kind.EXACT_QP

    def _solve(self, qp, warm_start):
        raise ZeroDivisionError("inside the library")


def test_an_exception_inside_the_backend_is_a_failure_result_timed_whole():
    result = _Raises().solve(QP, warm_start=[0.0, 0.0])
    assert result.status is Status.ERROR and result.x is None and not result.ok
    assert result.extras == {"error": "ZeroDivisionError: inside the library"}
    assert result.setup_time == 0.0 and result.solve_time == result.wall_time > 0.0
    assert result.violation == np.inf


def test_the_violation_is_the_problems_own_computed_once_when_read(monkeypatch):
    backend = _Returns()
    backend.answer = RawSolution(np.array([2.0, 0.0]), Status.OPTIMAL)  # violates x0 <= 1 by 1
    calls = []
    result = backend.solve(QP)
    original = type(QP).violation
    monkeypatch.setattr(type(QP), "violation", lambda self, x: calls.append(1) or original(self, x))
    assert result.violation == 1.0 and result.violation == 1.0 and len(calls) == 1
    assert result.ok  # the status is the backend's claim; the cascade judges it by the violation


def test_a_backend_defined_outside_any_package_reports_no_version():
    assert _Returns.provider() is None and _Returns.version() == "-"


def _with_entry_point(monkeypatch, name: str, value: str) -> None:
    original = registry._entry_points()
    ep = importlib.metadata.EntryPoint(name=name, value=value, group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "_entry_points", lambda: {**original, name: ep})
    registry._load.cache_clear()


class FailingFamily(BackendFamily):
    prefix = "test-failing"
    kind = Kind.EXACT_QP

    def members(self):
        raise RuntimeError("cannot list")

    def backend_class(self, member):  # pragma: no cover - never reached
        raise AssertionError


@pytest.mark.parametrize("value, what", [
    ("math:pi", "must name a Backend subclass or a BackendFamily"),
    ("no_such_module_xyz:Thing", "ModuleNotFoundError"),
])
def test_an_entry_point_that_is_not_a_backend_is_listed_as_broken(monkeypatch, value, what):
    _with_entry_point(monkeypatch, "test-bogus", value)
    try:
        assert "test-bogus" not in mpcbench.available_solvers(installed_only=False)
        assert "osqp" in mpcbench.available_solvers()  # the rest of the registry still works
        row = next(r for r in mpcbench.solver_info() if r.name == "test-bogus")
        assert row.kind.startswith("broken:") and what in row.kind and not row.installed
        with pytest.raises(mpcbench.SolverNotInstalled, match="failed to load"):
            mpcbench.get_solver("test-bogus")
    finally:
        registry._load.cache_clear()


def test_a_family_that_fails_to_list_its_members_has_none(monkeypatch):
    _with_entry_point(monkeypatch, "test-failing", f"{__name__}:FailingFamily")
    try:
        assert not [n for n in mpcbench.available_solvers() if n.startswith("test-failing:")]
        assert any(r.name == "test-failing:<name>" for r in mpcbench.solver_info())
        with pytest.raises(mpcbench.SolverNotFound, match="has members none installed"):
            mpcbench.get_solver("test-failing:x")
    finally:
        registry._load.cache_clear()


def test_a_registered_backend_shadowing_an_entry_point_is_listed_once():
    class Shadow(_Returns):
        name = "osqp"

    registry.register("osqp", Shadow)
    try:
        rows = [r for r in mpcbench.solver_info() if r.name == "osqp"]
        assert len(rows) == 1 and rows[0].package == "test_contract"
        assert registry.solver_class("osqp") is Shadow
    finally:
        registry.unregister("osqp")
    assert registry.solver_class("osqp") is not Shadow


def test_the_nmpc_problem_scores_bad_points_as_the_problem_protocol_says():
    from mpcbench.control.nmpc import NMPCFormulation, NMPCOptions, reference_preview

    form = NMPCFormulation(NMPCOptions(horizon=3))
    x0 = np.zeros(12)
    prob = form.problem(x0, reference_preview(mpcbench.Hover(), 0.0, form, 0.0), np.full(4, 3.5))
    assert isinstance(prob, mpcbench.Problem)
    w = form.initial_guess(x0)
    assert np.isfinite(prob.cost(w)) and np.isfinite(prob.violation(w))
    for bad in (None, np.zeros(prob.n + 1), np.full(prob.n, np.nan)):
        assert np.isnan(prob.cost(bad)) and prob.violation(bad) == np.inf
