"""The standalone-SMC baseline: a controller without an optimiser.

The MPC-SMC cascade lives in :mod:`mpcbench.control.cascade`, the NMPC baseline in
:mod:`mpcbench.control.nmpc`.
"""

from __future__ import annotations

import math

import numpy as np

from mpcbench.control.base import Command, Controller
from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import nb_rotation
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Reference
from mpcbench.model.smc import SMC, SMCGains

__all__ = ["StandaloneSMC"]


class StandaloneSMC(Controller):
    """The seed's "standalone SMC that uses only velocity error feedback".

    No MPC: the velocity command is the reference velocity plus a proportional
    correction of the position error, ``V_d = V_ref + k_p (X_ref - X)``, with
    ``a_d = a_ref + k_p (V_ref - V)`` fed forward and used to ramp the command
    between outer steps. The SMC inner loop does the rest.

    Parameters
    ----------
    believed : QuadrotorParams, optional
        The parameters the SMC believes in (default: the seed's airframe).
    gains : SMCGains, optional
        Default: :meth:`SMCGains.tuned` (the seed's gains are ``SMCGains.seed()``).
    position_gain : float
        k_p (1/s).
    period : float
        Outer-loop period (s).
    """

    name = "smc"
    inner: SMC  # always set

    def __init__(self, believed: QuadrotorParams | None = None, gains: SMCGains | None = None,
                 position_gain: float = 1.0, period: float = 0.01) -> None:
        if not (position_gain > 0 and math.isfinite(position_gain)):
            raise ParameterError(f"position_gain must be positive, got {position_gain!r}")
        if not period > 0:
            raise ParameterError(f"period must be positive, got {period!r}")
        self.inner = SMC(believed, gains or SMCGains.tuned())
        self.position_gain = float(position_gain)
        self.period = float(period)
        self._T = np.empty((3, 3))

    def step(self, t: float, state: np.ndarray, reference: Reference) -> Command:
        r = reference.evaluate(t)
        nb_rotation(state[3], state[4], state[5], self._T)
        V = self._T @ state[6:9]
        kp = self.position_gain
        v_cmd = r.vel[0] + kp * (r.pos[0] - state[:3])
        a_cmd = r.acc[0] + kp * (r.vel[0] - V)
        return Command(velocity=v_cmd, acceleration=a_cmd, yaw=float(r.yaw[0]),
                       yaw_rate=float(r.yaw_rate[0]))

    def describe(self) -> dict:
        return {"name": self.name, "period": self.period, "position_gain": self.position_gain,
                **self.inner.describe()}
