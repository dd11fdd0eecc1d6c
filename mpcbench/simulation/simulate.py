"""The closed-loop simulator: a plain function that returns a log.

Multi-rate: the controller's ``step`` runs every ``controller.period`` (the
seed's Ts = 0.01 s); the inner loop (SMC) and the plant (RK4) run every
``dt`` (1 ms by default), one call of the compiled loop
(:func:`mpcbench.simulation.loop.run_steps`) per outer period, on mpcbench's plant or on an
external one stepped in Python (RotorPy's). The disturbance is sampled once, up front, on the
integrator's half-step grid.

Divergence (non-finite state, roll or pitch beyond a limit, position error
beyond a limit) ends the run with status ``diverged`` and its time; a
controller that raises ends it with ``controller_error``. Nothing raises out
of :func:`simulate` for a failing run. No plotting or file writing happens here.
"""

from __future__ import annotations

import enum
import math
import time
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from mpcbench.control.base import Controller
from mpcbench.errors import ParameterError
from mpcbench.model.disturbances import Disturbance, NoDisturbance
from mpcbench.model.params import P_FMAX, P_FMIN, P_G, P_MASS, QuadrotorParams
from mpcbench.model.plant import N_STATE
from mpcbench.model.references import Reference, RefSample
from mpcbench.model.sensors import SensorModel
from mpcbench.model.smc import (
    C_MODE,
    C_THRUST,
    CMD_LEN,
    GAINS_LEN,
    MODE_THRUST,
    S_ATT,
    SMC_STATE_LEN,
    pack_command,
)
from mpcbench.simulation.flight_log import MAX_FAILURE_MESSAGES, OuterLog
from mpcbench.simulation.loop import (
    LAW_SMC,
    PLANT_PYTHON,
    PLANT_QUADROTOR,
    Inner,
    Log,
    Plant,
    Sensing,
    bind,
    no_sensing,
    observe,
    python_step,
)

__all__ = ["MAX_FAILURE_MESSAGES", "DivergenceLimits", "ExitStatus", "SimLog", "simulate"]

class ExitStatus(str, enum.Enum):
    """Why a run ended."""

    COMPLETED = "completed"
    DIVERGED = "diverged"
    CONTROLLER_ERROR = "controller_error"
    TIME_LIMIT = "time_limit"


@dataclass(frozen=True)
class DivergenceLimits:
    """When a run counts as diverged."""

    #: largest |roll| or |pitch| (rad)
    max_tilt: float = 1.4
    #: largest position error norm (m)
    max_position_error: float = 50.0

    def __post_init__(self):
        if not (0 < self.max_tilt < math.pi / 2):
            raise ParameterError(f"max_tilt must be in (0, pi/2) rad, got {self.max_tilt!r}")
        if not self.max_position_error > 0:
            raise ParameterError(f"max_position_error must be positive, got "
                                 f"{self.max_position_error!r}")


@dataclass
class SimLog:
    """Everything a run produced. Inner-rate arrays have one row per inner sample
    (``t``), outer-rate arrays one row per controller step (``outer_t``).

    ``failure_messages`` says why solves failed: a list of at most
    :data:`MAX_FAILURE_MESSAGES` strings ``"<count> x <message>"`` (e.g.
    ``"250 x RuntimeError: solver exploded"``), one per distinct message in the order of
    first occurrence, each with the number of steps that gave it over the whole run (steps
    whose message is not among the first five distinct ones are not listed; the metric
    ``solver_failures`` counts every failing step). A step's message is, for a solve that is
    not ``ok``, ``extras["error"]`` if present, else ``extras["raw_status"]``, else the
    status value; for a usable solve whose ``info["violation"]`` (the QP's own, logged by
    the cascade) exceeds :data:`~mpcbench.core.qp.VIOLATION_TOL`, ``"<status> with a point
    violating the QP by more than 0.001"``. Whitespace runs become one space; a message is
    cut at 300 characters. Empty when no step failed.
    """

    t: np.ndarray                 # (N,) s
    state: np.ndarray             # (N, 12)
    thrust_cmd: np.ndarray        # (N-1, 4) N, commanded over [t[k], t[k+1]) (after allocation,
    #                               saturation)
    thrust: np.ndarray            # (N-1, 4) N, mean thrust acting on the plant over the step
    #                               (motor lag)
    attitude_cmd: np.ndarray      # (N-1, 3) rad, attitude the inner loop asked for (NaN
    #                               without inner loop)
    reference: RefSample          # at t
    disturbance: np.ndarray       # (N, 6)
    outer_t: np.ndarray           # (K,) s
    velocity_cmd: np.ndarray      # (K, 3) m/s
    rate_cmd: np.ndarray          # (K, 3) rad/s (NaN where the inner attitude loop made it)
    solve_time: np.ndarray        # (K,) s, NaN for controllers without an optimiser
    solve_status: list            # (K,) status strings ("" without an optimiser)
    iterations: np.ndarray        # (K,)
    info: dict                    # name -> (K,) array of per-step numbers
    status: ExitStatus
    reason: str
    t_end: float
    period: float
    dt: float
    wall_time: float
    hover_thrust: float = float("nan")   # per rotor, of the true plant (N)
    controller: dict = field(default_factory=dict)
    failure_messages: list[str] = field(default_factory=list)  # see the class doc
    #: (N, 12) what the controllers saw (the estimator's output), None without a sensor model
    estimate: np.ndarray | None = None
    #: (N, 9) the Kalman filter's covariance per axis (p00, p01, p11 for x, y, z) at the
    #: filter's time (step k - delay), None without a Kalman filter
    estimate_cov: np.ndarray | None = None

    @property
    def diverged(self) -> bool:
        return self.status is ExitStatus.DIVERGED

    @property
    def position_error(self) -> np.ndarray:
        """(N, 3) position minus reference (m)."""
        return self.state[:, :3] - self.reference.pos


def _steps(controller: Controller, duration: float, dt: float) -> tuple[int, int]:
    """``(n_sub, n_outer)``: inner steps per controller period and controller steps; a
    ``ParameterError`` for a duration, a step or a period that cannot be flown."""
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError(f"duration must be positive and finite, got {duration!r}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ParameterError(f"dt must be positive, got {dt!r}")
    n_sub = round(controller.period / dt)
    if n_sub < 1 or abs(n_sub * dt - controller.period) > 1e-9 * max(1.0, controller.period):
        raise ParameterError(f"controller period ({controller.period} s) must be a multiple of dt "
                             f"({dt} s)")
    return n_sub, math.ceil(duration / controller.period - 1e-9)


def _initial_state(state0) -> np.ndarray:
    x = np.zeros(N_STATE) if state0 is None else np.array(state0, dtype=np.float64)
    if x.shape != (N_STATE,) or not np.all(np.isfinite(x)):
        raise ParameterError(f"state0 must be a finite vector of shape ({N_STATE},), got "
                             f"{np.shape(state0)}")
    return x


def _sensing(sensors: SensorModel | None, x: np.ndarray, xlog: np.ndarray, n_inner: int,
             seed: int, pb: np.ndarray, dt: float) -> Sensing:
    """The sensors' and the estimator's buffers, the first estimate made (empty arrays without
    a sensor model: the inner loop then uses the true state)."""
    if sensors is None:
        return no_sensing(x)
    sp, noise = sensors.as_array(), sensors.noise(n_inner + 1, seed)
    ks = sensors.initial_state(float(pb[P_MASS] * pb[P_G] / 4.0))  # believed hover
    b = Sensing(sp, noise, ks, x.copy(), np.zeros((n_inner, 3)),
                np.full((n_inner + 1, N_STATE), np.nan), np.full((n_inner + 1, 9), np.nan), pb)
    observe(0, dt, b, xlog)
    return b


def _divergence(x: np.ndarray, done: int, n_sub: int, ref_pos: np.ndarray,
                limits: DivergenceLimits) -> str:
    """Why the flight diverged in the period just flown (``done`` of ``n_sub`` inner steps),
    or ``""``."""
    if done < n_sub:
        return "non-finite state" if not np.all(np.isfinite(x)) else \
            f"tilt {max(abs(x[3]), abs(x[4])):.2f} rad > {limits.max_tilt} rad"
    err = float(np.linalg.norm(x[:3] - ref_pos))
    if not err <= limits.max_position_error:
        return f"position error {err:.1f} m > {limits.max_position_error} m"
    return ""


def _plant(controller: Controller, plant: QuadrotorParams, disturbance: Disturbance,
           n_inner: int, dt: float, max_tilt: float, python: int) -> tuple[Plant, Inner]:
    """The loop's plant (mpcbench's quadrotor, or the Python step ``python``) and inner loop
    (the controller's SMC; a period whose command gives rotor thrusts holds them instead)."""
    inner = controller.inner
    pp = plant.as_array()
    div = np.full(N_STATE, np.inf)
    div[3] = div[4] = max_tilt  # roll, pitch
    P = Plant(PLANT_QUADROTOR if python < 0 else PLANT_PYTHON, python, pp,
              np.full(4, plant.hover_thrust),  # rotors spinning at hover when the run starts
              np.ascontiguousarray(disturbance.evaluate(np.arange(2 * n_inner + 1) * (0.5 * dt))),
              np.full(4, pp[P_FMIN]), np.full(4, pp[P_FMAX]),  # the true plant's rotor limits
              div)
    law = Inner(LAW_SMC, inner.p_array if inner is not None else pp,
                inner.g_array if inner is not None else np.zeros(GAINS_LEN),
                inner.state if inner is not None else np.zeros(SMC_STATE_LEN), S_ATT)
    return P, law


def _external_step(plant_model, dt: float):
    """An external plant (RotorPy's) as the loop's Python step: its own motor model and
    aerodynamics; wind is the plant's."""
    def step(k, x, u, x_next, u_acting):
        xn, Fm = plant_model.step(u, dt, k * dt)
        x_next[:] = xn
        u_acting[:] = Fm
    return step


def simulate(controller: Controller, reference: Reference, *, plant: QuadrotorParams | None = None,
             disturbance: Disturbance | None = None, duration: float = 60.0, dt: float = 1e-3,
             state0=None, limits: DivergenceLimits | None = None,
             time_limit: float | None = None, sensors: SensorModel | None = None,
             seed: int = 0, plant_model=None) -> SimLog:
    """Run ``controller`` on the plant along ``reference`` and return a :class:`SimLog`.

    Parameters
    ----------
    controller : Controller
        Its ``period`` must be a multiple of ``dt``.
    reference : Reference
    plant : QuadrotorParams, optional
        The plant's *true* parameters (default: the seed's airframe).
    disturbance : Disturbance, optional
        Default: none.
    duration : float
        Simulated time (s).
    dt : float
        Inner-loop and integrator step (s); 1 ms (1 kHz) by default.
    state0 : (12,) array_like, optional
        Initial state; default at rest at the origin, level.
    limits : DivergenceLimits, optional
    time_limit : float, optional
        Wall-clock budget (s); exceeding it ends the run with ``time_limit``.
    sensors : SensorModel, optional
        Measurement noise, delay and estimator between plant and controllers
        (:mod:`mpcbench.model.sensors`); default: the controllers see the true state.
    seed : int
        Seed of the measurement noise (with ``sensors``) and of a random wind.
    plant_model : RotorpyPlant, optional
        An external plant stepped in Python (:mod:`mpcbench.model.rotorpy_plant`; ``plant``
        then gives the rotor limits applied to the commands and the hover thrust); no
        ``disturbance`` with it (wind is the plant's).
    """
    plant = plant or QuadrotorParams()
    if plant_model is not None and not isinstance(disturbance or NoDisturbance(), NoDisturbance):
        raise ParameterError("an external plant (plant_model) takes no disturbance; give it wind")
    disturbance = disturbance or NoDisturbance()
    limits = limits or DivergenceLimits()
    n_sub, n_outer = _steps(controller, duration, dt)
    n_inner = n_outer * n_sub
    t = np.arange(n_inner + 1) * dt
    x = _initial_state(state0)
    ref = reference.evaluate(t)
    log = Log.empty(n_inner, x, 4, 3)
    outer = OuterLog.empty(n_outer, controller.period)
    if plant_model is not None:
        plant_model.reset(x.copy(), seed)
    with python_step(_external_step(plant_model, dt)) if plant_model is not None \
            else nullcontext(-1) as handle:
        P, inner = _plant(controller, plant, disturbance, n_inner, dt, limits.max_tilt, handle)
        sens = _sensing(sensors, x, log.x, n_inner, seed, inner.params, dt)
        flight = _Flight(x, n_sub, dt, P, inner, sens, log, outer, ref.pos)
        status, reason, k_end, last_inner, wall = _fly(controller, reference, flight,
                                                       sensors is not None, limits, time_limit)
    n_keep = last_inner + 1
    return SimLog(
        t=t[:n_keep], state=log.x[:n_keep], thrust_cmd=log.u_cmd[:last_inner],
        thrust=log.u[:last_inner], attitude_cmd=log.inner[:last_inner],
        reference=ref.head(n_keep), disturbance=P.w[0:2 * n_keep:2],
        outer_t=outer.t[:k_end], velocity_cmd=outer.velocity_cmd[:k_end],
        rate_cmd=outer.rate_cmd[:k_end], solve_time=outer.solve_time[:k_end],
        solve_status=outer.solve_status[:k_end], iterations=outer.iterations[:k_end],
        info={a: b[:k_end] for a, b in outer.info.items()},
        status=status, reason=reason, t_end=float(t[last_inner]), period=controller.period, dt=dt,
        wall_time=wall, hover_thrust=plant.hover_thrust, controller=controller.describe(),
        failure_messages=[f"{c} x {m}" for m, c in outer.failures.items()],
        estimate=sens.elog[:n_keep] if sensors is not None else None,
        estimate_cov=sens.plog[:n_keep] if sensors is not None and sensors.estimator == "kalman"
        else None,
    )


@dataclass
class _Flight:
    """A flight's state and buffers (the loop's and the controller's)."""

    x: np.ndarray
    n_sub: int
    dt: float
    plant: Plant
    inner: Inner
    sens: Sensing
    log: Log
    outer: OuterLog
    ref_pos: np.ndarray


def _fly(controller: Controller, reference: Reference, f: _Flight, sensing: bool,
         limits: DivergenceLimits, time_limit: float | None):
    """The controller's steps, each followed by one period of the compiled loop:
    ``(status, reason, controller steps, inner steps, wall time)``."""
    x, outer, est = f.x, f.outer, f.sens.est
    cmd_arr = np.zeros(CMD_LEN)
    run = bind(x, cmd_arr, -1, 0, 0, f.dt, f.plant, f.inner, f.sens, f.log)
    status, reason, k_end = ExitStatus.COMPLETED, "", outer.t.size
    wall0 = time.perf_counter()
    try:
        controller.reset(reference, est.copy())
    except Exception as exc:  # noqa: BLE001 - recorded, never raised
        status, reason, k_end = (ExitStatus.CONTROLLER_ERROR,
                                 f"reset: {type(exc).__name__}: {exc}", 0)
    last_inner = 0
    for k in range(k_end):
        i0 = k * f.n_sub
        try:
            cmd = controller.step(float(outer.t[k]), (est if sensing else x).copy(), reference)
            pack_command(cmd_arr, velocity=cmd.velocity, acceleration=cmd.acceleration, yaw=cmd.yaw,
                         yaw_rate=cmd.yaw_rate, body_rates=cmd.body_rates, thrusts=cmd.thrusts)
        except Exception as exc:  # noqa: BLE001
            status, reason, k_end = (ExitStatus.CONTROLLER_ERROR,
                                     f"t={outer.t[k]:.3f} s: {type(exc).__name__}: {exc}", k)
            break
        outer.record(k, cmd)
        hold = C_THRUST if cmd_arr[C_MODE] == MODE_THRUST else -1
        done = run(x, cmd_arr, hold, i0, f.n_sub, f.dt, f.plant, f.inner, f.sens, f.log)
        last_inner = i0 + done
        bad = _divergence(x, done, f.n_sub, f.ref_pos[last_inner], limits)
        if bad:
            status, reason, k_end = ExitStatus.DIVERGED, bad, k + 1
            break
        if time_limit is not None and time.perf_counter() - wall0 > time_limit:
            status, reason, k_end = ExitStatus.TIME_LIMIT, f"wall time over {time_limit} s", k + 1
            break
    return status, reason, k_end, last_inner, time.perf_counter() - wall0
