"""Studies of the systems of mpcbench.systems: the scenario's ``system`` key, its one-line
refusals, the runner's guarantees for a system's runs (records, resume, a failing or diverging
system recorded as such), and the commands ``systems`` and ``bench sim --system``."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import cli

from mpcbench.core.ocp import LinearOCP
from mpcbench.errors import StudyError
from mpcbench.study.parse import parse_study
from mpcbench.study.runner import run_study, spec_dict
from mpcbench.systems import System, register, unregister

STUDY = """
[study]
name = "sys"
duration = 2.0

[[controllers]]
type = "linear-mpc"
backends = ["daqp", "pso"]
options = {{ pso = {{ evaluations = 200 }} }}

[[controllers]]
type = "linear-mpc"
backends = ["clarabel"]
settings = {{ formulation = "sparse", horizon = 8 }}
{extra_controllers}
[[scenarios]]
name = "masses"
system = "masses"
duration = 5.0

[[scenarios]]
name = "cart"
system = {{ name = "cartpole", theta0 = 0.2 }}
duration = 1.0
{extra_scenarios}
[[tables]]
name = "t"
metrics = ["tracking_rmse", "stage_cost", "solver_failures", "certified_fraction",
           "cost_gap_median", "step_time_median", "displacement_max", "cart_rmse"]
"""


def _study(extra_controllers: str = "", extra_scenarios: str = "", **replace) -> str:
    text = STUDY.format(extra_controllers=extra_controllers, extra_scenarios=extra_scenarios)
    for a, b in replace.items():
        text = text.replace(a, b)
    return text


def test_a_systems_study_expands_only_the_pairs_a_type_flies():
    study = parse_study(_study(extra_controllers='\n[[controllers]]\ntype = "smc"\n',
                               extra_scenarios='\n[[scenarios]]\nname = "helix"\n'
                                               'reference = "helix"\n'), "s.toml")
    pairs = {(r.controller, r.scenario.name) for r in study.runs()}
    assert pairs == {("linear-mpc", "masses"), ("linear-mpc", "cart"), ("smc", "helix")}
    cart = next(r for r in study.runs() if r.scenario.name == "cart")
    assert cart.duration == 1.0 and cart.scenario.system_params == {"theta0": 0.2}
    d = spec_dict(cart)["scenario"]
    assert d["system"] == "cartpole" and d["duration"] == 1.0
    helix = next(r for r in study.runs() if r.scenario.name == "helix")
    assert "system" not in spec_dict(helix)["scenario"]  # a quadrotor run's identity is unchanged
    assert helix.duration == 2.0


@pytest.mark.bad_input
@pytest.mark.parametrize("replace, fragment", [
    ({'system = "masses"': 'system = "mases"'},
     "scenarios[0].system: unknown system 'mases' (did you mean 'masses'?)"),
    ({'system = "masses"': 'system = { name = "masses", spring = 2.0 }'},
     "scenarios[0].system: system 'masses': unknown parameter 'spring'"),
    ({'system = "masses"': 'system = "masses"\nreference = "helix"'},
     "scenarios[0].reference: expected no 'reference' in a scenario of the system 'masses'"),
    ({'system = "masses"': 'system = "masses"\nwindow = [0.0, 1.0]'},
     "scenarios[0].window: expected no 'window' in a scenario of the system 'masses'"),
    ({'system = "masses"': "system = 3"}, "scenarios[0].system: expected a name or a table"),
    ({"duration = 5.0": "duration = -1.0"}, "scenarios[0].duration"),
    ({'settings = { formulation = "sparse", horizon = 8 }':
      'settings = { formulation = "sparse", horizon = 0 }'}, "horizon must be an integer >= 1"),
    ({'backends = ["daqp", "pso"]': 'backends = ["pso"]\nsettings = { formulation = "sparse" }'},
     "formulation 'sparse' needs an exact QP backend"),
])
def test_bad_system_scenarios_are_one_line_errors(replace, fragment):
    with pytest.raises(StudyError) as exc:
        parse_study(_study(**replace), "s.toml")
    msg = str(exc.value)
    assert msg.startswith("s.toml: ") and fragment in msg and "\n" not in msg, msg


@pytest.mark.bad_input
def test_a_controller_type_that_flies_no_system_of_the_study_is_refused():
    text = _study(extra_controllers='\n[[controllers]]\ntype = "mpc-smc"\nbackends = ["daqp"]\n')
    with pytest.raises(StudyError, match=r"controllers\[2\].type: expected a controller type "
                                         r"that flies a system of the study's scenarios "
                                         r"\(cartpole, masses\); 'mpc-smc' flies the quadrotor"):
        parse_study(text, "s.toml")
    quad = ('[study]\nname = "q"\nduration = 1.0\n[[controllers]]\ntype = "linear-mpc"\n'
            'backends = ["daqp"]\n[[scenarios]]\nname = "h"\nreference = "helix"\n'
            '[[tables]]\nname = "t"\nmetrics = ["rmse_x"]\n')
    with pytest.raises(StudyError, match=r"'linear-mpc' flies the systems of mpcbench\.systems"):
        parse_study(quad, "q.toml")


class _WrongShapes(System):
    name = "wrong-shapes"
    state_names = ("a", "b")
    input_names = ("u",)

    def initial_state(self):
        return np.zeros(2)

    def input_bounds(self):
        return np.array([-1.0]), np.array([1.0])

    def plant_step(self, x, u, w):
        return x

    def linear_ocp(self, t, x, guess, horizon):
        return LinearOCP(np.eye(2), np.ones((2, 2)), x, np.eye(2), np.eye(2), horizon)


@pytest.mark.bad_input
def test_a_system_plugin_with_the_wrong_shapes_is_refused_before_anything_is_written(tmp_path):
    register("wrong-shapes", _WrongShapes)
    try:
        text = _study(**{'system = "masses"': 'system = "wrong-shapes"'})
        with pytest.raises(StudyError) as exc:
            parse_study(text, "s.toml")
        msg = str(exc.value)
        assert "scenarios[0].system: system class _WrongShapes: linear_ocp(t, x, guess, " \
               "horizon=2) must have nx = 2, nu = 1" in msg and "\n" not in msg
        (tmp_path / "s.toml").write_text(text)
        done = cli("run", tmp_path / "s.toml", "--out", tmp_path / "out")
        assert done.returncode == 2 and "_WrongShapes" in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "out").exists()
    finally:
        unregister("wrong-shapes")


def test_a_systems_study_runs_stores_and_resumes(tmp_path):
    study = parse_study(_study(), "s.toml")
    runs = run_study(study, tmp_path / "out", workers=2, progress=False)
    assert len(runs) == 6 and set(runs["status"]) == {"completed"}
    by = runs.set_index(["backend", "scenario"])
    assert by.loc[("daqp", "masses"), "certified_fraction"] == 1.0
    assert by.loc[("daqp", "masses"), "solver_failures"] == 0
    assert np.isfinite(by.loc[("pso", "cart"), "cost_gap_median"])
    assert np.isfinite(by.loc[("daqp", "masses"), "displacement_max"])
    rec = json.loads((tmp_path / "out" / "runs" / "linear-mpc.-.daqp.masses.json").read_text())
    assert rec["spec"]["scenario"]["system"] == "masses"
    again = run_study(study, tmp_path / "out", workers=1, progress=False, resume=True)
    assert len(again) == 6
    # the report draws the tracked states and the solve times of a system's scenario
    done = cli("report", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    figs = {p.name for p in (tmp_path / "out" / "figures").iterdir()}
    assert {"states_masses.png", "states_cart.png", "solve_time_masses.png"} <= figs
    assert "trajectory_masses.png" not in figs
    assert "| linear-mpc | - | daqp | masses | 1/1 |" in (tmp_path / "out" /
                                                         "summary.md").read_text()


class _Exploding(System):
    """A system whose plant raises at its 4th step, and whose state grows without bound."""

    name = "exploding"
    state_names = ("x",)
    input_names = ("u",)
    dt = 0.1
    duration = 2.0
    horizon = 3

    @classmethod
    def parameters(cls):
        return {"mode": "raise"}

    def initial_state(self):
        return np.ones(1)

    def input_bounds(self):
        return np.array([-1e-3]), np.array([1e-3])

    def plant_step(self, x, u, w):
        self.k = getattr(self, "k", 0) + 1
        if self.params["mode"] == "raise" and self.k > 4:
            raise RuntimeError("the plant broke")
        return 3.0 * x + u

    def diverged(self, x):
        return bool(abs(x[0]) > 100.0)

    def linear_ocp(self, t, x, guess, horizon):
        lo, hi = self.input_bounds()
        return LinearOCP([[3.0]], [[1.0]], x, [[1.0]], [[1.0]], horizon, u_lo=lo, u_hi=hi)


@pytest.mark.fault
def test_a_failing_or_diverging_system_is_recorded_and_the_study_goes_on(tmp_path):
    register("exploding", _Exploding)
    try:
        text = _study(extra_scenarios='\n[[scenarios]]\nname = "boom"\nsystem = "exploding"\n'
                                      '\n[[scenarios]]\nname = "away"\n'
                                      'system = { name = "exploding", mode = "diverge" }\n')
        study = parse_study(text, "s.toml")
        runs = run_study(study, tmp_path / "out", workers=1, executor="inline", progress=False)
        st = runs.set_index(["backend", "scenario"])["status"]
        assert st[("daqp", "boom")] == "error" and st[("daqp", "away")] == "diverged"
        assert st[("daqp", "masses")] == "completed" and len(runs) == 12
        reason = runs.set_index(["backend", "scenario"]).loc[("daqp", "boom"), "reason"]
        assert "the plant broke" in reason
    finally:
        unregister("exploding")


def test_the_systems_command_lists_every_system():
    done = cli("systems", "--sources")
    assert done.returncode == 0
    for name in ("quadrotor", "masses", "afti16", "cartpole", "Wang and Boyd"):
        assert name in done.stdout


def test_bench_sim_system_times_one_backend_against_real_time():
    done = cli("bench", "sim", "--system", "afti16", "--backend", "daqp", "--repeat", "1",
               "--duration", "1.0")
    assert done.returncode == 0, done.stderr
    assert "daqp" in done.stdout and "condensed" in done.stdout and "sparse" in done.stdout
    assert "fastest: daqp" in done.stdout and "target >= 10x" in done.stdout


@pytest.mark.bad_input
@pytest.mark.parametrize("args, fragment", [
    (("--system", "nope"), "unknown system 'nope'"),
    (("--system", "masses", "--controller", "mpc-smc"), "--system flies the linear MPC"),
    (("--system", "masses", "--backend", "nope"), "nope"),
])
def test_bench_sim_system_bad_input_is_one_line(args, fragment):
    done = cli("bench", "sim", *args)
    assert done.returncode == 2 and fragment in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_nmpc_flies_the_systems_with_casadi_dynamics_only():
    text = _study(extra_controllers='\n[[controllers]]\ntype = "nmpc"\n'
                                    'backends = ["nmpc-ipopt"]\n')
    study = parse_study(text, "s.toml")
    nmpc = {r.scenario.name for r in study.runs() if r.controller == "nmpc"}
    assert nmpc == {"cart"}  # the masses have no CasADi dynamics


@pytest.mark.bad_input
@pytest.mark.parametrize("backends, fragment", [
    ('["nmpc-rti"]', "controllers[2].backends[0]: backend 'nmpc-rti' does not fly a system"),
    ('["nmpc-ipopt"]\noptions = { nmpc-ipopt = { horizon = 10 } }',
     "controllers[2].backends[0]: no options for 'nmpc-ipopt' on a system"),
])
def test_an_nmpc_backend_that_does_not_fly_a_system_is_refused(backends, fragment):
    text = _study(extra_controllers=f'\n[[controllers]]\ntype = "nmpc"\nbackends = {backends}\n')
    with pytest.raises(StudyError) as exc:
        parse_study(text, "s.toml")
    assert fragment in str(exc.value) and "(scenario 'cart', system 'cartpole')" in str(exc.value)


def test_bench_qp_and_bench_horizon_record_a_systems_qps(tmp_path):
    done = cli("bench-qp", "--system", "afti16", "--formulation", "sparse", "--steps", "15",
               "--backends", "daqp,riccati", "--out", tmp_path / "q", "--export",
               tmp_path / "qps")
    assert done.returncode == 0, done.stderr
    assert "system 'afti16', sparse" in done.stdout
    assert (tmp_path / "q" / "bench_qp_afti16-sparse.csv").exists()
    files = sorted((tmp_path / "qps").glob("mpc_afti16-sparse_*.npz"))
    assert len(files) == 15
    again = cli("bench-qp", "--problems", tmp_path / "qps", "--backends", "daqp",
                "--settings", "default")
    assert again.returncode == 0, again.stderr
    done = cli("bench-horizon", "--system", "masses", "--backends", "daqp", "--horizons",
               "5,10", "--steps", "5", "--workers", "1", "--quiet", "--out", tmp_path / "h")
    assert done.returncode == 0, done.stderr
    df = pd.read_csv(tmp_path / "h" / "horizon.csv")
    assert set(df.status) == {"ok"} and set(df.nc) == {"Np"}
    assert sorted(df.Np.unique()) == [5, 10] and set(df.formulation) == {"condensed", "sparse"}
    assert (df[df.formulation == "condensed"].n == 3 * df[df.formulation == "condensed"].Np).all()


@pytest.mark.bad_input
@pytest.mark.parametrize("args, fragment", [
    (("bench-qp", "--system", "nope"), "unknown system 'nope'"),
    (("bench-qp", "--formulation", "sparse"), "--formulation is the form of a system's QPs"),
    (("bench-qp", "--system", "masses", "--problems", "x"), "--system records a system's QPs"),
    (("bench-horizon", "--system", "nope"), "unknown system 'nope'"),
])
def test_system_options_of_the_benchmarks_are_one_line_errors(args, fragment, tmp_path):
    done = cli(*args, "--out", tmp_path / "never")
    assert done.returncode == 2 and fragment in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "never").exists()
