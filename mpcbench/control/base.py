"""The controller interface: one ``step`` per outer-loop period.

A controller runs at its own period (the seed's MPC: Ts = 0.01 s). Each step
returns a :class:`Command` that the simulator holds until the next step. A
controller either has an inner loop (``inner``, an :class:`~mpcbench.model.smc.SMC`
that the simulator runs at the inner rate, compiled) and commands a velocity
for it, or has none (``inner is None``) and commands the four rotor thrusts
directly (the NMPC baseline). How a controller is built for a study run is its
controller type's business (:mod:`mpcbench.control.registry`).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from mpcbench.backends.base import Backend, SolveResult
    from mpcbench.model.references import Reference
    from mpcbench.model.smc import SMC

__all__ = ["Command", "Controller", "exact_scorer", "resolve_backend"]


def resolve_backend(backend: Backend | str, backend_options: dict[str, Any] | None) -> Backend:
    """``backend`` as a Backend instance: a registered name built with ``backend_options``, or
    an instance as given (``ParameterError`` if options come with an instance, or ``backend`` is
    neither)."""
    from mpcbench.backends.base import Backend
    from mpcbench.backends.registry import get_solver
    from mpcbench.errors import ParameterError

    if isinstance(backend, str):
        backend = get_solver(backend, **(backend_options or {}))
    elif backend_options:
        raise ParameterError("backend_options are only used when backend is given by name")
    if not isinstance(backend, Backend):
        raise ParameterError(f"backend must be a Backend instance or a registered name, got "
                             f"{backend!r}")
    return backend


def exact_scorer(score_against: str | None) -> Backend | None:
    """The exact QP backend named by ``score_against`` that scores a controller's answers (None
    for None; ``ParameterError`` for a backend of another kind)."""
    if score_against is None:
        return None
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import get_solver
    from mpcbench.errors import ParameterError

    ref = get_solver(score_against)
    if ref.kind is not Kind.EXACT_QP:
        raise ParameterError(f"score_against must name an exact QP backend, got "
                             f"'{score_against}' ({ref.kind.value})")
    return ref


@dataclass
class Command:
    """What a controller's step returns; held by the simulator until the next step.

    Attributes
    ----------
    velocity : (3,) ndarray or None
        Inertial-frame velocity command for the translational SMC (m/s), at the
        start of the period.
    acceleration : (3,) ndarray
        Rate of change of the velocity command over the period (m/s^2): the
        inner loop uses ``velocity + acceleration * tau`` and feeds it forward.
    yaw, yaw_rate : float
        Yaw command (rad) and its rate (rad/s), ramped the same way.
    body_rates : (3,) ndarray or None
        Body-rate command for the rotational SMC (rad/s). ``None``: the inner
        loop's own attitude loop produces it (roll/pitch from the force demand).
    thrusts : (4,) ndarray or None
        Rotor thrusts (N) for controllers without an inner loop.
    solve : SolveResult or None
        The optimiser's result at this step (timing and status are logged).
    info : dict
        Further per-step numbers to log (e.g. ``cost_gap`` of a metaheuristic).
    """

    velocity: np.ndarray | None = None
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    yaw_rate: float = 0.0
    body_rates: np.ndarray | None = None
    thrusts: np.ndarray | None = None
    solve: SolveResult | None = None
    info: dict[str, float] = field(default_factory=dict)


class Controller(abc.ABC):
    """Base class of every closed-loop controller."""

    #: a short name for tables
    name: str = "controller"
    #: outer-loop period (s); a multiple of the simulator's inner step
    period: float = 0.01
    #: the inner loop run by the simulator at the inner rate, or None
    inner: SMC | None = None

    def reset(self, reference: Reference, state0: np.ndarray) -> None:
        """Prepare a new run (clear integrators, warm starts, solver state)."""
        if self.inner is not None:
            self.inner.reset()

    @abc.abstractmethod
    def step(self, t: float, state: np.ndarray, reference: Reference) -> Command:
        """One outer-loop step at time ``t`` (s) from the measured 12-state ``state``."""

    def describe(self) -> dict[str, Any]:
        """Settings worth recording with the results."""
        return {"name": self.name, "period": self.period}
