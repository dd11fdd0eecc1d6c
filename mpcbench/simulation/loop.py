"""The one compiled loop every closed-loop flight runs between two controller steps, for every
system and every plant.

One call of :func:`run_steps` advances a flight by ``n`` steps of its plant from step ``k0``:
at every step

1. the **inner law** makes the actuators' commands: the command held (``hold >= 0``: the
   command vector's entries from ``hold`` on, e.g. a linear MPC's input or a controller's rotor
   thrusts), or the inner law :attr:`Inner.law` (:data:`LAW_SMC`: the quadrotor's SMC) run on
   the state or on its estimate;
2. the commands are **saturated** to the actuators' limits (:attr:`Plant.u_lo`,
   :attr:`Plant.u_hi`);
3. with a sensor model (:class:`Sensing`), the estimator takes the step's input;
4. the **plant steps** (:attr:`Plant.kind`): mpcbench's quadrotor (:data:`PLANT_QUADROTOR`,
   :func:`mpcbench.model.plant.nb_step`), or a plant stepped in Python (:data:`PLANT_PYTHON`: a
   handle from :func:`python_step`: RotorPy's ``Multirotor``, a system's ``plant_step``), called
   from the compiled loop in numba's object mode (about 7 us a step);
5. the new state is logged, and the estimate of the next step made;
6. a non-finite state, or one beyond :attr:`Plant.div_abs`, ends the call: the flight diverged.

Everything the loop reads and writes travels in named buffers (:class:`Plant`, :class:`Inner`,
:class:`Sensing`, :class:`Log`: ``NamedTuple`` s, which numba passes by field). The loop is
compiled once and cached on disk for every plant.

Why the compiled plants are chosen by a number and not passed in as functions: numba can take a
compiled function as an argument (a ``cfunc``, typed by its signature, which keeps the loop's
cache), but numba's dispatch then resolves the function's type at every call from Python (about
80 us, once per controller period: the quadrotor's flight ran 3.4x slower, measured), and a call
through a function pointer is not inlined (about 15 % more per plant step). A plant written in
Python by a system's author takes the Python step.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import NamedTuple

import numba as nb
import numpy as np

from mpcbench.model.plant import nb_step as nb_quadrotor_step
from mpcbench.model.sensors import KS_COV, nb_accel_input, nb_observe
from mpcbench.model.smc import nb_smc

__all__ = ["LAW_NONE", "LAW_SMC", "PLANT_PYTHON", "PLANT_QUADROTOR", "Inner", "Log", "Plant",
           "Sensing", "bind", "no_inner", "no_sensing", "observe", "python_step",
           "run_steps"]

#: :attr:`Plant.kind`: mpcbench's quadrotor (``params``: ``QuadrotorParams.as_array()``,
#: ``state``: the 4 acting rotor thrusts, ``w``: the disturbance on the half-step grid)
PLANT_QUADROTOR = 0
#: :attr:`Plant.kind`: stepped in Python (:attr:`Plant.python`)
PLANT_PYTHON = 1
#: :attr:`Inner.law`: none (every command is held)
LAW_NONE = 0
#: :attr:`Inner.law`: the quadrotor's SMC (:func:`mpcbench.model.smc.nb_smc`; ``params``: the
#: believed airframe, ``gains``, ``state``: the SMC's)
LAW_SMC = 1


class Plant(NamedTuple):
    """The plant a flight steps."""

    kind: int
    python: int
    """handle of the Python step (:func:`python_step`) of a :data:`PLANT_PYTHON`, else -1"""
    params: np.ndarray
    state: np.ndarray
    """the plant's own internal state (e.g. motor thrusts)"""
    w: np.ndarray
    """the flight's disturbance table, ``(rows, width)``"""
    u_lo: np.ndarray
    u_hi: np.ndarray
    div_abs: np.ndarray
    """per state, the magnitude beyond which the flight diverged (``inf``: none)"""


class Inner(NamedTuple):
    """The inner loop between the controller and the actuators."""

    law: int
    params: np.ndarray
    gains: np.ndarray
    state: np.ndarray
    log_from: int
    """first entry of ``state`` logged per step (as many as ``Log.inner`` has columns)"""


class Sensing(NamedTuple):
    """The quadrotor's sensor model and estimator (:mod:`mpcbench.model.sensors`): parameters
    ``sp`` (empty: the inner law sees the true state), noise, the estimator's state ``ks`` and
    output ``est``, the logs of the acceleration inputs, estimates and covariances, and the
    parameters the estimator believes (``pb``)."""

    sp: np.ndarray
    noise: np.ndarray
    ks: np.ndarray
    est: np.ndarray
    ulog: np.ndarray
    elog: np.ndarray
    plog: np.ndarray
    pb: np.ndarray


class Log(NamedTuple):
    """Per step: the state (``n + 1`` rows, the first the initial state), the saturated commands,
    what acted on the plant (e.g. the mean rotor thrusts under motor lag), the inner law's logged
    state (``n`` rows; NaN where a command was held)."""

    x: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    inner: np.ndarray

    @classmethod
    def empty(cls, n: int, x0: np.ndarray, nu: int, n_inner: int) -> Log:
        log = cls(np.full((n + 1, x0.size), np.nan), np.full((n, nu), np.nan),
                  np.full((n, nu), np.nan), np.full((n, n_inner), np.nan))
        log.x[0] = x0
        return log


def no_sensing(x0: np.ndarray) -> Sensing:
    """The buffers of a flight without a sensor model (the "estimate" is a copy of ``x0``)."""
    return Sensing(np.zeros(0), np.zeros((1, 12)), np.zeros(0), x0.copy(), np.zeros((1, 3)),
                   np.zeros((1, x0.size)), np.zeros((1, 9)), np.zeros(0))


def no_inner() -> Inner:
    """The inner loop of a flight whose commands are always held."""
    return Inner(LAW_NONE, np.zeros(0), np.zeros(0), np.zeros(0), 0)


def bind(x, cmd, hold, k0, n, dt, plant, inner, sens, log) -> Callable[..., int]:
    """:func:`run_steps` compiled (or loaded from the cache) for the types of these arguments,
    as a function that skips numba's dispatch: a flight calls the loop once per controller
    period, and resolving the types of four named tuples costs about 3 us a call (more than the
    call itself). The arguments of every later call must have these types."""
    args = (x, cmd, hold, k0, 0, dt, plant, inner, sens, log)
    run_steps(*args)
    sig = tuple(nb.typeof(a) for a in args)
    entry = getattr(run_steps.overloads.get(sig), "entry_point", None)
    return run_steps if entry is None else entry


#: handle -> ``step(k, x, u, x_next, u_acting)`` (Python), for the flights under way
_PYTHON_STEPS: dict[int, Callable[..., None]] = {}
_handles = itertools.count()


@contextmanager
def python_step(step: Callable[..., None]) -> Iterator[int]:
    """Register a plant stepped in Python for one flight: ``step(k, x, u, x_next, u_acting)``
    writes the state after step ``k`` into ``x_next`` and what acted into ``u_acting`` (numpy
    views of the loop's buffers); yields the handle for :attr:`Plant.python`. An exception it
    raises leaves :func:`run_steps` as it is."""
    h = next(_handles)
    _PYTHON_STEPS[h] = step
    try:
        yield h
    finally:
        del _PYTHON_STEPS[h]


@nb.njit(cache=True)
def _python(h, k, x, u, x_next, u_acting):  # pragma: no cover - compiled
    with nb.objmode():
        _PYTHON_STEPS[h](k, x, u, x_next, u_acting)


@nb.njit(cache=True, nogil=True, inline="always")
def _plant_step(plant, x, u, k, dt, x_next, u_acting):  # pragma: no cover - compiled
    if plant.kind == PLANT_QUADROTOR:
        nb_quadrotor_step(plant.params, plant.state, x, u, plant.w, k, dt, x_next, u_acting)
    else:
        _python(plant.python, k, x, u, x_next, u_acting)


@nb.njit(cache=True, nogil=True, inline="always")
def _commands(cmd, hold, j, dt, inner, y, u, ilog, k):  # pragma: no cover - compiled
    """The step's commands into ``u`` (held, or the inner law's) and the inner law's log row."""
    if hold >= 0 or inner.law == LAW_NONE:
        for i in range(u.shape[0]):
            u[i] = cmd[max(hold, 0) + i]
        for i in range(ilog.shape[1]):
            ilog[k, i] = np.nan
        return
    nb_smc(y, j * dt, cmd, inner.params, inner.gains, dt, inner.state, u)
    for i in range(ilog.shape[1]):
        ilog[k, i] = inner.state[inner.log_from + i]


@nb.njit(cache=True, nogil=True, inline="always")
def _saturate(u, lo, hi, ulog, k):  # pragma: no cover - compiled
    for i in range(u.shape[0]):
        v = u[i]
        u[i] = lo[i] if v < lo[i] else (hi[i] if v > hi[i] else v)
        ulog[k, i] = u[i]


@nb.njit(cache=True, nogil=True, inline="always")
def _accept(x, x_next, xlog, k, div_abs):  # pragma: no cover - compiled
    """The new state into ``x`` and its log row: 0 if it is finite and within ``div_abs``, 1 if
    finite but beyond, 2 if not finite."""
    code = 0
    for i in range(x.shape[0]):
        v = x_next[i]
        x[i] = v
        xlog[k, i] = v
        if not math.isfinite(v):
            code = 2
    if code == 0:
        for i in range(x.shape[0]):
            if abs(x[i]) > div_abs[i]:
                return 1
    return code


@nb.njit(cache=True, nogil=True, inline="always")
def observe(k, dt, sens, xlog):  # pragma: no cover - compiled
    """The estimate of step ``k`` (rows ``0..k`` of ``xlog`` are the true states) into
    ``sens.est``, logged with the filter's covariance."""
    nb_observe(k, xlog, sens.noise, sens.ulog, sens.sp, sens.pb, dt, sens.ks, sens.est)
    for i in range(sens.est.shape[0]):
        sens.elog[k, i] = sens.est[i]
    for i in range(sens.plog.shape[1]):
        sens.plog[k, i] = sens.ks[KS_COV + i]


@nb.njit(cache=True, nogil=True)
def run_steps(x, cmd, hold, k0, n, dt, plant, inner, sens, log):  # pragma: no cover - compiled
    """Advance the flight by ``n`` plant steps from step ``k0`` (the module doc) and log rows
    ``k0 + 1 .. k0 + n``; the steps completed (``< n`` if the flight diverged)."""
    sensing = sens.sp.shape[0] > 0
    u = np.empty(plant.u_lo.shape[0])
    ua = np.empty(plant.u_lo.shape[0])
    xn = np.empty(x.shape[0])
    y = sens.est if sensing else x  # what the inner law sees
    for j in range(n):
        k = k0 + j
        _commands(cmd, hold, j, dt, inner, y, u, log.inner, k)
        _saturate(u, plant.u_lo, plant.u_hi, log.u_cmd, k)
        if sensing:
            nb_accel_input(k, u, sens.est, sens.pb, dt, sens.ks, sens.ulog, sens.sp[3])
        _plant_step(plant, x, u, k, dt, xn, ua)
        for i in range(ua.shape[0]):
            log.u[k, i] = ua[i]
        code = _accept(x, xn, log.x, k + 1, plant.div_abs)
        if sensing and code < 2:
            observe(k + 1, dt, sens, log.x)
        if code > 0:
            return j + 1
    return n
