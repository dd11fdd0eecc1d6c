"""The contract of a system: what mpcbench needs to fly any plant in closed loop with MPC.

A system is a class deriving from :class:`System`. It bundles

* its **plant**: the state and input names, :meth:`System.initial_state`, the input and state
  limits, :meth:`System.plant_step` (the true plant over one controller period, with the
  disturbance :meth:`System.disturbance` draws), and :meth:`System.diverged`;
* its **reference**: :meth:`System.reference`, the state and input to track at a time;
* its **controllers' model**: :meth:`System.linear_ocp`, the (linearised) :class:`LinearOCP` of
  one MPC step, which the generic linear MPC (:mod:`mpcbench.control.linear_mpc`) hands to any QP
  backend; and, where it has them, CasADi dynamics (:meth:`System.casadi_dynamics`) for the NMPC;
* its **metrics** beyond the common ones (tracking error, constraint violation, effort):
  :meth:`System.own_metrics`.

Systems are registered like backends, through the entry-point group ``mpcbench.systems``
(:mod:`mpcbench.systems.registry`). The contract is written for authors in ``docs/systems.md``;
:func:`check_system` holds a system to it (shapes, finiteness) before anything is flown, and
names the class and the method that is wrong.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from mpcbench.core.ocp import LinearOCP
from mpcbench.errors import ParameterError

__all__ = ["System", "SystemContractError", "check_system", "rk4"]


@dataclass(frozen=True)
class ExternalPlant:
    """A plant a system can fly on besides its own model: a scenario's ``plant.model`` names it
    (the quadrotor's ``rotorpy``, RotorPy's ``Multirotor``)."""

    name: str
    """What ``plant.model`` says."""
    description: str
    """One line."""
    keys: frozenset[str]
    """Its keys of a scenario's ``plant`` table (beside ``model`` and the airframe's fields)."""
    distribution: str
    """The library it needs (recorded in ``provenance.json``)."""
    install: str
    """What to run when the library is missing."""
    validate: Callable[[dict, dict], None]
    """``validate(plant, disturbance)``: ``ParameterError`` naming the key (relative to the plant
    table, ``"wind: ..."``) on a bad table, before anything runs."""
    build: Callable[..., Any]
    """``build(airframe, plant)``: the plant object the system's simulator steps."""

    def installed(self) -> bool:
        import importlib.util

        return importlib.util.find_spec(self.distribution) is not None


class SystemContractError(ParameterError):
    """A system that breaks its contract (wrong shapes, non-finite values)."""


class System(abc.ABC):
    """Base class of every system (see the module docstring and ``docs/systems.md``).

    Class attributes name the system; the constructor takes the system's parameters as keyword
    arguments (a study's ``[system]`` table), checked by :attr:`Parameters`.
    """

    #: registered name (lower case), e.g. ``"masses"``
    name: ClassVar[str] = ""
    #: one line
    description: ClassVar[str] = ""
    #: where the model comes from (a citation), shown by ``mpcbench systems`` and in docs
    source: ClassVar[str] = ""
    #: names of the state components (their count is ``nx``)
    state_names: ClassVar[tuple[str, ...]] = ()
    #: names of the input components (their count is ``nu``)
    input_names: ClassVar[tuple[str, ...]] = ()
    #: controller period (s)
    dt: ClassVar[float] = 0.1
    #: default flight length (s)
    duration: ClassVar[float] = 10.0
    #: default MPC horizon (stages)
    horizon: ClassVar[int] = 10
    #: whether the MPC model is the same at every step (an LTI system); False: it is relinearised
    time_invariant: ClassVar[bool] = True
    #: whether the system is flown by a simulator of its own (the quadrotor: its controller
    #: types ``smc``, ``mpc-smc``, ``nmpc``, ``se3``), not by mpcbench's loop of ``plant_step``
    #: and ``linear_ocp``
    own_simulator: ClassVar[bool] = False
    #: the plants besides its own model a scenario can fly it on (``plant.model``)
    plants: ClassVar[Mapping[str, ExternalPlant]] = MappingProxyType({})
    #: the states the common metric ``tracking_rmse`` measures (default: every state)
    tracked: ClassVar[tuple[str, ...]] = ()
    #: the system's own metrics: name -> one line (values from :meth:`own_metrics`)
    metrics: ClassVar[Mapping[str, str]] = MappingProxyType({})

    def __init__(self, **params: Any) -> None:
        unknown = sorted(set(params) - set(self.parameters()))
        if unknown:
            known = ", ".join(sorted(self.parameters())) or "none"
            raise ParameterError(f"system '{self.name}': unknown parameter '{unknown[0]}' "
                                 f"(known: {known})")
        self.params = {**self.parameters(), **params}

    @classmethod
    def parameters(cls) -> dict[str, Any]:
        """The parameters a study may set and their defaults (default: none)."""
        return {}

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    # ------------------------------------------------------------------ plant
    @abc.abstractmethod
    def initial_state(self) -> np.ndarray:
        """The state at ``t = 0`` (``(nx,)``)."""

    @abc.abstractmethod
    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(u_lo, u_hi)``, each ``(nu,)``: the actuators' limits (the plant saturates to them)."""

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x_lo, x_hi)``, each ``(nx,)``: the state constraints (``+/-inf``: none; default
        none). The plant does not enforce them: their violation is a metric."""
        return np.full(self.nx, -np.inf), np.full(self.nx, np.inf)

    @abc.abstractmethod
    def plant_step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The true plant's state one controller period (:attr:`dt`) after ``x`` under the input
        ``u`` (already saturated) and the disturbance ``w``."""

    def disturbance(self, rng: np.random.Generator, k: int) -> np.ndarray:
        """The disturbance of step ``k`` (default: none, an empty array). Draw only from ``rng``,
        which the loop seeds: a run is then reproducible from its seed."""
        return np.zeros(0)

    def diverged(self, x: np.ndarray) -> bool:
        """Whether the flight has left the region the model means anything in (default: a
        non-finite state)."""
        return not bool(np.all(np.isfinite(x)))

    # --------------------------------------------------------------- reference
    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref, u_ref)`` at time ``t`` (default: the origin, zero input)."""
        return np.zeros(self.nx), np.zeros(self.nu)

    # ---------------------------------------------------------- controller model
    @abc.abstractmethod
    def linear_ocp(self, t: float, x: np.ndarray, guess: np.ndarray | None,
                   horizon: int) -> LinearOCP:
        """The MPC's problem at time ``t`` from the measured state ``x``: a :class:`LinearOCP` of
        ``horizon`` stages. ``guess`` is the previous step's plan moved one stage on
        (``(horizon, nu)``; None at the first step or after a failed step): a nonlinear system
        linearises along it (LTV MPC), a linear one ignores it."""

    def prepare(self, horizon: int) -> None:  # noqa: B027 - an optional hook, a no-op by default
        """Build, before the flight and outside its timed steps, whatever :meth:`linear_ocp`
        needs for ``horizon`` stages (a CasADi function, a factorisation); default: nothing."""

    def casadi_dynamics(self) -> Callable | None:
        """``f(x, u) -> x_next`` over one controller period as CasADi expressions, for the NMPC
        (default None: the system has no NMPC)."""
        return None

    def stage_weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Q, R, P)`` of the MPC's cost (the NMPC uses the same); default: those of
        :meth:`linear_ocp` at ``t = 0``."""
        ocp = self.linear_ocp(0.0, self.initial_state(), None, 1)
        return ocp.Q, ocp.R, ocp.P

    # ----------------------------------------------------------------- metrics
    def own_metrics(self, t: np.ndarray, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
        """The system's own metrics (:attr:`metrics`) of a flight: times ``(K,)``, states
        ``(K + 1, nx)`` and applied inputs ``(K, nu)`` (default: none)."""
        return {}

    def describe(self) -> dict[str, Any]:
        return {"system": self.name, **{f"system_{k}": v for k, v in self.params.items()}}


def rk4(f: Callable, x, u, h: float, steps: int = 1):
    """``steps`` classic Runge-Kutta steps of ``h / steps`` of ``x' = f(x, u)`` (``u`` held): for
    numpy arrays and CasADi expressions alike."""
    dt = h / steps
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * dt * k1, u)
        k3 = f(x + 0.5 * dt * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _bad(cls: str, what: str) -> SystemContractError:
    return SystemContractError(f"system class {cls}: {what}")


def _shape(cls: str, what: str, v, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != shape:
        raise _bad(cls, f"{what} must have shape {shape}, got {a.shape}")
    return a


def check_system(system: System) -> None:
    """Hold ``system`` to the contract before anything is flown: names, sizes and the shapes and
    finiteness of what each method returns at ``t = 0``. Raises :class:`SystemContractError`
    naming the class and the method."""
    cls = type(system).__name__
    nx, nu = system.nx, system.nu
    if not system.name or system.name != system.name.lower():
        raise _bad(cls, f"name must be a non-empty lower-case string, got {system.name!r}")
    if nx < 1 or nu < 1:
        raise _bad(cls, f"state_names and input_names must each name at least one component, "
                        f"got {nx} and {nu}")
    if not (np.isfinite(system.dt) and system.dt > 0):
        raise _bad(cls, f"dt must be a positive number, got {system.dt!r}")
    if system.own_simulator:  # flown by its own simulator: the loop's methods are not used
        return
    unknown = [n for n in system.tracked if n not in system.state_names]
    if unknown:
        raise _bad(cls, f"tracked names '{unknown[0]}', which is not one of its state_names")
    x0 = _shape(cls, "initial_state()", system.initial_state(), (nx,))
    if not np.all(np.isfinite(x0)):
        raise _bad(cls, "initial_state() must be finite")
    lo = _shape(cls, "input_bounds()[0]", system.input_bounds()[0], (nu,))
    hi = _shape(cls, "input_bounds()[1]", system.input_bounds()[1], (nu,))
    if np.any(lo > hi) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise _bad(cls, "input_bounds() must be finite with lo <= hi")
    _shape(cls, "state_bounds()[0]", system.state_bounds()[0], (nx,))
    _shape(cls, "state_bounds()[1]", system.state_bounds()[1], (nx,))
    _shape(cls, "reference(t)[0]", system.reference(0.0)[0], (nx,))
    ur = _shape(cls, "reference(t)[1]", system.reference(0.0)[1], (nu,))
    w = np.asarray(system.disturbance(np.random.default_rng(0), 0), dtype=np.float64)
    x1 = _shape(cls, "plant_step(x, u, w)", system.plant_step(x0, np.clip(ur, lo, hi), w), (nx,))
    if not np.all(np.isfinite(x1)):
        raise _bad(cls, "plant_step(x, u, w) returned a non-finite state from the initial state")
    try:
        ocp = system.linear_ocp(0.0, x0, None, 2)
    except ParameterError as exc:
        raise _bad(cls, f"linear_ocp(): {exc}") from None
    if not isinstance(ocp, LinearOCP):
        raise _bad(cls, f"linear_ocp() must return a LinearOCP, got {type(ocp).__name__}")
    if (ocp.nx, ocp.nu, ocp.N) != (nx, nu, 2):
        raise _bad(cls, f"linear_ocp(t, x, guess, horizon=2) must have nx = {nx}, nu = {nu} and "
                        f"N = 2, got nx = {ocp.nx}, nu = {ocp.nu}, N = {ocp.N}")
