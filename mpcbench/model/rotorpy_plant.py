"""RotorPy's ``Multirotor`` as an alternative plant (the optional extra ``rotorpy``).

The seed's airframe (:class:`~mpcbench.model.params.QuadrotorParams`) is mapped onto RotorPy's
parameter dictionary by :func:`rotorpy_params`, field by field as ``docs/rotorpy.md`` lists; the
simulator drives ``Multirotor.step`` directly (control abstraction ``cmd_motor_thrusts``: the
rotor thrusts the SMC or a thrust-commanding controller gives, after the rotor limits), one call
per inner step, and converts between the two state conventions:

- mpcbench: ZYX Euler angles ``(phi, theta, psi)``, velocity in the **body** frame, body rates;
- RotorPy: unit quaternion ``[i, j, k, w]`` (body to world), velocity in the **inertial** frame,
  body rates, plus the rotor speeds (rad/s) and the wind (m/s, inertial).

The yaw angle read back from the quaternion is unwrapped against the previous one, so that it is
continuous as mpcbench's plant integrates it. With ``motor_dynamics = False`` the rotor speeds
are set to the commanded ones before every step (RotorPy's first-order motor model then has
nothing to do: the thrusts are held, as on mpcbench's plant without lag); with ``aero = False``
RotorPy leaves out rotor drag, induced inflow, translational lift and parasitic drag.

Wind (inertial air velocity, m/s, which acts only through RotorPy's aerodynamics): RotorPy's
``ConstantWind`` and ``SinusoidWind``, and the Dryden gust model of RotorPy's ``DrydenGust``
(``rotorpy.wind.dryden_utils``: per axis the Tustin discretisation of
``sigma sqrt(2 L / (pi V)) (1 + 2 sqrt(3) L / V s) / (1 + 2 L / V s)^2`` with ``V = 1 m/s`` and
the scale lengths of the MIL-F-8785C low-altitude model at ``altitude``, driven by uniform noise
on [-1, 1]) re-implemented here with the same equations: RotorPy 3.0's module imports ``torch``
at its top, which RotorPy does not depend on, and draws from numpy's global generator; here the
noise comes from ``numpy.random.default_rng([seed, WIND_STREAM])`` (same seed, same gusts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import rotation_matrix, wrap_angle
from mpcbench.model.params import QuadrotorParams

__all__ = ["HUMMINGBIRD_AERO", "WIND_MODELS", "WIND_STREAM", "DrydenGusts", "RotorpyPlant",
           "from_rotorpy_state", "rotorpy_params", "to_rotorpy_state"]

#: second entry of the Dryden generator's seed sequence (the first is the run's seed)
WIND_STREAM = 0xD47
#: the wind models a scenario can name
WIND_MODELS = ("none", "constant", "sinusoid", "dryden")
#: RotorPy's aerodynamic coefficients of its AscTec Hummingbird (``hummingbird_params``), used
#: for the seed's airframe, for which none are identified
HUMMINGBIRD_AERO = {"c_Dx": 0.5e-2, "c_Dy": 0.5e-2, "c_Dz": 1e-2, "k_d": 1.19e-4, "k_z": 2.32e-4,
                    "k_h": 3.39e-3, "k_flap": 0.0}
#: RotorPy's Hummingbird motor time constant (s), used when the airframe gives none
HUMMINGBIRD_TAU_M = 0.005


def rotorpy_params(p: QuadrotorParams, motor_time_constant: float | None = None) -> dict[str, Any]:
    """RotorPy's ``quad_params`` for the airframe ``p`` (see ``docs/rotorpy.md``)."""
    I = p.inertia_matrix
    l = p.arm_length
    k = p.thrust_coefficient
    tau = motor_time_constant or p.motor_time_constant or HUMMINGBIRD_TAU_M
    return {
        "mass": p.mass, "Ixx": I[0, 0], "Iyy": I[1, 1], "Izz": I[2, 2], "Ixy": I[0, 1],
        "Ixz": I[0, 2], "Iyz": I[1, 2], "num_rotors": 4, "rotor_radius": 0.127,
        # the seed's '+' layout: rotor 1 at (-l, 0), 2 at (0, -l), 3 at (+l, 0), 4 at (0, +l)
        "rotor_pos": {"r1": np.array([-l, 0.0, 0.0]), "r2": np.array([0.0, -l, 0.0]),
                      "r3": np.array([l, 0.0, 0.0]), "r4": np.array([0.0, l, 0.0])},
        # yaw torque +kappa F for rotors 2 and 4, -kappa F for 1 and 3
        "rotor_directions": np.array([-1, 1, -1, 1]), "rI": np.zeros(3),
        **HUMMINGBIRD_AERO,
        "k_eta": k, "k_m": p.kappa * k,
        "tau_m": tau,
        "rotor_speed_min": math.sqrt(p.thrust_min / k),
        "rotor_speed_max": math.sqrt(float(p.thrust_max or 0.0) / k),  # set after init
        "motor_noise_std": 0.0,
    }


def to_rotorpy_state(x: np.ndarray, rotor_speeds, wind=(0.0, 0.0, 0.0)) -> dict[str, np.ndarray]:
    """RotorPy's state dict of mpcbench's 12-state ``x``."""
    from scipy.spatial.transform import Rotation

    R = rotation_matrix(x[3], x[4], x[5])
    q = Rotation.from_euler("ZYX", [x[5], x[4], x[3]]).as_quat()
    return {"x": np.array(x[:3], dtype=float), "v": R @ x[6:9], "q": q,
            "w": np.array(x[9:12], dtype=float), "wind": np.array(wind, dtype=float),
            "rotor_speeds": np.array(rotor_speeds, dtype=float)}


def from_rotorpy_state(s: dict[str, np.ndarray], yaw_prev: float = 0.0) -> np.ndarray:
    """mpcbench's 12-state of RotorPy's state dict (yaw unwrapped against ``yaw_prev``)."""
    from scipy.spatial.transform import Rotation

    psi, theta, phi = Rotation.from_quat(s["q"]).as_euler("ZYX")
    psi = yaw_prev + float(wrap_angle(psi - yaw_prev))
    R = rotation_matrix(phi, theta, psi)
    x = np.empty(12)
    x[:3] = s["x"]
    x[3:6] = phi, theta, psi
    x[6:9] = R.T @ s["v"]
    x[9:12] = s["w"]
    return x


@dataclass
class DrydenGusts:
    """RotorPy's Dryden gust model (``DrydenWind``), seeded (see the module doc)."""

    mean: tuple = (0.0, 0.0, 0.0)
    sigma: tuple = (1.0, 1.0, 1.0)
    altitude: float = 2.0
    seed: int = 0
    _state: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lz = 3.281 * self.altitude
        lx = lz / (0.177 + 0.000823 * lz) ** 1.2
        L = np.array([lx, lx, lz]) / 3.281  # m; V = 1 m/s
        sig = np.asarray(self.sigma, dtype=float)
        self._alpha = sig * np.sqrt(2 * L / np.pi)
        self._beta = self._alpha * 2 * np.sqrt(3) * L
        self._delta = 2 * (2 * L)
        self._gamma = (2 * L) ** 2
        self._rng = np.random.default_rng([int(self.seed), WIND_STREAM])
        self._state = np.zeros((4, 3))  # u_{k-1}, u_{k-2}, y_{k-1}, y_{k-2}

    def step(self, dt: float, u: np.ndarray | None = None) -> np.ndarray:
        """The wind after one step of ``dt`` (``u``: the 3 uniform draws, default from the
        generator)."""
        u = self._rng.uniform(-1.0, 1.0, 3) if u is None else np.asarray(u, dtype=float)
        a, b, d, g = self._alpha, self._beta, self._delta, self._gamma
        c1 = 1.0 + 2 * d / dt + 4 * g / dt / dt
        c2 = 2.0 - 8 * g / dt / dt
        c3 = 1.0 - 2 * d / dt + 4 * g / dt / dt
        c4, c5, c6 = a + 2 * b / dt, 2 * a, a - 2 * b / dt
        u1, u2, y1, y2 = self._state
        y = (c4 * u + c5 * u1 + c6 * u2 - c2 * y1 - c3 * y2) / c1
        self._state = np.array([u, u1, y, y1])
        return np.asarray(self.mean, dtype=float) + y


def _vec3(name: str, v: Any) -> tuple:
    a = np.asarray(v, dtype=float) if not isinstance(v, (str, bool)) else np.array([np.nan])
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"wind.{name} must be a number or 3 finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


class RotorpyPlant:
    """RotorPy's ``Multirotor`` for the airframe ``params``, stepped by the simulator.

    ``wind`` is a table ``{name = "none" | "constant" | "sinusoid" | "dryden", ...}``:
    ``constant``: ``velocity`` (m/s, 3); ``sinusoid``: ``amplitude`` (m/s, 3), ``frequency``
    (Hz, 3), ``phase`` (s, 3); ``dryden``: ``mean`` (m/s, 3), ``sigma`` (m/s, 3), ``altitude``
    (m).
    """

    def __init__(self, params: QuadrotorParams, *, aero: bool = True, motor_dynamics: bool = True,
                 wind: dict | None = None, rtol: float = 1e-3, atol: float = 1e-6) -> None:
        from rotorpy.vehicles.multirotor import Multirotor

        self.params = params
        self.aero, self.motor_dynamics = bool(aero), bool(motor_dynamics)
        self.wind_spec = dict(wind or {"name": "none"})
        self._check_wind(self.wind_spec)
        self.quad_params = rotorpy_params(params)
        self.vehicle = Multirotor(self.quad_params, control_abstraction="cmd_motor_thrusts",
                                  aero=self.aero,
                                  integrator_kwargs={"method": "RK45", "rtol": rtol, "atol": atol})
        self._state: dict[str, np.ndarray] = {}
        self._wind: Any = None
        self._yaw = 0.0

    @staticmethod
    def _check_wind(w: dict) -> None:
        name = w.get("name", "none")
        keys = {"none": set(), "constant": {"velocity"},
                "sinusoid": {"amplitude", "frequency", "phase"},
                "dryden": {"mean", "sigma", "altitude"}}
        if name not in keys:
            raise ParameterError(f"wind.name must be one of {', '.join(WIND_MODELS)}, got "
                                 f"{name!r}")
        for k, v in w.items():
            if k == "name":
                continue
            if k not in keys[name]:
                raise ParameterError(f"unknown key wind.{k} of a '{name}' wind (keys: "
                                     f"{', '.join(sorted(keys[name])) or 'none'})")
            if k == "altitude":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                    raise ParameterError(f"wind.altitude must be a positive number (m), got "
                                         f"{v!r}")
            else:
                _vec3(k, v)

    @property
    def random(self) -> bool:
        """Whether the wind draws random numbers (Dryden)."""
        return self.wind_spec.get("name") == "dryden"

    def reset(self, x0: np.ndarray, seed: int = 0) -> None:
        from rotorpy.wind.default_winds import ConstantWind, NoWind, SinusoidWind

        w = self.wind_spec
        name = w.get("name", "none")
        if name == "constant":
            self._wind = ConstantWind(*_vec3("velocity", w.get("velocity", 0.0)))
        elif name == "sinusoid":
            self._wind = SinusoidWind(np.array(_vec3("amplitude", w.get("amplitude", 1.0))),
                                      np.array(_vec3("frequency", w.get("frequency", 1.0))),
                                      np.array(_vec3("phase", w.get("phase", 0.0))))
        elif name == "dryden":
            self._wind = DrydenGusts(_vec3("mean", w.get("mean", 0.0)),
                                     _vec3("sigma", w.get("sigma", 1.0)),
                                     float(w.get("altitude", 2.0)), seed)
        else:
            self._wind = NoWind()
        hover = self.params.rotor_speeds([self.params.hover_thrust] * 4)
        self._state = to_rotorpy_state(np.asarray(x0, dtype=float), hover)
        self._yaw = float(x0[5])

    def step(self, thrusts: np.ndarray, dt: float, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt`` with the rotor thrusts held; returns the new 12-state and the mean
        rotor thrusts over the step (trapezoid of the rotor speeds at both ends)."""
        s = self._state
        if isinstance(self._wind, DrydenGusts):
            s["wind"] = self._wind.step(dt)
        else:
            s["wind"] = np.asarray(self._wind.update(t, s["x"]), dtype=float)
        F = np.asarray(thrusts, dtype=float)
        if not self.motor_dynamics:
            s["rotor_speeds"] = np.sqrt(np.maximum(F, 0.0) / self.params.thrust_coefficient)
        w0 = s["rotor_speeds"].copy()
        s = self.vehicle.step(s, {"cmd_motor_thrusts": F}, dt)
        self._state = s
        x = from_rotorpy_state(s, self._yaw)
        self._yaw = float(x[5])
        k = self.params.thrust_coefficient
        return x, 0.5 * k * (w0 ** 2 + s["rotor_speeds"] ** 2)

    @property
    def wind(self) -> np.ndarray:
        """The wind of the last step (m/s, inertial)."""
        return np.asarray(self._state.get("wind", np.zeros(3)), dtype=float)
