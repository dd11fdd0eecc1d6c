"""The seed's quadrotor as the first system, and RotorPy as a registered plant of it.

The quadrotor is flown by its own simulator (:func:`mpcbench.simulation.simulate.simulate`: the
compiled SMC inner loop and rigid body at 1 kHz under the controller types ``smc``,
``mpc-smc``, ``nmpc`` and ``se3``), not by the generic loop of the other systems: a scenario that
names no system, or ``system = "quadrotor"``, flies it, with the scenario keys of
``docs/studies.md``. Its plants besides mpcbench's own rigid body are :attr:`Quadrotor.plants`:
``rotorpy``, RotorPy's ``Multirotor`` (``docs/rotorpy.md``), named by a scenario's
``plant.model``.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.systems.base import ExternalPlant, System

__all__ = ["ROTORPY", "Quadrotor"]

_WIND = "a table { name = \"constant\" | \"sinusoid\" | \"dryden\", ... }"


def _validate_rotorpy(plant: dict, disturbance: dict) -> None:
    """RotorPy's keys of a scenario's plant table (see :data:`ROTORPY`)."""
    from mpcbench.model.rotorpy_plant import RotorpyPlant

    for k in ("aero", "motor_dynamics"):
        if k in plant and not isinstance(plant[k], bool):
            raise ParameterError(f"{k}: expected true or false, got {plant[k]!r}")
    if "dt" in plant and (isinstance(plant["dt"], bool)
                          or not isinstance(plant["dt"], (int, float)) or not plant["dt"] > 0):
        raise ParameterError(f"dt: expected a positive number, got {plant['dt']!r}")
    if disturbance.get("name", "none") != "none":
        raise ParameterError(f"disturbance: expected \"none\" with plant.model = \"rotorpy\" "
                             f"(give the plant a wind instead), got "
                             f"{disturbance.get('name')!r}")
    if "gravity" in plant and plant["gravity"] != 9.81:
        raise ParameterError(f"gravity: expected 9.81 (RotorPy's, fixed) with plant.model = "
                             f"\"rotorpy\", got {plant['gravity']!r}")
    wind = plant.get("wind", {"name": "none"})
    if not isinstance(wind, dict):
        raise ParameterError(f"wind: expected {_WIND}, got {wind!r}")
    RotorpyPlant._check_wind(wind)


def _build_rotorpy(airframe, plant: dict):
    from mpcbench.model.rotorpy_plant import RotorpyPlant

    return RotorpyPlant(airframe, aero=plant.get("aero", True),
                        motor_dynamics=plant.get("motor_dynamics", True), wind=plant.get("wind"))


#: RotorPy's ``Multirotor`` as the quadrotor's plant (``plant.model = "rotorpy"``)
ROTORPY = ExternalPlant(
    name="rotorpy",
    description="RotorPy's Multirotor (aerodynamic drag, motor dynamics, wind; docs/rotorpy.md)",
    keys=frozenset({"aero", "motor_dynamics", "wind", "dt"}), distribution="rotorpy",
    install="pip install 'mpcbench[rotorpy]'", validate=_validate_rotorpy, build=_build_rotorpy)


class Quadrotor(System):
    name = "quadrotor"
    description = ("the seed's 6-DoF quadrotor: rigid body, rotor limits, SMC inner loop at 1 kHz "
                   "(its own simulator)")
    source = ("the seed paper (SSA-optimised MPC-SMC cascade for 6-DoF quadrotor trajectory "
              "tracking); docs/deviations.md")
    state_names = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
    input_names = ("F1", "F2", "F3", "F4")
    dt = 0.01
    duration = 60.0
    horizon = 100
    own_simulator = True
    plants: ClassVar[Mapping[str, ExternalPlant]] = MappingProxyType({"rotorpy": ROTORPY})
    #: the inner step of the plant (s) when :meth:`plant_step` is used directly
    inner_dt: ClassVar[float] = 1e-3

    def __init__(self, **params) -> None:
        super().__init__(**params)
        from mpcbench.model.params import QuadrotorParams

        self.airframe = QuadrotorParams()

    def initial_state(self):
        return np.zeros(12)

    def input_bounds(self):
        a = self.airframe
        assert a.thrust_max is not None  # set by QuadrotorParams.__post_init__
        return np.full(4, float(a.thrust_min)), np.full(4, float(a.thrust_max))

    def plant_step(self, x, u, w):
        """The seed's rigid body over one outer period (ten RK4 steps of 1 ms, thrusts held)."""
        from mpcbench.model.plant import rk4_step

        for _ in range(round(self.dt / self.inner_dt)):
            x = rk4_step(x, u, self.inner_dt, self.airframe)
        return x

    def linear_ocp(self, t, x, guess, horizon):
        raise ParameterError("the quadrotor's MPC is the mpc-smc cascade's velocity-loop OCP "
                             "(mpcbench.control.mpc); the quadrotor is flown by its own simulator")
