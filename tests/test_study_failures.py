"""A backend that raises, returns NaN or is too slow is recorded, and the study completes."""

import time

import numpy as np
import pandas as pd
import pytest

from mpcbench import Backend, Kind, RawSolution, Status
from mpcbench.backends.registry import register, unregister
from mpcbench.study.parse import parse_study
from mpcbench.study.runner import run_study

pytestmark = pytest.mark.fault


class Raising(Backend):
    name = "test-raising"
    kind = Kind.EXACT_QP

    def _solve(self, qp, warm_start):
        raise RuntimeError("solver exploded")


class ReturnsNaN(Backend):
    name = "test-nan"
    kind = Kind.EXACT_QP

    def _solve(self, qp, warm_start):
        return RawSolution(np.full(qp.n, np.nan), Status.OPTIMAL)


class Slow(Backend):
    name = "test-slow"
    kind = Kind.EXACT_QP

    def _solve(self, qp, warm_start):
        time.sleep(0.05)
        return RawSolution(np.zeros(qp.n), Status.OPTIMAL)


@pytest.fixture()
def bad_backends():
    for cls in (Raising, ReturnsNaN, Slow):
        register(cls.name, cls)
    yield
    for cls in (Raising, ReturnsNaN, Slow):
        unregister(cls.name)


STUDY = """
[study]
name = "failures"
duration = 1.0

[[controllers]]
type = "mpc-smc"
presets = ["tuned"]
backends = ["test-raising", "test-nan", "test-slow", "daqp"]

[[controllers]]
type = "smc"

[[scenarios]]
name = "hover"
reference = { name = "hover", position = [0.0, 0.0, 0.2] }

[[tables]]
name = "t"
metrics = ["rmse_z", "solver_failures", "fallback_mean"]
"""


def test_failing_backends_are_recorded_and_the_study_completes(tmp_path, bad_backends):
    study = parse_study(STUDY, tmp_path / "failures.toml")
    # backends registered in-process: the inline executor (worker processes do not see them)
    runs = run_study(study, tmp_path / "out", progress=False, executor="inline"
                     ).set_index("backend")
    assert len(runs) == 5
    # every solve failed: recorded per step, the cascade held its previous command and flew on
    for name in ("test-raising", "test-nan"):
        assert runs.loc[name, "solver_failures"] == pytest.approx(100)
        assert runs.loc[name, "fallback_mean"] == pytest.approx(1.0)
        assert runs.loc[name, "status"] in ("completed", "diverged")
    assert runs.loc["test-slow", "status"] == "completed"  # slow but no limit set
    assert runs.loc["test-slow", "deadline_miss_rate"] == pytest.approx(1.0)
    assert runs.loc["daqp", "status"] == "completed"
    assert runs.loc["daqp", "solver_failures"] == 0
    csv = pd.read_csv(tmp_path / "out" / "runs.csv")
    assert len(csv) == 5


def test_controller_construction_error_is_a_recorded_run(tmp_path, bad_backends, monkeypatch):
    import mpcbench.study.runner as runner

    def broken(spec, believed):
        raise ValueError("cannot build")

    monkeypatch.setattr(runner, "build_controller", broken)
    study = parse_study(STUDY, tmp_path / "failures.toml")
    runs = run_study(study, tmp_path / "out", progress=False, executor="inline")
    assert set(runs["status"]) == {"error"}
    assert runs["reason"].str.contains("cannot build").all()


def test_a_run_over_its_time_limit_is_recorded(tmp_path, bad_backends):
    text = STUDY.replace('name = "failures"\nduration = 1.0',
                         'name = "slow"\nduration = 5.0\ntime_limit = 0.5')
    text = text.replace('backends = ["test-raising", "test-nan", "test-slow", "daqp"]',
                        'backends = ["test-slow"]')
    runs = run_study(parse_study(text, tmp_path / "slow.toml"), tmp_path / "out", executor="inline",
                     progress=False).set_index("backend")
    assert runs.loc["test-slow", "status"] == "time_limit"
    assert "wall time" in runs.loc["test-slow", "reason"]
    assert runs.loc["test-slow", "t_end"] < 5.0
    assert runs.loc["-", "status"] == "completed"  # the other run of the study is unaffected
