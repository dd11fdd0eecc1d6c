"""The generic linear MPC: any system's :class:`~mpcbench.core.ocp.LinearOCP`, posed as a QP
(condensed or sparse) and handed to any QP backend.

At every step the system poses its OCP from the measured state (a nonlinear system linearises
along the previous plan moved one stage on: LTV MPC), the poser turns it into a QP, the backend
solves it (warm-started with the previous answer moved one stage on), and the first input of an
answer that satisfies its QP (:data:`~mpcbench.core.qp.VIOLATION_TOL`) is applied. An answer that
does not (a failed solve, a point outside the constraints) is a *fallback* step: the previous
plan's next input is applied, or the input reference at the first step, saturated. Exact backends'
answers carry their certificate (stationarity, complementarity, gap at the tolerance asked for):
the step logs whether it held. With ``score_against`` every QP is also solved by an exact backend
and the step's cost gap and first-move error are logged against its certified answer.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from mpcbench.backends.base import Backend, Kind
from mpcbench.backends.registry import solver_class
from mpcbench.control.base import exact_scorer, resolve_backend
from mpcbench.core.ocp import FORMULATIONS, Poser
from mpcbench.core.qp import VIOLATION_TOL
from mpcbench.core.scoring import score
from mpcbench.errors import ParameterError

__all__ = ["SETTINGS", "LinearMPC", "build_linear_mpc", "check_settings"]


class LinearMPC:
    """MPC of ``system`` with a QP backend.

    Parameters
    ----------
    system : mpcbench.systems.System
        (Not imported here: the systems layer sits above control, as a system bundles its
        controllers.)
    backend : Backend or str
        An instance or a registered name (built with ``backend_options``).
    formulation : str
        ``"condensed"`` (default) or ``"sparse"``; the sparse form needs an exact backend (a search
        backend samples inputs, which only the condensed form parametrises).
    horizon : int, optional
        Stages (default the system's :attr:`~System.horizon`).
    warm_start : bool
        Pass the previous answer moved one stage on to the backend (default).
    score_against : str, optional
        An exact backend that solves every QP too, for the cost gap.
    """

    def __init__(self, system: Any, backend: Backend | str = "daqp", *,
                 formulation: str = "condensed", horizon: int | None = None,
                 warm_start: bool = True, backend_options: dict[str, Any] | None = None,
                 score_against: str | None = None) -> None:
        backend = resolve_backend(backend, backend_options)
        if backend.kind not in (Kind.EXACT_QP, Kind.METAHEURISTIC, Kind.BASELINE):
            raise ParameterError(f"backend '{backend.name}' ({backend.kind.value}) does not solve "
                                 f"QPs; the linear MPC takes QP backends")
        if formulation not in FORMULATIONS:
            raise ParameterError(f"formulation must be one of {', '.join(FORMULATIONS)}, got "
                                 f"{formulation!r}")
        if formulation == "sparse" and backend.kind is not Kind.EXACT_QP:
            raise ParameterError(f"formulation 'sparse' needs an exact QP backend, got "
                                 f"'{backend.name}' ({backend.kind.value}): a search backend "
                                 f"samples the inputs, which only the condensed form parametrises")
        self.system = system
        self.backend = backend
        self.formulation = formulation
        self.horizon = int(horizon if horizon is not None else system.horizon)
        if self.horizon < 1:
            raise ParameterError(f"horizon must be >= 1, got {self.horizon}")
        self.warm_start = bool(warm_start)
        self.period = float(system.dt)
        self.poser = Poser(formulation)
        self.reference_backend: Backend | None = exact_scorer(score_against)
        self.score_against = score_against
        self.name = f"linear-mpc:{backend.name}"
        self._exact = backend.kind is Kind.EXACT_QP
        self.reset()

    def reset(self) -> None:
        """Start a new flight: no plan, the backend's and the poser's state dropped."""
        self.backend.reset()
        if self.reference_backend is not None:
            self.reference_backend.reset()
        self.poser.reset()
        self.system.prepare(self.horizon)
        self._x_prev: np.ndarray | None = None
        self._plan: np.ndarray | None = None  # (N, nu) inputs of the last accepted answer

    def _guess(self) -> np.ndarray | None:
        if self._plan is None:
            return None
        return np.concatenate([self._plan[1:], self._plan[-1:]])

    def step(self, t: float, x: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        """The input to apply at time ``t`` from the measured state ``x``, and the step's log."""
        sys_ = self.system
        guess = self._guess()
        t0 = time.perf_counter()
        ocp = sys_.linear_ocp(t, x, guess, self.horizon)
        qp = self.poser.build(ocp)
        build = time.perf_counter() - t0
        warm = self.poser.shift(self._x_prev) if self.warm_start and self._x_prev is not None \
            else None
        result = self.backend.solve(qp, warm_start=warm)
        violation = result.violation if result.ok else math.inf
        info: dict[str, float] = {"build_time": build, "solve_time": result.wall_time,
                                  "iterations": float(result.iterations),
                                  "evaluations": float(result.evaluations)}
        cert = result.certificate if self._exact and result.ok else None
        if cert is not None:
            info.update(uncertified=0.0 if result.certified else 1.0,
                        dual_residual_rel=cert.dual_rel, gap_rel=cert.gap_rel)
        lo, hi = sys_.input_bounds()
        if violation <= VIOLATION_TOL:
            z = result.x
            self._x_prev = z
            self._plan = self.poser.inputs(z)
            u = z[self.poser.first_move].copy()
            info.update(fallback=0.0, violation=violation)
        else:
            u = guess[0].copy() if guess is not None else ocp.u_ref[0].copy()
            self._x_prev = None
            self._plan = None
            info.update(fallback=1.0, violation=violation)
        if self.reference_backend is not None:
            ref = self.reference_backend.solve(qp)
            trusted = ref.ok and ref.certified
            if trusted:
                sc = score(qp, result.x if info["fallback"] == 0.0 else None, ref.x, ocp.nu)
                info.update(cost_gap=sc.cost_gap, first_move_error=sc.first_move_error)
            else:
                info.update(cost_gap=math.nan, first_move_error=math.nan)
            info["reference_failed"] = 0.0 if trusted else 1.0
        return np.clip(u, lo, hi), info

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "period": self.period, "backend": self.backend.name,
                "formulation": self.formulation, "horizon": self.horizon,
                "warm_start": self.warm_start, "score_against": self.score_against}


# ------------------------------------------- the linear-mpc controller type's pieces
#: the generic linear MPC's own settings (``[[controllers]] settings`` of a ``linear-mpc`` entry)
SETTINGS = {
    "formulation": "how the OCP reaches the backend: 'condensed' (default) or 'sparse'",
    "horizon": "stages of the OCP, replacing the system's default",
    "warm_start": "pass the previous answer moved one stage on to the backend (default true)",
}


def check_settings(preset: str, backend: str, settings: Mapping[str, Any]) -> None:
    """``ParameterError`` on a bad value of a linear-mpc run's own settings."""
    formulation = settings.get("formulation", "condensed")
    if formulation not in FORMULATIONS:
        raise ParameterError(f"formulation must be one of {', '.join(map(repr, FORMULATIONS))}, "
                             f"got {formulation!r}")
    if formulation == "sparse" and solver_class(backend).kind is not Kind.EXACT_QP:
        raise ParameterError(f"formulation 'sparse' needs an exact QP backend, got '{backend}' "
                             f"(a search backend samples the inputs, which only the condensed "
                             f"form parametrises)")
    h = settings.get("horizon", 1)
    if isinstance(h, bool) or not isinstance(h, int) or h < 1:
        raise ParameterError(f"horizon must be an integer >= 1, got {h!r}")
    if not isinstance(settings.get("warm_start", True), bool):
        raise ParameterError(f"warm_start must be true or false, got {settings['warm_start']!r}")


def build_linear_mpc(req) -> LinearMPC:
    """The controller of a linear-mpc run (a :class:`~mpcbench.control.registry.SystemRequest`);
    a backend that is not exact is scored against the first installed exact one."""
    from mpcbench.control.registry import exact_reference

    own = {k: v for k, v in req.options.items() if k in SETTINGS}
    backend_options = {k: v for k, v in req.options.items() if k not in SETTINGS}
    score = None if solver_class(req.backend).kind is Kind.EXACT_QP else exact_reference()
    return LinearMPC(req.system, req.backend, formulation=own.get("formulation", "condensed"),
                     horizon=own.get("horizon"), warm_start=own.get("warm_start", True),
                     backend_options=backend_options, score_against=score)
