"""Measurement noise, delay and the Kalman filter between the plant and the controllers."""

import numpy as np
import pytest
from scipy import stats

from mpcbench import ParameterError, StudyError
from mpcbench.control.standalone import StandaloneSMC
from mpcbench.model.kinematics import rotation_matrix
from mpcbench.model.references import Reference, RefSample, make_reference
from mpcbench.model.sensors import SensorModel
from mpcbench.simulation.simulate import simulate
from mpcbench.study.parse import parse_study
from mpcbench.study.runner import spec_dict


class Line(Reference):
    """A straight line at constant velocity from the origin."""

    name = "line"

    def evaluate(self, t) -> RefSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v = np.array([1.0, 0.5, 0.2])
        z, z1 = np.zeros((t.size, 3)), np.zeros(t.size)
        return RefSample(t, t[:, None] * v, np.tile(v, (t.size, 1)), z, z.copy(), z1, z1.copy(),
                         z1.copy())


def _inertial_velocity(x):
    return rotation_matrix(*x[3:6]) @ x[6:9]


def test_kalman_filter_is_consistent_on_a_straight_line():
    """Average NEES of position and velocity (6 degrees of freedom) over independent runs and
    well separated times lies in the two-sided 95 % chi-square interval."""
    sensors = SensorModel(position=0.05, velocity=0.1, attitude=0.01, rates=0.02,
                          acceleration_noise=0.002)
    nees = []
    for seed in range(50):
        log = simulate(StandaloneSMC(), Line(), duration=10.0, sensors=sensors, seed=seed)
        assert log.status.value == "completed"
        for k in range(2000, len(log.t), 2000):  # 2 s apart: nearly independent errors
            x, e = log.state[k], log.estimate[k]
            dv = _inertial_velocity(e) - _inertial_velocity(x)
            total = 0.0
            for i in range(3):
                p00, p01, p11 = log.estimate_cov[k, 3 * i:3 * i + 3]
                d = np.array([e[i] - x[i], dv[i]])
                total += d @ np.linalg.solve(np.array([[p00, p01], [p01, p11]]), d)
            nees.append(total)
    n = len(nees)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * n) / n
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_the_filter_beats_the_raw_measurement():
    kw = {"position": 0.05, "velocity": 0.1, "attitude": 0.005, "rates": 0.01}
    errs = {}
    for est in ("kalman", "none"):
        log = simulate(StandaloneSMC(), Line(), duration=5.0, sensors=SensorModel(estimator=est,
                                                                                  **kw), seed=3)
        errs[est] = np.sqrt(np.mean((log.estimate[:, :3] - log.state[:, :3]) ** 2))
    assert errs["none"] == pytest.approx(0.05, rel=0.1)
    assert errs["kalman"] < 0.3 * errs["none"]


def test_noise_is_seeded():
    sensors = SensorModel(position=0.02, velocity=0.05, attitude=0.005, rates=0.02, delay=3)
    ref = make_reference("helix")
    a, b, c = (simulate(StandaloneSMC(), ref, duration=2.0, sensors=sensors, seed=s)
               for s in (7, 7, 8))
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    assert not np.array_equal(a.state, c.state)


def test_delay_without_noise_shows_the_state_of_delay_steps_ago():
    d = 7
    log = simulate(StandaloneSMC(), make_reference("helix"), duration=1.0,
                   sensors=SensorModel(delay=d, estimator="none"))
    np.testing.assert_allclose(log.estimate[d:, :6], log.state[:-d, :6], atol=1e-12)
    np.testing.assert_allclose(log.estimate[d:, 9:], log.state[:-d, 9:], atol=1e-12)
    for k in (d, 300, len(log.t) - 1):
        np.testing.assert_allclose(_inertial_velocity(log.estimate[k]),
                                   _inertial_velocity(log.state[k - d]), atol=1e-12)


def test_kalman_without_noise_follows_the_true_state_and_predicts_over_the_delay():
    ref = make_reference("helix")
    log = simulate(StandaloneSMC(), ref, duration=3.0, sensors=SensorModel(delay=20))
    assert np.abs(log.estimate[:, :3] - log.state[:, :3]).max() < 1e-3  # 20 ms predicted
    assert np.abs(log.estimate[20:, 3:6] - log.state[:-20, 3:6]).max() < 1e-12  # measured
    log = simulate(StandaloneSMC(), ref, duration=3.0, sensors=SensorModel())
    ideal = simulate(StandaloneSMC(), ref, duration=3.0)
    assert np.abs(log.state - ideal.state).max() < 1e-6


@pytest.mark.parametrize("kw, word", [({"position": -1.0}, "position"), ({"delay": 1.5}, "delay"),
                                      ({"estimator": "ekf"}, "estimator"),
                                      ({"acceleration_noise": 0.0}, "acceleration_noise")])
def test_bad_sensor_settings_name_the_key(kw, word):
    with pytest.raises(ParameterError, match=word):
        SensorModel(**kw)


STUDY = """
[study]
name = "s"
duration = 1.0
seeds = [0, 1]
[[controllers]]
type = "smc"
[[scenarios]]
name = "ideal"
reference = "helix"
[[scenarios]]
name = "noisy"
reference = "helix"
sensors = { position = 0.01, delay = 2 }
[[tables]]
name = "t"
metrics = ["rmse_x"]
"""


def test_a_noisy_scenario_runs_once_per_seed_and_ideal_specs_are_unchanged():
    runs = parse_study(STUDY).runs()
    assert [r.run_id for r in runs] == ["smc.tuned.-.ideal", "smc.tuned.-.noisy.s0",
                                        "smc.tuned.-.noisy.s1"]
    assert "sensors" not in spec_dict(runs[0])["scenario"]
    assert spec_dict(runs[1])["scenario"]["sensors"] == {"position": 0.01, "delay": 2}


def test_bad_sensors_in_a_study_are_one_line_errors():
    with pytest.raises(StudyError, match=r"scenarios\[1\]\.sensors: unknown sensor key 'pos'"):
        parse_study(STUDY.replace("position = 0.01", "pos = 0.01"))
