"""The controller types a study can name, one object per kind: ``smc``, ``mpc-smc``, ``nmpc``,
``se3``.

A :class:`ControllerType` says everything the study machinery needs: its presets (each
with the SMC gains it starts from), which kinds of backend it takes (none, QP backends, NMPC
backends), how to build the controller of one run, and the per-step numbers its controllers
log (:class:`StepInfo`, which become metrics a study table can ask for). Study validation,
the runner and the metric table derive from these objects; adding a controller type is one
more entry in :func:`_builtin_types` here (or :func:`register_controller_type` at run time,
for notebooks and tests).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from mpcbench.backends.base import Kind
from mpcbench.control.base import Controller
from mpcbench.errors import ParameterError
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.smc import SMCGains

__all__ = ["EXACT_REFERENCES", "BuildRequest", "ControllerType", "StepInfo", "SystemRequest",
           "cascade_settings",
           "controller_type",
           "controller_types", "exact_reference", "register_controller_type",
           "unregister_controller_type"]

#: exact backends that score a non-exact one in the cascade (``score_against``): the first installed
EXACT_REFERENCES = ("daqp", "proxqp", "clarabel", "osqp")


@dataclass(frozen=True)
class StepInfo:
    """A number a controller logs at every step (``Command.info[name]``).

    It becomes the metrics ``<name>_mean``, ``<name>_median``, ``<name>_p95`` and ``<name>_max``
    over the whole run.
    """

    name: str
    """Key in ``Command.info``."""
    unit: str
    """SI unit (``""`` for a count, a flag or a ratio)."""
    description: str
    """One line."""
    aggregate: str = "completed"
    """Which runs a study summary averages its metrics over: ``"completed"`` or ``"all"``."""
    timing: bool = False
    """Whether it measures wall-clock time."""


@dataclass(frozen=True)
class BuildRequest:
    """What one run asks of a controller type (plain data, from the study's run spec)."""

    preset: str
    """A preset name of the type (``"-"`` for a type without presets)."""
    backend: str
    """A registered backend name (``"-"`` for a type without backends)."""
    options: dict[str, Any]
    """Options of the backend (the runner adds ``seed`` for a stochastic one)."""
    gains: SMCGains | None
    """The preset's SMC gains with the scenario's overrides (None for a type without presets)."""
    believed: QuadrotorParams
    """The parameters the controller believes in."""
    coordinates: str = "as-posed"
    """The coordinates the controller's QPs are handed to a search backend in (the scenario's
    ``coordinates``; only for types that take QP backends)."""


@dataclass(frozen=True)
class SystemRequest:
    """What one run on a system of :mod:`mpcbench.systems` asks of a controller type."""

    system: Any
    """The :class:`~mpcbench.systems.System` instance the run flies (checked)."""
    backend: str
    """A registered backend name (``"-"`` for a type without backends)."""
    options: dict[str, Any]
    """The controller's settings and the backend's options (the runner adds ``seed`` for a
    stochastic backend)."""


@dataclass(frozen=True)
class ControllerType:
    """One kind of controller a study can name in ``[[controllers]] type``."""

    name: str
    """The ``type`` of a study's ``[[controllers]]`` entry."""
    description: str
    """One line, for listings and docs."""
    build: Callable[[BuildRequest], Controller]
    """Builds the controller of one run."""
    presets: Mapping[str, SMCGains] = field(default_factory=dict)
    """Preset name -> the SMC gains it starts from; empty: the type takes no presets."""
    default_presets: tuple[str, ...] = ()
    """Presets of a ``[[controllers]]`` entry that lists none."""
    backend_kinds: frozenset[Kind] = frozenset()
    """Kinds of backend it takes; empty: the type takes no backends (it has no optimiser)."""
    step_info: tuple[StepInfo, ...] = ()
    """The per-step numbers its controllers log."""
    settings: Mapping[str, str] = field(default_factory=dict)
    """Options of the controller itself, not of its backend (name -> one line), given in a study's
    ``[[controllers]] settings`` or swept; every other option goes to the backend."""
    check_settings: Callable[[str, str, Mapping[str, Any]], None] | None = None
    """``check_settings(preset, backend, settings)`` raises ``ParameterError`` on a bad value."""
    code_settings: tuple[str, ...] = ()
    """The settings whose values select other code (compiled kernels, another solver path): a
    study warms a controller up once per value, untimed (the others only change sizes)."""
    warm_settings: Mapping[str, Any] = field(default_factory=dict)
    """The size settings a warm-up flies with (the smallest: the code is the same at any size,
    and a dense solver on a long horizon takes minutes per step)."""
    period: Callable[[str, str, Mapping[str, Any]], float] | None = None
    """``period(preset, backend, options)``: the outer-loop period (s) of the controller a run
    with this preset, backend and backend options builds, without building it (a study's ``dt``
    must divide it; checked when the study is read). None: known only once built (checked when
    each run starts)."""
    quadrotor: bool = True
    """Whether the type flies the seed's quadrotor (with :attr:`build`)."""
    system_build: Callable[[SystemRequest], Any] | None = None
    """Builds the controller of a run on a system of :mod:`mpcbench.systems` (a
    ``step(t, x) -> (u, info)`` object); None: the type flies the quadrotor only."""
    needs: tuple[str, ...] = ()
    """The optional methods of :class:`~mpcbench.systems.System` a system must implement for the
    type to fly it (``"casadi_dynamics"`` for an NMPC)."""
    system_check: Callable[[str, dict[str, Any]], None] | None = None
    """``system_check(backend, options)`` raises ``ParameterError`` when the backend, with these
    options, does not fly a system (checked when a study is read, for the entries that fly one);
    None: every backend the type takes does."""

    def split_options(self, options: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(settings, backend options)`` of a run's options."""
        own = {k: v for k, v in options.items() if k in self.settings}
        return own, {k: v for k, v in options.items() if k not in self.settings}

    def gains(self, preset: str, switching: str, overrides: Mapping[str, Any]) -> SMCGains | None:
        """The SMC gains of ``preset`` with the scenario's switching function and gain overrides."""
        if not self.presets:
            return None
        return dataclasses.replace(self.presets[preset], switching=switching, **overrides)


# ----------------------------------------------------------------- per-step numbers
_FALLBACK = StepInfo("fallback", "",
                     "1 when the solve gave no usable point and the controller fell back",
                     aggregate="all")
_CASCADE_INFO = (
    StepInfo("build_time", "s", "wall time of the QP build (linearisation, H, g, bounds)",
             timing=True),
    _FALLBACK,
    StepInfo("cost_gap", "",
             "relative cost gap (J - J*) / max(abs(J*), 1e-12) to the exact optimum of the QP",
             aggregate="completed"),
    StepInfo("hold_gap", "",
             "cost gap on the scale of holding the previous command, (J - J*) / (J(0) - J*): "
             "1 = no better than hold", aggregate="completed"),
    StepInfo("violation", "",
             "largest constraint violation of the backend's point, the QP's own (row units), "
             "every backend", aggregate="all"),
    StepInfo("first_move_error", "",
             "largest deviation of the applied first move from the exact one",
             aggregate="completed"),
    StepInfo("evaluations", "", "objective evaluations of the solve (metaheuristics)",
             aggregate="all"),
    StepInfo("reference_failed", "",
             "1 when the exact reference solver failed on the step's QP or its answer was not "
             "certified"),
    StepInfo("uncertified", "",
             "1 when an exact backend's point fails its certificate (KKT residuals from the QP) at "
             "its accuracy profile", aggregate="all"),
    StepInfo("dual_residual_rel", "",
             "relative dual residual |Hx + g + A'y| / size of its terms of an exact backend's "
             "answer", aggregate="all"),
    StepInfo("gap_rel", "",
             "relative duality gap of an exact backend's answer", aggregate="all"),
)
_NMPC_INFO = (
    _FALLBACK,
    StepInfo("cost", "", "the NLP objective at the solution"),
    StepInfo("nlp_violation", "",
             "largest defect or thrust-bound excess of the backend's point, the NLP's own",
             aggregate="all"),
    StepInfo("plan_thrust_min", "N", "smallest rotor thrust of the planned inputs used"),
    StepInfo("plan_thrust_max", "N", "largest rotor thrust of the planned inputs used"),
    StepInfo("step_norm", "", "infinity norm of the real-time iteration's SQP step"),
    *(StepInfo(f"dist_{c}", u, f"disturbance estimate, {what}") for c, u, what in (
        ("fx", "N", "force x (inertial)"), ("fy", "N", "force y (inertial)"),
        ("fz", "N", "force z (inertial)"), ("mx", "N m", "torque x (body)"),
        ("my", "N m", "torque y (body)"), ("mz", "N m", "torque z (body)"))),
    StepInfo("dist_force_norm", "N", "norm of the disturbance-force estimate"),
)


# --------------------------------------------------------------------- build functions
def _build_smc(req: BuildRequest) -> Controller:
    from mpcbench.control.standalone import StandaloneSMC

    return StandaloneSMC(believed=req.believed, gains=req.gains)


def _build_se3(req: BuildRequest) -> Controller:
    from mpcbench.control.geometric import GeometricController

    return GeometricController(believed=req.believed)


def _se3_period(preset: str, backend: str, options: Mapping[str, Any]) -> float:
    import inspect

    from mpcbench.control.geometric import GeometricController

    return float(inspect.signature(GeometricController).parameters["period"].default)


def exact_reference() -> str:
    """The first installed backend of :data:`EXACT_REFERENCES` (what non-exact backends are
    scored against)."""
    from mpcbench.backends.registry import available_solvers

    names = available_solvers()
    for n in EXACT_REFERENCES:
        if n in names:
            return n
    raise ParameterError(f"no exact QP backend installed to score against (one of "
                         f"{', '.join(EXACT_REFERENCES)})")


#: the cascade's own settings (``[[controllers]] settings`` of an ``mpc-smc`` entry)
_CASCADE_SETTINGS = {
    "formulation": "how the MPC's OCP reaches the backend: 'condensed' (default) or 'sparse'",
    "prediction_horizon": "N_p, replacing the preset's (steps of the MPC's sample time)",
    "control_horizon": "N_c, replacing the preset's; 'full' means N_c = N_p",
}


def cascade_settings(preset: str, settings: Mapping[str, Any]):
    """``(formulation, MPCSettings)`` of a cascade run (``ParameterError`` on a bad value)."""
    from mpcbench.control.cascade import PRESETS
    from mpcbench.control.mpc.ocp import FORMULATIONS

    formulation = settings.get("formulation", "condensed")
    if formulation not in FORMULATIONS:
        raise ParameterError(f"formulation must be one of {', '.join(map(repr, FORMULATIONS))}, "
                             f"got {formulation!r}")
    mpc = PRESETS[preset].mpc
    changes = {k: settings[k] for k in ("prediction_horizon", "control_horizon") if k in settings}
    if changes.get("control_horizon") == "full":
        changes["control_horizon"] = changes.get("prediction_horizon", mpc.prediction_horizon)
    return formulation, (mpc.replace(**changes) if changes else mpc)


def _check_cascade(preset: str, backend: str, settings: Mapping[str, Any]) -> None:
    from mpcbench.backends.registry import solver_class
    from mpcbench.control.cascade import check_formulation

    formulation, _ = cascade_settings(preset, settings)
    check_formulation(formulation, backend, solver_class(backend).kind)


def _build_cascade(req: BuildRequest) -> Controller:
    from mpcbench.backends.registry import solver_class
    from mpcbench.control.cascade import make_mpc_smc

    own = {k: v for k, v in req.options.items() if k in _CASCADE_SETTINGS}
    backend_options = {k: v for k, v in req.options.items() if k not in _CASCADE_SETTINGS}
    formulation, mpc = cascade_settings(req.preset, own)
    score = None if solver_class(req.backend).kind is Kind.EXACT_QP else exact_reference()
    return make_mpc_smc(preset=req.preset, backend=req.backend, believed=req.believed,
                        gains=req.gains, score_against=score, coordinates=req.coordinates,
                        formulation=formulation, settings=None if not own else mpc,
                        **backend_options)


def _build_nmpc(req: BuildRequest) -> Controller:
    from mpcbench.control.nmpc.controller import make_nmpc

    return make_nmpc(method=req.backend, believed=req.believed, **req.options)


def _smc_period(preset: str, backend: str, options: Mapping[str, Any]) -> float:
    import inspect

    from mpcbench.control.standalone import StandaloneSMC

    return float(inspect.signature(StandaloneSMC).parameters["period"].default)


def _cascade_period(preset: str, backend: str, options: Mapping[str, Any]) -> float:
    from mpcbench.control.cascade import PRESETS

    return float(PRESETS[preset].mpc.sample_time)


def _nmpc_period(preset: str, backend: str, options: Mapping[str, Any]) -> float:
    from mpcbench.backends.registry import solver_class

    return float(solver_class(backend).parse_options(dict(options)).step)


_ITERATIONS = StepInfo("iterations", "", "solver iterations of the step's solve "
                       "(metaheuristics: generations)", aggregate="all")
_LINEAR_INFO = (*(i for i in _CASCADE_INFO if i.name != "hold_gap"), _ITERATIONS)


def _no_quadrotor(req: BuildRequest) -> Controller:
    raise ParameterError("a linear-mpc controller flies the systems of mpcbench.systems, not the "
                         "quadrotor (its MPC is the mpc-smc cascade)")


def _builtin_types() -> list[ControllerType]:
    from mpcbench.control.cascade import PRESETS
    from mpcbench.control.linear_mpc import SETTINGS, build_linear_mpc, check_settings
    from mpcbench.control.system_nmpc import build_system_nmpc, check_system_nmpc

    return [
        ControllerType("smc",
                       "the standalone SMC: velocity command from the position error, no optimiser",
                       _build_smc, presets={"seed": SMCGains.seed(), "tuned": SMCGains.tuned()},
                       default_presets=("tuned",), period=_smc_period),
        ControllerType("mpc-smc",
                       "the seed's cascade: velocity-loop MPC (a QP backend) over the SMC",
                       _build_cascade, presets={name: p.gains for name, p in PRESETS.items()},
                       default_presets=("tuned",),
                       backend_kinds=frozenset({Kind.EXACT_QP, Kind.METAHEURISTIC,
                                                Kind.BASELINE}),
                       step_info=_CASCADE_INFO, settings=_CASCADE_SETTINGS,
                       check_settings=_check_cascade, code_settings=("formulation",),
                       warm_settings={"prediction_horizon": 5, "control_horizon": 5},
                       period=_cascade_period),
        ControllerType("nmpc",
                       "nonlinear MPC (an NMPC backend): the quadrotor's, commanding the rotor "
                       "thrusts, or any system's with CasADi dynamics",
                       _build_nmpc, backend_kinds=frozenset({Kind.NLP}),
                       step_info=(*_NMPC_INFO, _ITERATIONS), period=_nmpc_period,
                       system_build=build_system_nmpc, needs=("casadi_dynamics",),
                       system_check=check_system_nmpc),
        ControllerType("se3",
                       "the geometric SE(3) tracking controller (Lee, Leok, McClamroch 2010) "
                       "commanding the rotor thrusts, no optimiser", _build_se3,
                       period=_se3_period),
        ControllerType("linear-mpc",
                       "MPC of any system of mpcbench.systems on its (linearised) LinearOCP, a QP "
                       "backend (condensed or sparse)", _no_quadrotor,
                       backend_kinds=frozenset({Kind.EXACT_QP, Kind.METAHEURISTIC,
                                                Kind.BASELINE}),
                       step_info=_LINEAR_INFO, settings=SETTINGS, check_settings=check_settings,
                       code_settings=("formulation",), warm_settings={"horizon": 2},
                       quadrotor=False, system_build=build_linear_mpc),
    ]


# --------------------------------------------------------------------------- registry
_EXTRA: dict[str, ControllerType] = {}


@lru_cache(maxsize=1)
def _builtins() -> dict[str, ControllerType]:
    return {t.name: t for t in _builtin_types()}


def controller_types() -> dict[str, ControllerType]:
    """Every controller type by name (the built-in ones, then those registered at run time)."""
    return {**_builtins(), **_EXTRA}


def controller_type(name: str) -> ControllerType:
    """The controller type ``name`` (``ParameterError`` listing the known ones otherwise)."""
    types = controller_types()
    try:
        return types[name]
    except KeyError:
        raise ParameterError(f"unknown controller type '{name}'; "
                             f"known: {', '.join(types)}") from None


def register_controller_type(ctype: ControllerType) -> None:
    """Add a controller type for this process (notebooks, tests; spawned workers do not see it)."""
    if not isinstance(ctype, ControllerType):
        raise TypeError(f"register_controller_type needs a ControllerType, got {ctype!r}")
    _EXTRA[ctype.name] = ctype


def unregister_controller_type(name: str) -> None:
    """Remove a controller type added with :func:`register_controller_type`."""
    _EXTRA.pop(name, None)
