"""The one compiled loop (mpcbench.simulation.loop): the same loop flies the quadrotor on its
compiled plant and on a plant stepped in Python, and every system through its plant_step."""

import numpy as np
import pytest

from mpcbench.control.standalone import StandaloneSMC
from mpcbench.model.disturbances import NoDisturbance
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.plant import nb_step
from mpcbench.model.references import Helix
from mpcbench.model.sensors import SensorModel
from mpcbench.simulation import loop
from mpcbench.simulation.simulate import simulate
from mpcbench.simulation.system_loop import fly
from mpcbench.systems.base import SystemContractError
from mpcbench.systems.registry import get_system


class _OwnPlantInPython:
    """mpcbench's own plant (its compiled step, motor lag and RK4) stepped from Python, as an
    external plant is: the loop's Python path must fly exactly what its compiled path flies."""

    def __init__(self, params: QuadrotorParams, n: int):
        self.pp = params.as_array()
        self.dist = np.zeros((2 * n + 1, 6))
        self.hover = params.hover_thrust
        self.calls = 0

    def reset(self, x0, seed):
        self.x = x0.copy()
        self.Fact = np.full(4, self.hover)

    def step(self, thrusts, dt, t):
        k = round(t / dt)
        xn, Fm = np.empty(12), np.empty(4)
        nb_step(self.pp, self.Fact, self.x, np.array(thrusts), self.dist, k, dt, xn, Fm)
        self.x = xn
        self.calls += 1
        return xn.copy(), Fm


def _smc():
    return StandaloneSMC()


@pytest.mark.parametrize("tau", [0.0, 0.03])
@pytest.mark.parametrize("sensors", [None, SensorModel(position=0.01, velocity=0.02, delay=2)])
def test_a_plant_stepped_in_python_flies_exactly_the_compiled_plant(tau, sensors):
    params = QuadrotorParams(motor_time_constant=tau)
    ref = Helix()
    compiled = simulate(_smc(), ref, plant=params, duration=2.0, sensors=sensors, seed=3)
    twin = _OwnPlantInPython(params, 2000)
    python = simulate(_smc(), ref, plant=params, duration=2.0, sensors=sensors, seed=3,
                      plant_model=twin)
    assert twin.calls == 2000  # every inner step went through Python
    for name in ("state", "thrust_cmd", "thrust", "attitude_cmd"):
        np.testing.assert_array_equal(getattr(python, name), getattr(compiled, name), name)
    if sensors is not None:
        np.testing.assert_array_equal(python.estimate, compiled.estimate)
    assert not loop._PYTHON_STEPS  # the flight's Python step is unregistered


def test_an_exception_in_a_python_step_leaves_the_loop_and_unregisters_it():
    class Breaks(_OwnPlantInPython):
        def step(self, thrusts, dt, t):
            if t >= 0.5:
                raise RuntimeError("plant broke at 0.5 s")
            return super().step(thrusts, dt, t)

    with pytest.raises(RuntimeError, match=r"plant broke at 0\.5 s"):
        simulate(_smc(), Helix(), duration=2.0, plant_model=Breaks(QuadrotorParams(), 2000))
    assert not loop._PYTHON_STEPS


def test_bind_skips_the_dispatch_and_runs_the_same_loop():
    x = np.zeros(3)
    log = loop.Log.empty(4, x, 2, 0)
    seen = []

    def step(k, x, u, x_next, u_acting):
        seen.append((k, u.copy()))
        x_next[:] = x + 1.0
        u_acting[:] = 2 * u

    with loop.python_step(step) as h:
        plant = loop.Plant(loop.PLANT_PYTHON, h, np.zeros(0), np.zeros(0), np.zeros((4, 0)),
                           np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.full(3, 2.5))
        inner, sens = loop.no_inner(), loop.no_sensing(x)
        cmd = np.array([0.5, 7.0])
        run = loop.bind(x, cmd, 0, 0, 0, 0.1, plant, inner, sens, log)
        assert run is not loop.run_steps  # the compiled entry point itself
        done = run(x, cmd, 0, 0, 4, 0.1, plant, inner, sens, log)
    # saturated to [-1, 1]; the third state passes |x| <= 2.5 and the loop stops there
    assert done == 3 and [k for k, _ in seen] == [0, 1, 2]
    np.testing.assert_array_equal(seen[0][1], [0.5, 1.0])
    np.testing.assert_array_equal(log.u_cmd[:3], [[0.5, 1.0]] * 3)
    np.testing.assert_array_equal(log.u[:3], [[1.0, 2.0]] * 3)
    np.testing.assert_array_equal(log.x[:4, 0], [0.0, 1.0, 2.0, 3.0])
    assert np.isnan(log.x[4]).all()


def test_a_system_flies_through_the_compiled_loop_as_the_python_loop_did():
    """The masses (a random disturbance every step) flown by the loop, against the loop written
    out in Python: the same draws in the same order, the same saturation, the same states."""
    system = get_system("masses")

    class Hold:
        name = "hold"

        def step(self, t, x):
            return np.full(3, 0.8 * np.sin(t)), {}

    log = fly(system, Hold(), duration=20.0, seed=7)
    rng = np.random.default_rng(7)
    lo, hi = system.input_bounds()
    x = system.initial_state()
    for k in range(len(log.t)):
        u = np.clip(np.full(3, 0.8 * np.sin(k * system.dt)), lo, hi)
        np.testing.assert_array_equal(log.u[k], u)
        x = system.plant_step(x, u, system.disturbance(rng, k))
        np.testing.assert_array_equal(log.x[k + 1], x)
    assert len(log.t) == 40 and log.status == "completed"


def test_a_disturbance_that_changes_size_is_a_contract_error():
    system = get_system("masses")

    def ragged(rng, k):
        return np.zeros(12 if k < 3 else 6)

    system.disturbance = ragged

    class Zero:
        def step(self, t, x):
            return np.zeros(3), {}

    with pytest.raises(SystemContractError, match=r"disturbance\(rng, k\): step 3 gave 6 values, "
                                                  r"step 0 12"):
        fly(system, Zero(), duration=5.0)


def test_nothing_is_left_registered_after_flights():
    system = get_system("masses")

    class Zero:
        def step(self, t, x):
            return np.zeros(3), {}

    fly(system, Zero(), duration=2.0)
    simulate(_smc(), Helix(), duration=0.1, disturbance=NoDisturbance())
    assert not loop._PYTHON_STEPS
