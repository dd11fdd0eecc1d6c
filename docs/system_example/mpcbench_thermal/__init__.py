"""Two heated rooms of a building as an mpcbench system: an example plugin in a separate package,
written from mpcbench's docs/systems.md alone.

A two-node RC thermal network: each room is a heat capacity C (J/K), joined to the outside by a
resistance R_out (K/W) and to the other room by R_12, and heated by its own heater of at most
5 kW::

    C dT1/dt = (T_out - T1) / R_out + (T2 - T1) / R_12 + 1000 q1
    C dT2/dt = (T_out - T2) / R_out + (T1 - T2) / R_12 + 1000 q2        (q in kW)

The outdoor temperature follows a daily sine (5 +/- 5 degC, coldest at 4 am), known to the MPC
as a forecast: it enters the OCP as the affine term c_k. The sun adds a random gain to room 1
(uniform on [0, 0.3] kW per 5-minute step, unknown to the MPC). The set point is 21 degC from
7 am to 10 pm and 17 degC at night; both rooms must stay at or above 16 degC. The weights trade
one degree of error against 10 kW of heating.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from mpcbench.systems import LinearOCP, System

__all__ = ["TwoRoomThermal"]

DAY = 86400.0


class TwoRoomThermal(System):
    name = "thermal"
    description = "two heated rooms of a building, an RC network (2 states, 2 inputs)"
    source = "a two-node RC (resistance-capacitance) thermal network; mpcbench's example plugin"
    state_names = ("T1", "T2")
    input_names = ("q1", "q2")
    dt = 300.0              # 5 minutes
    duration = 2 * DAY
    horizon = 24            # 2 hours
    metrics = {"energy_kwh": "heating energy of both rooms over the flight (kWh)",
               "comfort_violation_max": "largest shortfall below 16 degC (K)"}

    @classmethod
    def parameters(cls):
        return {"capacity": 3.0e6, "r_out": 5.0e-3, "r_12": 2.0e-3, "q_max": 5.0, "sun": 0.3}

    def __init__(self, **params):
        super().__init__(**params)
        C, ro, r12 = (float(self.params[k]) for k in ("capacity", "r_out", "r_12"))
        Ac = np.array([[-1 / ro - 1 / r12, 1 / r12], [1 / r12, -1 / ro - 1 / r12]]) / C
        Bc = np.hstack([np.eye(2) * 1000.0 / C, np.full((2, 1), 1 / (ro * C))])  # [q1 q2 T_out]
        M = np.zeros((5, 5))  # zero-order hold of x' = Ac x + Bc [q; T_out]
        M[:2, :2], M[:2, 2:] = Ac, Bc
        E = expm(M * self.dt)
        self.A, self.B, self.b_out = E[:2, :2], E[:2, 2:4], E[:2, 4]

    @staticmethod
    def outdoor(t):
        return 5.0 - 5.0 * np.cos(2 * np.pi * (np.asarray(t) - 4 * 3600.0) / DAY)

    def initial_state(self):
        return np.array([18.0, 18.0])

    def input_bounds(self):
        return np.zeros(2), np.full(2, float(self.params["q_max"]))

    def state_bounds(self):
        return np.full(2, 16.0), np.full(2, np.inf)

    def disturbance(self, rng, k):
        """``[sun on room 1, sun on room 2 (none), outdoor temperature]`` of step ``k``: the plant
        knows time only through what the disturbance brings it."""
        return np.array([rng.uniform(0.0, float(self.params["sun"])), 0.0,
                         self.outdoor(k * self.dt)])

    def plant_step(self, x, u, w):
        return self.A @ x + self.B @ (u + w[:2]) + self.b_out * w[2]

    def reference(self, t):
        hour = (t % DAY) / 3600.0
        return np.full(2, 21.0 if 7.0 <= hour < 22.0 else 17.0), np.zeros(2)

    def linear_ocp(self, t, x, guess, horizon):
        times = t + self.dt * np.arange(horizon + 1)
        x_ref = np.array([self.reference(s)[0] for s in times])
        c = np.outer(self.outdoor(times[:-1]), self.b_out)  # the forecast, stage by stage
        lo, hi = self.input_bounds()
        x_lo, x_hi = self.state_bounds()
        return LinearOCP(self.A, self.B, x, np.eye(2), 0.1 * np.eye(2), horizon, c=c,
                         x_ref=x_ref, u_lo=lo, u_hi=hi, x_lo=x_lo, x_hi=x_hi,
                         time_invariant=True)

    def own_metrics(self, t, x, u):
        return {"energy_kwh": float(u.sum() * self.dt / 3600.0),
                "comfort_violation_max": float(max(0.0, (16.0 - x).max()))}
