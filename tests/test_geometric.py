"""The geometric SE(3) controller (Lee, Leok, McClamroch) as a baseline controller type."""

import numpy as np
import pytest

from mpcbench import ParameterError
from mpcbench.control.geometric import GeometricController
from mpcbench.control.registry import controller_type
from mpcbench.model.disturbances import make_disturbance
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import make_reference
from mpcbench.simulation.simulate import simulate
from mpcbench.study.parse import parse_study


def test_se3_tracks_the_helix_from_rest():
    log = simulate(GeometricController(), make_reference("helix"), duration=20.0)
    assert log.status.value == "completed"
    err = np.linalg.norm(log.position_error, axis=1)
    assert err[:2000].max() > 0.1  # it starts at rest, off the reference's velocity
    assert err[10000:].max() < 1e-6  # exponential convergence on the ideal plant


def test_se3_rejects_the_seed_disturbance_to_a_small_error():
    plant = QuadrotorParams(kappa=0.05)
    log = simulate(GeometricController(plant), make_reference("helix"), plant=plant,
                   disturbance=make_disturbance("seed"), duration=30.0)
    assert log.status.value == "completed"
    assert np.linalg.norm(log.position_error[10000:], axis=1).max() < 0.2


def test_se3_attitude_loop_recovers_from_a_large_tilt():
    x0 = np.zeros(12)
    x0[3], x0[4], x0[5] = 0.8, -0.6, 2.0
    log = simulate(GeometricController(), make_reference("hover"), duration=5.0, state0=x0)
    assert log.status.value == "completed"
    assert np.abs(log.state[-1, 3:5]).max() < 1e-3
    assert np.linalg.norm(log.state[-1, :3]) < 1e-2


@pytest.mark.parametrize("kw", [{"k_x": -1.0}, {"k_r": 0.0}, {"period": float("nan")}])
def test_bad_gains_name_themselves(kw):
    with pytest.raises(ParameterError, match=next(iter(kw))):
        GeometricController(**kw)


def test_se3_is_a_controller_type_of_studies():
    ctype = controller_type("se3")
    assert not ctype.presets and not ctype.backend_kinds
    study = parse_study("""
[study]
name = "g"
duration = 1.0
[[controllers]]
type = "se3"
[[scenarios]]
name = "helix"
reference = "helix"
[[tables]]
name = "t"
metrics = ["rmse_x"]
""")
    assert [r.run_id for r in study.runs()] == ["se3.-.-.helix"]
