"""RotorPy's Multirotor as an alternative plant (optional extra ``rotorpy``)."""

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from mpcbench import StudyError
from mpcbench.control.geometric import GeometricController
from mpcbench.control.standalone import StandaloneSMC
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.plant import rk4_step
from mpcbench.model.references import make_reference
from mpcbench.model.rotorpy_plant import (
    DrydenGusts,
    RotorpyPlant,
    from_rotorpy_state,
    rotorpy_params,
    to_rotorpy_state,
)
from mpcbench.simulation.simulate import simulate
from mpcbench.study.parse import parse_study


def test_state_conversion_round_trips():
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.normal(size=12)
        x[3:5] = rng.uniform(-1.2, 1.2, 2)
        x[5] = rng.uniform(-10, 10)
        y = from_rotorpy_state(to_rotorpy_state(x, np.zeros(4)), yaw_prev=x[5] + 0.5)
        np.testing.assert_allclose(y, x, atol=1e-12)


def test_mixer_maps_onto_rotorpys_allocation():
    from rotorpy.vehicles.multirotor import Multirotor

    p = QuadrotorParams(kappa=0.05)
    veh = Multirotor(rotorpy_params(p), control_abstraction="cmd_motor_thrusts")
    np.testing.assert_allclose(veh.f_to_TM, p.mixer, atol=1e-15)


@pytest.mark.parametrize("thrusts", [[3.6, 3.4, 3.5, 3.55], [3.7, 3.5, 3.6, 3.45]])
def test_open_loop_agrees_with_mpcbenchs_plant_without_aero_and_motor_dynamics(thrusts):
    """Rotor thrusts held, aerodynamics and motor dynamics off: the two plants fly the same
    trajectory to integration accuracy (RotorPy's RK45 at tight tolerances, ours RK4 at 1 ms)."""
    p = QuadrotorParams(kappa=0.03)
    plant = RotorpyPlant(p, aero=False, motor_dynamics=False, rtol=1e-11, atol=1e-12)
    x0 = np.zeros(12)
    x0[3:6] = 0.1, -0.05, 0.3
    x0[6:9] = 1.0, -0.5, 0.2
    x0[9:12] = 0.2, 0.1, -0.3
    plant.reset(x0)
    F = np.array(thrusts)
    x = x0.copy()
    dt = 1e-3
    worst = 0.0
    for k in range(1000):
        x = rk4_step(x, F, dt, p)
        xr, Fm = plant.step(F, dt, k * dt)
        worst = max(worst, float(np.abs(xr - x).max()))
    np.testing.assert_allclose(Fm, F, rtol=1e-12)
    assert abs(x[5] - x0[5]) > 0.05 and np.linalg.norm(x[:3]) > 0.5  # it did move and turn
    assert worst < 1e-7, worst


def test_aerodynamics_and_motor_dynamics_change_the_flight():
    p = QuadrotorParams()
    ref = make_reference("helix")
    logs = [simulate(GeometricController(p), ref, duration=3.0, dt=0.005,
                     plant_model=RotorpyPlant(p, aero=a, motor_dynamics=m))
            for a, m in ((False, False), (True, True))]
    ideal = simulate(GeometricController(p), ref, duration=3.0, dt=0.005)
    assert np.abs(logs[0].state - ideal.state).max() < 1e-4
    assert np.abs(logs[1].state - ideal.state).max() > 1e-2


def test_dryden_gusts_are_seeded_and_match_rotorpys_filter():
    import sys
    import types

    sys.modules.setdefault("torch", types.ModuleType("torch"))  # only imported at the top
    from rotorpy.wind.dryden_utils import DrydenWind

    np.random.seed(5)
    theirs = DrydenWind(1.0, 0.0, -0.5, 1.0, 0.8, 0.4, altitude=3.0)
    ours = DrydenGusts((1.0, 0.0, -0.5), (1.0, 0.8, 0.4), 3.0)
    draws = np.random.RandomState(5).uniform(-1, 1, (200, 3))
    for u in draws:
        np.testing.assert_allclose(ours.step(0.005, u), theirs.getWind(0.005), atol=1e-12)
    a, b, c = (DrydenGusts(sigma=(1, 1, 1), seed=s) for s in (1, 1, 2))
    wa, wb, wc = ([g.step(0.01) for _ in range(50)] for g in (a, b, c))
    np.testing.assert_array_equal(wa, wb)
    assert not np.array_equal(wa, wc)


def test_closed_loop_in_dryden_wind():
    p = QuadrotorParams()
    wind = {"name": "dryden", "mean": [2.0, 0.0, 0.0], "sigma": [1.0, 1.0, 0.5]}
    for ctrl in (StandaloneSMC(p), GeometricController(p)):
        log = simulate(ctrl, make_reference("helix"), duration=8.0, dt=0.005,
                       plant_model=RotorpyPlant(p, wind=wind), seed=2)
        assert log.status.value == "completed"
        assert np.linalg.norm(log.position_error[-200:], axis=1).max() < 0.5


STUDY = """
[study]
name = "r"
duration = 1.0
seeds = [0, 1]
[[controllers]]
type = "se3"
[[scenarios]]
name = "rotorpy"
reference = "helix"
plant = { model = "rotorpy", dt = 0.005, wind = { name = "dryden", sigma = 1.0 } }
[[tables]]
name = "t"
metrics = ["rmse_x"]
"""


def test_a_rotorpy_scenario_in_a_study():
    runs = parse_study(STUDY).runs()
    assert [r.run_id for r in runs] == ["se3.-.-.rotorpy.s0", "se3.-.-.rotorpy.s1"]
    from mpcbench.study.runner import execute_run

    row = execute_run(runs[0])["row"]
    assert row["status"] == "completed", row.get("reason")


@pytest.mark.parametrize("old, new, needle", [
    ('model = "rotorpy", ', 'model = "gazebo", ', "plant.model: expected \"rotorpy\""),
    ('dt = 0.005', 'dt = 0.003', "plant.dt: expected a step that divides the period"),
    ('name = "dryden", sigma = 1.0', 'name = "gust"', "wind.name must be one of"),
    ('sigma = 1.0', 'sigmas = 1.0', "unknown key wind.sigmas"),
    ('model = "rotorpy", dt = 0.005, ', '', "plant.wind: expected a key only of plant.model"),
])
def test_bad_rotorpy_plants_are_one_line_errors(old, new, needle):
    with pytest.raises(StudyError, match=needle.replace("(", r"\(").replace(".", r"\.")):
        parse_study(STUDY.replace(old, new))
