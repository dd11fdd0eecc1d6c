"""Validation before anything is written: safe names, the dt of every controller period, typed
parameters of gains, references, disturbances and the plant, backend names, and the arguments
of ``mpcbench run`` (--out, --workers, --scheduler). Each bad input is one line naming the key
or the argument, exit code 2, and nothing on disk."""

import os
import socket
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import cli

from mpcbench import StudyError
from mpcbench.cli import MAX_WORKERS, main
from mpcbench.errors import MpcbenchError, ParameterError
from mpcbench.model.disturbances import ConstantDisturbance, SeedDisturbance, SumOfTerms
from mpcbench.model.references import Helix, Hover, Lemniscate, Step
from mpcbench.model.smc import SMCGains
from mpcbench.study.parse import load_study, parse_study
from mpcbench.study.schema import NAME_MAX, NAME_RULE, RUN_ID_MAX, is_safe_name, run_id

ROOT = Path(__file__).resolve().parent.parent

BASE = """
[study]
name = "v"
duration = 1.0

[[controllers]]
type = "smc"

[[scenarios]]
name = "hover"
reference = { name = "hover", position = [0.0, 0.0, 0.2] }

[[tables]]
name = "t"
metrics = ["rmse_z"]
"""

CASCADE = 'type = "mpc-smc"\nbackends = ["daqp"]'
NMPC = 'type = "nmpc"\nbackends = ["nmpc-rti"]'


def _study(*, study="", controller='type = "smc"', scenario="", table="",
           reference='{ name = "hover", position = [0.0, 0.0, 0.2] }', name='"v"',
           scenario_name='"hover"', table_name='"t"'):
    return textwrap.dedent(f"""
        [study]
        name = {name}
        duration = 1.0
        {study}

        [[controllers]]
        {controller}

        [[scenarios]]
        name = {scenario_name}
        reference = {reference}
        {scenario}

        [[tables]]
        name = {table_name}
        metrics = ["rmse_z"]
        {table}
        """)


def _fails(text, needle, path="bad.toml"):
    with pytest.raises(StudyError) as exc:
        parse_study(text, path)
    msg = str(exc.value)
    assert msg.startswith(path) and needle in msg and "\n" not in msg, msg
    return msg


def _cli(*args, cwd):
    return cli(*args, cwd=cwd)  # the command line's entry point, in this process (conftest.py)


def _one_line_exit_2(r, needle):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert needle in r.stderr.strip().splitlines()[-1], r.stderr


def _tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


# ------------------------------------------------------------------------ item 4: safe names
@pytest.mark.bad_input
@pytest.mark.parametrize("bad", ["../x", "/tmp/abs", "a/b", "a\\\\b", ".hidden", "..", "",
                                 "a b", "x" * 300, "x" * (NAME_MAX + 1), "caf\u00e9", "-\n"])
@pytest.mark.parametrize("where", ["study", "scenario", "table"])
def test_names_that_are_not_safe_slugs_are_refused(bad, where):
    value = '"' + bad.replace("\n", "\\n") + '"'
    text = _study(**{"study": {"name": value}, "scenario": {"scenario_name": value},
                     "table": {"table_name": value}}[where])
    key = {"study": "study.name", "scenario": "scenarios[0].name", "table": "tables[0].name"}
    msg = _fails(text, f"{key[where]}: expected {NAME_RULE}")
    assert "letter, a digit, '-', '_' or '.'" in msg


@pytest.mark.parametrize("good", ["a", "seed-disturbance-kappa0.016", "A_b.c-9", "x" * NAME_MAX,
                                  "-leading-dash", "_x", "x..y"])
def test_safe_names_are_accepted(good):
    assert is_safe_name(good)
    study = parse_study(_study(name=f'"{good}"', scenario_name=f'"{good}"',
                               table_name=f'"{good}"'))
    assert study.name == good and study.scenarios[0].name == good
    assert study.runs()[0].run_id == f"smc.tuned.-.{good}"


@pytest.mark.bad_input
def test_a_name_that_is_not_a_string_is_refused():
    _fails(_study(name="3"), f"study.name: expected {NAME_RULE}, got 3")
    _fails(_study(scenario_name="[1]"), "scenarios[0].name: expected a name")


def test_run_ids_are_derived_as_before_and_bounded():
    assert run_id(["mpc-smc", "tuned", "qpsolvers:osqp", "helix"]) \
        == "mpc-smc.tuned.qpsolvers_osqp.helix"
    assert run_id(["mpc-smc", "tuned-attitude", "ssa", "helix", "s3"]) \
        == "mpc-smc.tuned-attitude.ssa.helix.s3"
    assert run_id(["smc", "tuned", "-", "helix"]) == "smc.tuned.-.helix"
    with pytest.raises(StudyError, match=f"expected at most {RUN_ID_MAX} characters"):
        run_id(["x" * RUN_ID_MAX, "y"])
    with pytest.raises(StudyError, match=r"not starting with '\.'"):
        run_id([".x", "y"])


def test_the_longest_names_give_run_ids_well_below_the_file_name_limit():
    name = "x" * NAME_MAX
    text = _study(name=f'"{name}"', scenario_name=f'"{name}"',
                  study="seeds = [9223372036854775807]",
                  controller='type = "mpc-smc"\npresets = ["tuned-attitude"]\n'
                             'backends = ["mealpy:originalssa"]')
    try:
        study = parse_study(text)
    except StudyError as exc:  # mealpy missing here
        pytest.skip(str(exc))
    (spec,) = study.runs()
    assert len(spec.run_id) <= RUN_ID_MAX
    assert len(f".{spec.run_id}.json.{2**22}.tmp") < 255


@pytest.mark.bad_input
def test_a_path_like_study_name_writes_nothing_anywhere(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    for bad in ("../escaped", str(tmp_path / "abs"), "y" * 300):
        study = work / "s.toml"
        study.write_text(_study(name=f'"{bad}"'))
        r = _cli("run", "s.toml", "--quiet", cwd=work)
        _one_line_exit_2(r, "study.name: expected a name of 1 to 64 characters")
        assert len(r.stderr.strip().splitlines()) == 1
    assert _tree(tmp_path) == ["work", "work/s.toml"]


@pytest.mark.bad_input
def test_a_scenario_name_with_a_slash_is_refused_before_running(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(_study(scenario_name='"a/b"'))
    r = _cli("run", str(path), "--out", str(tmp_path / "o"), "--quiet", cwd=tmp_path)
    _one_line_exit_2(r, "scenarios[0].name: expected a name")
    assert not (tmp_path / "o").exists()


def test_shipped_studies_keep_their_run_ids():
    """Validation only: every shipped study expands to the run ids of its committed results, each
    defined as the committed record says (the same spec fingerprint: the results are what this
    code would run)."""
    from mpcbench.study.runner import spec_hash

    for f in sorted((ROOT / "studies").glob("*.toml")):
        try:
            study = load_study(f)
        except StudyError as exc:  # a backend it names is not installed here
            pytest.skip(str(exc))
        csv = ROOT / "results" / study.name / "runs.csv"
        if csv.exists():
            stored = pd.read_csv(csv).set_index("run_id")["spec_hash"].to_dict()
            assert {r.run_id for r in study.runs()} == set(stored), f.name
            assert {r.run_id: spec_hash(r) for r in study.runs()} == stored, f.name


# ---------------------------------------------------------------------- item 10: gains
@pytest.mark.bad_input
@pytest.mark.parametrize("gains, needle", [
    ('{ k_v = "high" }', "k_v must be a number or 3 numbers (one per axis), got 'high'"),
    ('{ k_v = "5" }', "k_v must be a number or 3 numbers"),
    ("{ k_v = [1, 2] }", "k_v must be a scalar or a 3-vector, got shape (2,)"),
    ("{ k_v = true }", "k_v must be a number or 3 numbers"),
    ("{ phi_v = { a = 1 } }", "phi_v must be a number or 3 numbers"),
    ('{ attitude_gain = ["a", "b", "c"] }', "attitude_gain must be a number or 3 numbers"),
    ("{ lambda_w = [[1, 2], [3]] }", "lambda_w must be a number or 3 numbers"),
    ("{ lambda_v = [1, true, 2] }", "lambda_v must be a number or 3 numbers"),
    ('{ max_tilt = "0.5" }', "max_tilt must be a number, got '0.5'"),
    ("{ integral_limit_v = false }", "integral_limit_v must be a number, got False"),
    ("{ k_w = -1.0 }", "k_w must be non-negative"),
])
def test_gains_of_the_wrong_type_are_one_line_errors(gains, needle):
    _fails(_study(scenario=f"gains = {gains}"), f"scenarios[0].gains: {needle}")


def test_gains_still_take_numbers_and_arrays():
    assert SMCGains.tuned(k_v=np.array([1, 2, 3])).k_v == (1.0, 2.0, 3.0)
    assert SMCGains.tuned(k_v=np.float64(3), max_tilt=np.float64(0.5)).k_v == (3.0, 3.0, 3.0)
    assert SMCGains.tuned(attitude_gain=[1, 2, 3]).attitude_gain == (1.0, 2.0, 3.0)
    assert SMCGains.seed() == SMCGains()
    with pytest.raises(ParameterError, match="k_v must be a number"):
        SMCGains(k_v="high")


# ------------------------------------------------------------------ item 10: dt and periods
@pytest.mark.bad_input
@pytest.mark.parametrize("controller, study, needle", [
    ('type = "smc"', "dt = 0.003", "(controllers[0]: smc, preset tuned, period 0.01 s)"),
    ('type = "smc"\npresets = ["seed"]', "dt = 0.02", "smc, preset seed, period 0.01 s"),
    (CASCADE, "dt = 0.003", "(controllers[0]: mpc-smc, preset tuned, backend daqp, period 0.01 s)"),
    ('type = "mpc-smc"\npresets = ["tuned-attitude"]\nbackends = ["daqp"]', "dt = 0.004",
     "preset tuned-attitude, backend daqp, period 0.01 s"),
    (NMPC, "dt = 0.02", "(controllers[0]: nmpc, backend nmpc-rti, period 0.05 s)"),
    (NMPC + "\noptions = { nmpc-rti = { step = 0.0333 } }", "",
     "got 0.001 s (controllers[0]: nmpc, backend nmpc-rti, period 0.0333 s)"),
    ('type = "nmpc"\nbackends = ["nmpc-ipopt"]\noptions = { nmpc-ipopt = { step = 0.025 } }',
     "dt = 0.01", "nmpc, backend nmpc-ipopt, period 0.025 s"),
    ('type = "smc"', "dt = 5.0", "got 5 s"),
])
def test_a_dt_that_does_not_divide_a_period_is_refused_when_reading(controller, study, needle):
    msg = _fails(_study(controller=controller, study=study), needle)
    assert ": study.dt: expected a step that divides the period of every controller, got " in msg


@pytest.mark.bad_input
def test_the_second_controller_entry_is_named():
    text = _study(study="dt = 0.002").replace(
        '[[controllers]]\ntype = "smc"',
        '[[controllers]]\ntype = "smc"\n\n[[controllers]]\n' + NMPC
        + "\noptions = { nmpc-rti = { step = 0.025 } }")
    assert 'nmpc-rti = { step = 0.025 }' in text
    _fails(text, "(controllers[1]: nmpc, backend nmpc-rti, period 0.025 s)")


@pytest.mark.parametrize("controller, dt", [
    ('type = "smc"', 0.005), ('type = "smc"', 0.01), ('type = "smc"', 0.0001), (CASCADE, 0.002),
    (NMPC, 0.01), (NMPC, 0.05), (NMPC + "\noptions = { nmpc-rti = { step = 0.02 } }", 0.001),
])
def test_a_dt_that_divides_every_period_is_accepted(controller, dt):
    study = parse_study(_study(controller=controller, study=f"dt = {dt}"))
    assert study.dt == dt


def test_the_period_of_each_type_is_the_period_of_its_controller():
    from mpcbench.control.registry import BuildRequest, controller_types
    from mpcbench.model.params import QuadrotorParams

    cases = [("smc", "tuned", "-", {}), ("smc", "seed", "-", {}),
             ("mpc-smc", "seed", "daqp", {}), ("mpc-smc", "tuned", "daqp", {}),
             ("mpc-smc", "tuned-attitude", "daqp", {}), ("nmpc", "-", "nmpc-rti", {}),
             ("nmpc", "-", "nmpc-rti", {"step": 0.02, "horizon": 5})]
    for tname, preset, backend, options in cases:
        ctype = controller_types()[tname]
        assert ctype.period is not None
        ctrl = ctype.build(BuildRequest(preset, backend, options,
                                        ctype.gains(preset, "sat", {}), QuadrotorParams()))
        assert ctype.period(preset, backend, options) == pytest.approx(ctrl.period), tname


def test_a_type_registered_without_a_period_is_checked_only_when_it_runs():
    from mpcbench.control.registry import (
        ControllerType,
        controller_type,
        register_controller_type,
        unregister_controller_type,
    )

    smc = controller_type("smc")
    register_controller_type(ControllerType("test-noperiod", "no period known", smc.build,
                                            presets=smc.presets, default_presets=("tuned",)))
    try:
        study = parse_study(_study(controller='type = "test-noperiod"', study="dt = 0.003"))
        assert study.runs()[0].run_id == "test-noperiod.tuned.-.hover"
    finally:
        unregister_controller_type("test-noperiod")


# ----------------------------------------------------------------------- item 10: windows
@pytest.mark.bad_input
@pytest.mark.parametrize("where", ["study", "scenario"])
@pytest.mark.parametrize("window, needle", [
    ("[1.0, 2.0]", "a window starting before the duration (1.0 s)"),
    ("[0.5, 1.5]", "a window ending at or before the duration (1.0 s)"),
    ("[0.5, 0.2]", "end > start"),
    ("[-0.5, 0.5]", "a non-negative number"),
    ("[0.5]", "a list [start, end] of two numbers"),
    ('["a", 1]', "a finite number"),
])
def test_windows_must_lie_inside_the_duration(where, window, needle):
    text = _study(**({"study": f"window = {window}"} if where == "study"
                     else {"scenario": f"window = {window}"}))
    _fails(text, f"{'study' if where == 'study' else 'scenarios[0]'}.window: expected {needle}")


def test_a_window_up_to_the_duration_is_accepted():
    study = parse_study(_study(study="window = [0.5, 1.0]", scenario="window = [0, 1]"))
    assert study.window == (0.5, 1.0) and study.scenarios[0].window == (0.0, 1.0)


# ------------------------------------------------------------------- item 10: backend names
def test_backend_names_are_normalised_to_the_registered_name():
    study = parse_study(_study(controller='type = "mpc-smc"\nbackends = ["DAQP"]\n'
                                          'options = { DAQP = { iter_limit = 500 } }'))
    (spec,) = study.runs()
    assert spec.backend == "daqp" and spec.run_id == "mpc-smc.tuned.daqp.hover"
    assert spec.options == {"iter_limit": 500}
    lower = parse_study(_study(controller='type = "mpc-smc"\nbackends = ["daqp"]'))
    assert [r.run_id for r in lower.runs()] == ["mpc-smc.tuned.daqp.hover"]
    exact = parse_study(_study(controller='type = "mpc-smc"\nbackends = ["Exact"]'))
    assert "daqp" in exact.controllers[0].backends


@pytest.mark.bad_input
@pytest.mark.parametrize("controller, needle", [
    ('type = "mpc-smc"\nbackends = ["daqp", "DAQP"]',
     "controllers[0].backends: expected distinct backend names (ignoring case) ('daqp' is listed "
     "twice)"),
    ('type = "mpc-smc"\nbackends = ["ssa", "ssa"]', "'ssa' is listed twice"),
    ('type = "mpc-smc"\nbackends = ["daqp"]\noptions = { daqp = {}, DAQP = {} }',
     "controllers[0].options.DAQP: expected one option table per backend"),
    ('type = "smc"\npresets = ["tuned", "tuned"]',
     "controllers[0].presets: expected distinct presets ('tuned' is listed twice)"),
    ('type = "smc"\noptions = { daqp = { iter_limit = 5 } }',
     "controllers[0].options: expected no options for an smc controller (it has no backends)"),
    ('type = "mpc-smc"\nbackends = ["exact"]\noptions = { exact = { verbose = true } }',
     "controllers[0].options.exact: expected options under each backend's own name"),
    ('type = "mpc-smc"\nbackends = ["daqp"]\noptions = { daqp = { verbose = true } }',
     "backend 'daqp' has no option 'verbose'"),
    ('type = "mpc-smc"\nbackends = ["daqp"]\noptions = { daqp = { iter_limit = "x" } }',
     "option 'iter_limit' must be int"),
    ('type = "mpc-smc"\nbackends = "daqp"', "controllers[0].backends: expected a non-empty list"),
    ('type = "mpc-smc"\nbackends = [3]', "controllers[0].backends: expected a non-empty list"),
    ('type = "mpc-smc"\nbackends = ["daqp"]\noptions = { daqp = 3 }',
     "controllers[0].options: expected a table of per-backend option tables"),
])
def test_malformed_backend_lists_and_options(controller, needle):
    _fails(_study(controller=controller), needle)


@pytest.mark.bad_input
@pytest.mark.parametrize("backend, option, value, needle", [
    ("daqp", "iter_limit", 0, "option 'iter_limit' must be >= 1, got 0"),
    ("osqp", "max_iter", -1, "option 'max_iter' must be >= 1, got -1"),
    ("clarabel", "max_iter", 0, "option 'max_iter' must be >= 1, got 0"),
    ("piqp", "max_iter", 0, "option 'max_iter' must be >= 1, got 0"),
    ("proxqp", "max_iter", 0, "option 'max_iter' must be >= 1, got 0"),
    ("daqp", "primal_tol", 0.0, "option 'primal_tol' must be finite and > 0, got 0.0"),
    ("clarabel", "tol_feas", -1e-8, "option 'tol_feas' must be finite and > 0"),
    ("osqp", "eps_abs", -1.0, "option 'eps_abs' must be finite and >= 0, got -1.0"),
    ("osqp", "time_limit", float("inf"), "option 'time_limit' must be finite and >= 0"),
    ("proxqp", "previous_result", "sometimes", "option 'previous_result' must be one of"),
])
def test_exact_solver_budgets_and_tolerances_are_checked_when_reading(backend, option, value,
                                                                      needle):
    """An iteration budget of 0 makes every solve fail (OSQP, PIQP) or stop at once (the rest):
    refused with the study file, not discovered as 100 % solver failures."""
    literal = repr(value) if not isinstance(value, str) else f'"{value}"'
    literal = "inf" if value == float("inf") else literal
    _fails(_study(controller=f'type = "mpc-smc"\nbackends = ["{backend}"]\n'
                             f'options = {{ {backend} = {{ {option} = {literal} }} }}'),
           f"backend '{backend}': {needle}")


def test_zero_iterations_of_a_metaheuristic_is_a_legitimate_value():
    """``iterations`` counts generations after the initial population (documented >= 0): 0 is
    the initial population alone (a random search, or the warm start alone), a real baseline."""
    study = parse_study(_study(controller='type = "mpc-smc"\nbackends = ["ssa"]\n'
                                          'options = { ssa = { iterations = 0 } }'))
    assert study.runs()[0].options == {"iterations": 0}
    _fails(_study(controller='type = "mpc-smc"\nbackends = ["ssa"]\n'
                             'options = { ssa = { iterations = -1 } }'),
           "option 'iterations' must be >= 0")


# ---------------------------------------------- item 10: references, disturbances and the plant
@pytest.mark.bad_input
@pytest.mark.parametrize("reference, needle", [
    ('{ name = "hover", yaw = "north" }', "hover yaw must be a finite number, got 'north'"),
    ('{ name = "hover", yaw = nan }', "hover yaw must be a finite number, got nan"),
    ('{ name = "hover", position = "a" }', "hover position must be a finite 3-vector, got 'a'"),
    ('{ name = "hover", position = ["a", "b", "c"] }', "hover position must be a finite 3-vector"),
    ('{ name = "hover", position = [1, 2, true] }', "hover position must be a finite 3-vector"),
    ('{ name = "hover", position = [1, 2] }', "hover position must be a finite 3-vector"),
    ('{ name = "step", t_step = "x" }', "step t_step must be a finite number, got 'x'"),
    ('{ name = "step", yaw = [1] }', "step yaw must be a finite number"),
    ('{ name = "step", end = [1, 2, inf] }', "step end must be a finite 3-vector"),
    ('{ name = "helix", yaw_follows = "x" }', "helix yaw_follows must be true or false, got 'x'"),
    ('{ name = "helix", yaw_follows = 1 }', "helix yaw_follows must be true or false, got 1"),
    ('{ name = "helix", radius = "x" }', "helix radius must be a positive finite number"),
    ('{ name = "helix", radius = -1.0 }', "helix radius must be a positive finite number"),
    ('{ name = "helix", omega = "x" }', "helix omega must be a finite number, got 'x'"),
    ('{ name = "helix", climb = inf }', "helix climb must be a finite number, got inf"),
    ('{ name = "lemniscate", omega = "x" }', "lemniscate omega must be a finite number"),
    ('{ name = "lemniscate", height = true }', "lemniscate height must be a finite number"),
    ('{ name = "lemniscate", amplitude = inf }',
     "lemniscate amplitude must be a positive finite number"),
    ('{ name = "lemniscate", yaw = {} }', "lemniscate yaw must be a finite number"),
    ('{ name = "spiral" }', "unknown reference 'spiral'"),
    ('{ name = "helix", speed = 1.0 }', "reference 'helix' has no parameter 'speed'"),
])
def test_reference_parameters_of_the_wrong_type(reference, needle):
    _fails(_study(reference=reference), f"scenarios[0].reference: {needle}")


@pytest.mark.bad_input
@pytest.mark.parametrize("reference, needle", [
    ("{ name = 3 }", "reference.name: expected a non-empty string"),
    ("{ radius = 3.0 }", "reference.name: missing required key"),
    ("3", "reference: expected a name or a table"),
])
def test_malformed_reference_entries(reference, needle):
    _fails(_study(reference=reference), f"scenarios[0].{needle}")


@pytest.mark.bad_input
@pytest.mark.parametrize("disturbance, needle", [
    ('{ name = "seed", scale = "x" }', "seed disturbance scale must be a finite number, got 'x'"),
    ('{ name = "seed", scale = inf }', "seed disturbance scale must be a finite number"),
    ('{ name = "seed", t_start = "x" }', "seed disturbance t_start must be a number (s), got 'x'"),
    ('{ name = "seed", t_end = nan }', "seed disturbance t_end must be a number (s), got nan"),
    ('{ name = "seed", t_start = 5.0, t_end = 1.0 }',
     "seed disturbance t_end (1.0) must be >= t_start (5.0)"),
    ('{ name = "constant", t_start = "x" }', "constant disturbance t_start must be a number"),
    ('{ name = "constant", t_end = true }', "constant disturbance t_end must be a number"),
    ('{ name = "constant", force = "x" }', "constant disturbance force must be a finite 3-vector"),
    ('{ name = "constant", torque = [1, "2", 3] }',
     "constant disturbance torque must be a finite 3-vector"),
    ('{ name = "terms", terms = 3 }', "disturbance terms must be a list of tables"),
    ('{ name = "terms", terms = [3] }', "disturbance term 0 must be a table"),
    ('{ name = "terms", terms = ["ab"] }', "disturbance term 0 must be a table"),
    ('{ name = "terms", terms = [{ channel = "fx", amplitude = "big" }] }',
     "disturbance term 0: 'amplitude' must be a finite number, got 'big'"),
    ('{ name = "terms", terms = [{ channel = "fx", amplitude = 1, omega = inf }] }',
     "disturbance term 0: 'omega' must be a finite number"),
    ('{ name = "terms", terms = [{ channel = "fx", amplitude = 1, t_end = "x" }] }',
     "disturbance term 0: 't_end' must be a number"),
    ('{ name = "terms", terms = [{ channel = ["fx"], amplitude = 1 }] }',
     "disturbance term 0: channel must be one of"),
    ('{ name = "none", scale = 1 }', "disturbance 'none' has no parameter 'scale'"),
])
def test_disturbance_parameters_of_the_wrong_type(disturbance, needle):
    _fails(_study(scenario=f"disturbance = {disturbance}"), f"scenarios[0].disturbance: {needle}")


@pytest.mark.bad_input
@pytest.mark.parametrize("plant, needle", [
    ("{ inertia = [1, 2] }", "plant.inertia: expected 3 numbers (principal moments, kg m^2) or a "
                             "3x3 array of arrays of numbers, got [1, 2]"),
    ('{ inertia = "x" }', "plant.inertia: expected 3 numbers"),
    ("{ inertia = [[1, 2], [3]] }", "plant.inertia: expected 3 numbers"),
    ("{ inertia = [[1, 0, 0], [0, 1, 0], [0, 0, true]] }", "plant.inertia: expected 3 numbers"),
    ("{ inertia = [[1, 0, 0], [1, 1, 0], [0, 0, 1]] }", "plant: inertia must be symmetric"),
    ('{ mass = "1.5" }', "plant.mass: expected a number, got '1.5'"),
    ("{ mass = true }", "plant.mass: expected a number, got True"),
    ("{ thrust_max = [1] }", "plant.thrust_max: expected a number"),
    ("{ mass = -1.0 }", "plant: mass must be positive"),
    ("{ mas = 1.0 }", "plant.mas: unknown parameter of the quadrotor (parameters: arm_length"),
])
def test_plant_parameters_of_the_wrong_type(plant, needle):
    _fails(_study(scenario=f"plant = {plant}"), f"scenarios[0].{needle}")


def test_valid_parameters_keep_their_values():
    assert Hover(position=np.array([1, 2, 3])).position == (1.0, 2.0, 3.0)
    assert Hover(position=[0, 0, 1], yaw=np.float64(0.5)).yaw == 0.5
    assert Step(start=(0, 0, 0), end=(1, 1, 1), t_step=1).end == (1.0, 1.0, 1.0)
    assert Helix(radius=np.float64(5.0), yaw_follows=np.bool_(False)).radius == 5.0
    assert Lemniscate(amplitude=3).amplitude == 3
    assert ConstantDisturbance(force=np.zeros(3), t_end=np.inf).force == (0.0, 0.0, 0.0)
    assert SeedDisturbance(t_start=0, t_end=np.inf, scale=2).scale == 2
    assert SumOfTerms(terms=({"channel": "fx", "amplitude": 1},)).terms[0][0] == 0
    for cls, kwargs, needle in [(Hover, {"yaw": "north"}, "hover yaw"),
                                (Helix, {"yaw_follows": "no"}, "helix yaw_follows"),
                                (SeedDisturbance, {"scale": "x"}, "seed disturbance scale"),
                                (ConstantDisturbance, {"t_start": "x"}, "t_start"),
                                (SumOfTerms, {"terms": [3]}, "disturbance term 0")]:
        with pytest.raises(ParameterError, match=needle):
            cls(**kwargs)


# ------------------------------------------------------- more malformed study files (one line)
@pytest.mark.bad_input
@pytest.mark.parametrize("text, needle", [
    (BASE.replace("duration = 1.0", 'duration = "1"'), "study.duration: expected a finite number"),
    (BASE.replace("duration = 1.0", "duration = inf"), "study.duration: expected a finite number"),
    (BASE.replace("duration = 1.0", "duration = 1.0\ndt = true"), "study.dt: expected a finite"),
    (BASE.replace("duration = 1.0", "duration = 1.0\ndt = 0"), "study.dt: expected a positive"),
    (BASE.replace("duration = 1.0", "duration = 1.0\nseeds = 3"), "study.seeds: expected a non"),
    (BASE.replace("duration = 1.0", "duration = 1.0\nseeds = [1.5]"), "study.seeds"),
    (BASE.replace("duration = 1.0", "duration = 1.0\nseeds = [true]"), "study.seeds"),
    (BASE.replace("duration = 1.0", "duration = 1.0\ntime_limit = 0"),
     "study.time_limit: expected a positive number"),
    (BASE.replace("duration = 1.0", 'duration = 1.0\nsettle_tol = "x"'),
     "study.settle_tol: expected a finite number"),
    (BASE.replace("duration = 1.0", "duration = 1.0\ndescription = 3"),
     "study.description: expected a string"),
    (BASE.replace("duration = 1.0", "duration = 1.0\nwindow = 3"), "study.window: expected a list"),
    (BASE.replace("[study]", "[other]"), "other: expected one of the keys"),
    (BASE.replace('[study]\nname = "v"\nduration = 1.0', "study = 3"),
     "study: expected a table, got 3"),
    ("tables = [1, 2]\n" + BASE.replace('[[tables]]\nname = "t"\nmetrics = ["rmse_z"]', ""),
     "tables[0]: expected a table, got 1"),
    ('tables = "all"\n' + BASE.replace('[[tables]]\nname = "t"\nmetrics = ["rmse_z"]', ""),
     "tables: expected a non-empty array"),
    (BASE.replace('metrics = ["rmse_z"]', 'metrics = ["rmse_z", "rmse_z"]'),
     "tables[0].metrics: expected distinct metric names ('rmse_z' is listed twice)"),
    (BASE.replace('metrics = ["rmse_z"]', 'metrics = ["rmse_z"]\nscenarios = ["hover", "hover"]'),
     "tables[0].scenarios: expected distinct scenario names"),
    (BASE.replace('metrics = ["rmse_z"]', 'metrics = ["rmse_z"]\ntitle = 3'),
     "tables[0].title: expected a string"),
    (BASE.replace('metrics = ["rmse_z"]', 'metrics = "rmse_z"'),
     "tables[0].metrics: expected a non-empty list of strings"),
    ("scenarios = [3]\n" + BASE.replace('[[scenarios]]\nname = "hover"\n'
                                         'reference = { name = "hover", position = [0.0, 0.0, 0.2] '
                                         '}', ""),
     "scenarios[0]: expected a table, got 3"),
    ("controllers = [[]]\n" + BASE.replace('[[controllers]]\ntype = "smc"', ""),
     "controllers[0]: expected a table, got []"),
    (BASE.replace('type = "smc"', 'type = "smc"\nextra = 1'), "controllers[0].extra"),
    (BASE.replace("reference = {", 'switching = "Sign"\nreference = {'),
     "scenarios[0].switching: expected 'sat' or 'sign'"),
    (BASE.replace("reference = {", "belief = { mass = 0 }\nreference = {"),
     "scenarios[0].belief.mass: expected a positive number"),
    (BASE.replace("reference = {", 'belief = { mass = "1" }\nreference = {'),
     "scenarios[0].belief.mass: expected a finite number"),
    (BASE.replace("reference = {", "gains = { switching = \"sign\" }\nreference = {"),
     "scenarios[0].gains.switching"),
])
def test_more_malformed_study_files(text, needle):
    _fails(text, needle)


# ------------------------------------------------------------- item 10: arguments of `run`
@pytest.fixture()
def study_file(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(BASE)
    return p


def _main_fails(capsys, args, needle):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.bad_input
@pytest.mark.parametrize("command", [
    "run", "simulate", "bench-qp --out", "bench-qp --export", "bench-qp --problems",
    "bench-horizon", "bench meta", "report", "frontier"])
def test_every_command_refuses_an_output_disk_without_space_before_any_work(
        tmp_path, study_file, capsys, monkeypatch, command):
    """Each command checks its output folder's free space before it runs anything: one line
    naming the folder and the free space, exit 2, nothing written (``shutil.disk_usage``
    reports 1 MB free)."""
    import collections
    import shutil

    o = tmp_path / "o"
    study_dir = tmp_path / "study"
    study_dir.mkdir()
    (study_dir / "study.toml").write_text(BASE)
    (study_dir / "runs").mkdir()
    args = {"run": ["run", str(study_file), "--quiet", "--out", str(o)],
            "simulate": ["simulate", "--out", str(o)],
            "bench-qp --out": ["bench-qp", "--backends", "daqp", "--out", str(o)],
            "bench-qp --export": ["bench-qp", "--backends", "daqp", "--export", str(o)],
            "bench-qp --problems": ["bench-qp", "--problems", str(tmp_path), "--out", str(o)],
            "bench-horizon": ["bench-horizon", "--backends", "daqp", "--out", str(o)],
            "bench meta": ["bench", "meta", "--out", str(o)],
            "report": ["report", str(study_dir)],
            "frontier": ["frontier", str(study_dir)]}[command]
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage(2 ** 30, 2 ** 30 - 2 ** 20, 2 ** 20))
    before = _tree(tmp_path)
    _main_fails(capsys, args, "1 MB free on its file system, expected at least 10 MB")
    assert _tree(tmp_path) == before


@pytest.mark.bad_input
def test_out_pointing_at_a_file_or_under_a_file(tmp_path, study_file, capsys):
    f = tmp_path / "afile"
    f.write_text("keep")
    before = _tree(tmp_path)
    _main_fails(capsys, ["run", str(study_file), "--out", str(f), "--quiet"],
                f"--out {f}: expected a directory, but {f} is a file")
    _main_fails(capsys, ["run", str(study_file), "--out", str(f / "sub" / "dir"), "--quiet"],
                f"--out {f / 'sub' / 'dir'}: cannot be created, {f} is a file")
    runs_file = tmp_path / "o"
    runs_file.mkdir()
    (runs_file / "runs").write_text("")
    _main_fails(capsys, ["run", str(study_file), "--out", str(runs_file), "--quiet"],
                f"but {runs_file / 'runs'} is a file")
    _main_fails(capsys, ["run", str(study_file), "--out", "", "--quiet"],
                "--out: expected a directory, got an empty path")
    assert _tree(tmp_path) == sorted([*before, "o", "o/runs"]) and f.read_text() == "keep"


@pytest.mark.bad_input
def test_out_in_an_unwritable_place(tmp_path, study_file, capsys):
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "out"
    elif Path("/proc/1").is_dir() and not os.access("/proc/1", os.W_OK):
        locked, target = Path("/proc/1"), Path("/proc/1/mpcbench-out")
    else:
        pytest.skip("no unwritable directory available")
    _main_fails(capsys, ["run", str(study_file), "--out", str(target), "--quiet"],
                f"--out {target}: {locked} is not writable")
    assert not target.exists()


def test_the_default_out_is_checked_too(tmp_path, study_file):
    (tmp_path / "out").write_text("a file where the results folder would go")
    r = _cli("run", str(study_file), "--quiet", cwd=tmp_path)
    _one_line_exit_2(r, f"the results directory (see --out) {Path('out') / 'v'}: cannot be "
                        f"created, out is a file")


@pytest.mark.bad_input
@pytest.mark.parametrize("value", ["1e20", "100000000000000000000", str(MAX_WORKERS + 1), "0",
                                   "-3", "two", "1.5"])
def test_workers_out_of_range(tmp_path, study_file, value):
    r = _cli("run", str(study_file), "--workers", value, "--out", str(tmp_path / "o"), cwd=tmp_path)
    _one_line_exit_2(r, f"argument --workers: expected an integer from 1 to {MAX_WORKERS}, got "
                        f"'{value}'")
    assert not (tmp_path / "o").exists()


def test_workers_bound_is_in_the_help(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"parallel runs, 1 to {MAX_WORKERS} (8 per CPU, at least 64" in out
    assert MAX_WORKERS == max(64, 8 * (os.cpu_count() or 1))


@pytest.mark.bad_input
@pytest.mark.parametrize("value", ["nonsense", "localhost", "tcp://localhost", "host:", ":8786",
                                   "host:0", "host:65536", "host:99999", "foo://host:8786",
                                   "tcp://host:8786/path", "tcp://a b:1", "http://host:8786",
                                   "inproc://host:1", "-host:1"])
def test_scheduler_addresses_of_the_wrong_form(tmp_path, study_file, value):
    r = _cli("run", str(study_file), "--executor", "dask", f"--scheduler={value}", "--out",
             str(tmp_path / "o"), cwd=tmp_path)
    _one_line_exit_2(r, "argument --scheduler: expected host:port or <scheme>://host:port")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value", ["localhost:8786", "tcp://10.0.0.5:8786", "TLS://host.example:1",
                                   "ws://[::1]:8786", "192.168.1.2:65535"])
def test_scheduler_addresses_of_the_right_form(value):
    from mpcbench.cli.arguments import scheduler_address

    assert scheduler_address(value) == value


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.bad_input
def test_scheduler_without_the_dask_executor_is_refused(tmp_path, study_file, capsys):
    _main_fails(capsys, ["run", str(study_file), "--scheduler", "tcp://127.0.0.1:8786", "--out",
                         str(tmp_path / "o")],
                "--scheduler tcp://127.0.0.1:8786: only used with --executor dask")
    assert not (tmp_path / "o").exists()


@pytest.mark.bad_input
def test_an_unreachable_scheduler_is_one_line_before_anything_is_written(tmp_path, study_file):
    pytest.importorskip("distributed")
    port = _closed_port()
    r = _cli("run", str(study_file), "--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{port}",
             "--out", str(tmp_path / "o"), cwd=tmp_path)
    _one_line_exit_2(r, f"--scheduler tcp://127.0.0.1:{port}: cannot connect to 127.0.0.1 port "
                        f"{port}")
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.bad_input
def test_a_failed_dask_connection_is_an_mpcbench_error(tmp_path, monkeypatch):
    """The runner's own connection (after the CLI's check, or from Python) fails with one line."""
    pytest.importorskip("distributed")
    import dask

    from mpcbench.study import executors
    from mpcbench.study.runner import run_study

    monkeypatch.setattr(executors, "SCHEDULER_TIMEOUT", "1s")  # not the runner's 10 s
    study = parse_study(BASE)
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(MpcbenchError, match="cannot connect") as exc:
        run_study(study, tmp_path / "o", executor="dask",
                  scheduler=f"tcp://127.0.0.1:{_closed_port()}", progress=False)
    assert "\n" not in str(exc.value)


# ------------------------------------------------------------------------ bounded grids
@pytest.mark.bad_input
def test_more_seeds_than_a_sweep_has_points_are_refused():
    _fails(_study(study=f"seeds = {list(range(1001))}"),
           "study.seeds: expected at most 1000 seeds, got 1001")


@pytest.mark.bad_input
def test_a_study_above_the_run_limit_is_refused_with_the_count_and_the_flag(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(_study(controller='type = "mpc-smc"\nbackends = ["daqp", "osqp", "clarabel"]'))
    r = _cli("run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--max-runs", "2",
             cwd=tmp_path)
    _one_line_exit_2(r, "3 runs, more than the limit of 2; give --max-runs 3")
    assert not (tmp_path / "o").exists()
    r = _cli("run", str(path), "--out", str(tmp_path / "o"), "--max-runs", "0", cwd=tmp_path)
    _one_line_exit_2(r, "--max-runs: expected a positive integer, got '0'")


@pytest.mark.bad_input
def test_a_flight_of_more_plant_steps_than_the_limit_is_refused(tmp_path):
    _fails(_study(study="dt = 1e-9"), "study.duration: expected at most 2000000 plant steps")
    r = _cli("simulate", "--dt", "1e-300", "--duration", "1", cwd=tmp_path)
    _one_line_exit_2(r, "--duration 1 --dt 1e-300: 1e+300 plant steps, expected at most 2000000")
    (tmp_path / "file").write_text("")
    r = _cli("simulate", "--duration", "0.1", "--out", str(tmp_path / "file" / "o"), cwd=tmp_path)
    _one_line_exit_2(r, "--out")  # checked before the flight, not after it


@pytest.mark.bad_input
@pytest.mark.parametrize("text, needle", [
    (BASE.replace("duration = 1.0", "duraton = 1.0"),
     "study.duraton: expected one of the keys"),
    (BASE.replace('type = "smc"', CASCADE.replace('"daqp"', '"daqpp"')),
     "unknown backend 'daqpp' (did you mean 'daqp'?)"),
    (BASE.replace('metrics = ["rmse_z"]', 'metrics = ["rmse_z", "rmse_xx"]'),
     "tables[0].metrics[1]: expected a metric name (docs/metrics.md; did you mean 'rmse_x'?)"),
    (BASE.replace('name = "hover"\nreference', 'name = "hover"\nreferense'),
     "did you mean 'reference'?"),
])
def test_a_near_miss_gets_a_did_you_mean(text, needle):
    msg = _fails(text, needle)
    if "duraton" in text:
        assert msg.endswith("(unknown key; did you mean 'duration'?)")


def test_dry_run_checks_shows_the_grid_and_writes_nothing(tmp_path, study_file, capsys):
    out = tmp_path / "o"
    before = _tree(tmp_path)
    assert main(["run", str(study_file), "--dry-run", "--workers", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "v: 1 runs of 1 s" in text and "| smc | tuned | - | 1 | 1 |" in text
    assert "estimated wall time on 2 workers: about" in text and "nothing was run" in text
    assert _tree(tmp_path) == before  # not even the results folder
    # a bad study is refused as without --dry-run
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("duration = 1.0", "duraton = 1.0"))
    _main_fails(capsys, ["run", str(bad), "--dry-run"], "did you mean 'duration'?")


def test_studies_lists_an_expected_wall_time(capsys):
    assert main(["studies"]) == 0
    text = capsys.readouterr().out
    assert "wall (2 cores, est.)" in text and "~" in text
