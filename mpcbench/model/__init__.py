"""The quadrotor model: parameters, kinematics, the 6-DoF plant, the SMC inner loop,
references and disturbances.

``params`` (airframe, packed layout) -> ``kinematics`` (rotation, Euler rates, flat attitude)
-> ``plant`` (Newton-Euler dynamics, RK4) and ``smc`` (sliding-mode force/torque loop, its
gains and the packed command it runs on); ``references`` and ``disturbances`` are the
scenario's inputs; ``sensors`` (measurement noise, delay and the Kalman filter between plant and
controllers) and ``rotorpy_plant`` (RotorPy's Multirotor as the plant, the optional extra
``rotorpy``). Nothing here knows about optimisers, studies or benchmarks.
"""

from mpcbench.model.disturbances import (
    ConstantDisturbance,
    Disturbance,
    FunctionDisturbance,
    NoDisturbance,
    SeedDisturbance,
    SumOfTerms,
    make_disturbance,
)
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.plant import Quadrotor, rk4_step, state_derivative
from mpcbench.model.references import (
    Helix,
    Hover,
    Lemniscate,
    Reference,
    RefSample,
    Step,
    make_reference,
)
from mpcbench.model.smc import SMC, SMCGains

__all__ = ["SMC", "ConstantDisturbance", "Disturbance", "FunctionDisturbance", "Helix", "Hover",
           "Lemniscate", "NoDisturbance", "Quadrotor", "QuadrotorParams", "RefSample", "Reference",
           "SMCGains", "SeedDisturbance", "Step", "SumOfTerms", "make_disturbance",
           "make_reference", "rk4_step", "state_derivative"]
