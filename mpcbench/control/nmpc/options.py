"""The NMPC's optimal-control problem as options: horizon, step, weights, disturbance estimation.

:class:`NMPCOptions` is shared by every NMPC backend (the ``Options`` of a backend on this
formulation derive from it, adding the method's own settings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from mpcbench.model.params import QuadrotorParams

__all__ = ["NMPCOptions"]


@dataclass(frozen=True)
class NMPCOptions:
    """The optimal-control problem (shared by both methods). Weights multiply squared SI errors."""

    believed: QuadrotorParams | None = None
    """The parameters the controller's model uses (default: the seed's airframe)."""
    horizon: int = 20
    """Number of shooting intervals N."""
    step: float = 0.05
    """Interval length h (s); also the controller period."""
    horizon_time: float = 0.0
    """The horizon in seconds, ``N h``; when positive it sets ``horizon`` to
    ``horizon_time / step``, which must be a whole number (the NMPC at 100 Hz with the
    default's 1 s preview: ``step = 0.01, horizon_time = 1.0``, N = 100). 0: ``horizon`` as
    given. Giving both is an error unless they agree."""
    substeps: int = 1
    """RK4 steps per interval."""
    w_position: float = 10.0
    """Position weight (1/(m^2 s))."""
    w_velocity: float = 1.0
    """Inertial velocity weight (s/m^2)."""
    w_yaw: float = 20.0
    """Yaw weight (1/(rad^2 s))."""
    w_tilt: float = 1.0
    """Roll and pitch weight, against the flat attitude reference (1/(rad^2 s))."""
    w_rates: float = 0.1
    """Body-rate weight (s/rad^2)."""
    w_thrust: float = 0.1
    """Rotor thrust weight, around hover thrust (1/(N^2 s))."""
    w_thrust_rate: float = 0.01
    """Rotor thrust rate weight, (u_k - u_{k-1}) / h with u_{-1} the last applied input (s/N^2)."""
    terminal_factor: float = 10.0
    """The terminal cost is the state cost at x_N times h times this factor."""
    disturbance_estimation: bool = True
    """Offset-free NMPC: estimate a disturbance force and torque online and predict with
    them (see :class:`DisturbanceEstimator`); False gives the plain NMPC (no integral action)."""
    disturbance_tau_force: float = 0.15
    """Time constant (s) of the disturbance-force estimate (gain 1 - exp(-h / tau) per step)."""
    disturbance_tau_torque: float = 0.05
    """Time constant (s) of the disturbance-torque estimate (gain 1 - exp(-h / tau) per step)."""
    disturbance_force_limit: float = 0.5
    """Largest norm of the force estimate, as a fraction of the believed weight m g."""
    disturbance_torque_limit: float = 1.0
    """Largest magnitude of each torque-estimate component, as a fraction of the rotors'
    torque authority about that axis at hover (believed parameters)."""

    def __post_init__(self):
        if self.horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {self.horizon}")
        if not (self.step > 0 and math.isfinite(self.step)):
            raise ValueError(f"step must be positive (s), got {self.step!r}")
        if not (self.horizon_time >= 0 and math.isfinite(self.horizon_time)):
            raise ValueError(f"horizon_time must be non-negative and finite (s), got "
                             f"{self.horizon_time!r}")
        if self.horizon_time > 0:
            n = self.horizon_time / self.step
            N = round(n)
            if N < 1 or abs(n - N) > 1e-9 * max(1.0, n):
                raise ValueError(f"horizon_time ({self.horizon_time} s) must be a whole, positive "
                                 f"number of steps of {self.step} s, got {n:.6g}")
            default = next(f.default for f in fields(NMPCOptions) if f.name == "horizon")
            if self.horizon not in (default, N):
                raise ValueError(f"horizon ({self.horizon}) disagrees with horizon_time / step "
                                 f"({self.horizon_time} / {self.step} = {N}); give one of them")
            object.__setattr__(self, "horizon", N)
        if self.substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {self.substeps}")
        for f in fields(NMPCOptions):
            if f.name.startswith("w_") or f.name == "terminal_factor":
                v = getattr(self, f.name)
                if not (v >= 0 and math.isfinite(v)):
                    raise ValueError(f"{f.name} must be non-negative and finite, got {v!r}")
        for name in ("disturbance_tau_force", "disturbance_tau_torque", "disturbance_force_limit",
                     "disturbance_torque_limit"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
