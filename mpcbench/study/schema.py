"""The data of a study: the grid of closed-loop runs a study file defines, as plain dataclasses.

A study is the grid controllers x backends x presets x scenarios x seeds, the duration,
the metrics window and the tables to produce. :mod:`mpcbench.study.parse` reads and
validates a TOML file into a :class:`Study`; :meth:`Study.runs` expands the grid into
:class:`RunSpec` objects, each everything a worker needs to run one point. Every key of the
file, with its type, default and constraint, is documented in ``docs/studies.md``; the
key sets below are what the parser accepts (a test holds the docs to them).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mpcbench.errors import StudyError

__all__ = ["BELIEF_KEYS", "CONTROLLER_KEYS", "NAME_MAX", "NAME_RULE", "NO_BACKEND", "NO_PRESET",
           "QUADROTOR", "QUADROTOR_KEYS", "RUN_ID_MAX", "SCENARIO_KEYS", "STUDY_KEYS",
           "TABLE_KEYS", "TOP_KEYS", "ControllerGroup", "RunSpec", "Scenario", "Study",
           "TableSpec", "external_plant_keys", "flies", "is_safe_name", "run_id", "sweep_label"]

#: the keys of each section of a study file (required ones in the second set)
TOP_KEYS = ({"study", "controllers", "scenarios", "tables"},
            {"study", "controllers", "scenarios", "tables"})
STUDY_KEYS = ({"name", "description", "duration", "dt", "seeds", "time_limit", "window",
               "settle_tol", "traces", "memory_limit"}, {"name", "duration"})
CONTROLLER_KEYS = ({"type", "presets", "backends", "options", "sweep", "settings"}, {"type"})
SCENARIO_KEYS = ({"name", "reference", "disturbance", "plant", "belief", "switching", "window",
                  "gains", "coordinates", "sensors", "system", "duration"}, {"name"})
#: the scenario keys of the quadrotor only (a scenario of another system refuses them)
QUADROTOR_KEYS = ("reference", "disturbance", "plant", "belief", "switching", "gains",
                  "coordinates", "sensors")
#: the system of a scenario that names none (the seed's; flown by its own simulator)
QUADROTOR = QUADROTOR_SYSTEM = "quadrotor"
TABLE_KEYS = ({"name", "title", "metrics", "scenarios", "baseline"}, {"name", "metrics"})
BELIEF_KEYS: tuple[set[str], set[str]] = ({"mass", "inertia"}, set())
def external_plant_keys() -> set[str]:
    """The keys of a scenario's ``plant`` table beside the fields of ``QuadrotorParams``:
    ``model`` and the keys of every registered plant of the quadrotor
    (:attr:`mpcbench.systems.quadrotor.Quadrotor.plants`)."""
    from mpcbench.systems.quadrotor import Quadrotor

    return {"model"}.union(*(p.keys for p in Quadrotor.plants.values()))
#: the preset and backend columns of a controller type without presets or backends
NO_PRESET = NO_BACKEND = "-"

#: Study, scenario and table names become folder and file names (``out/<study name>``,
#: ``runs/<run id>.json``, where a run id contains the scenario name), so each must be a safe
#: slug: 1 to NAME_MAX ASCII letters, digits, ``-``, ``_`` or ``.``, not starting with ``.``
#: (no path separator, no ``..`` on its own, never hidden).
NAME_MAX = 64
NAME_RULE = (f"a name of 1 to {NAME_MAX} characters, each a letter, a digit, '-', '_' or '.', "
             f"not starting with '.'")
_NAME_RE = re.compile(rf"[A-Za-z0-9_-][A-Za-z0-9_.-]{{0,{NAME_MAX - 1}}}")
#: The longest run id: ``runs/<id>.json``, ``.npz`` and their temporary names (``.<id>.json.<pid>
#: .tmp``) stay well below the usual limit of 255 bytes per file name.
RUN_ID_MAX = 200
_RUN_ID_RE = re.compile(rf"[A-Za-z0-9_+-][A-Za-z0-9_.+-]{{0,{RUN_ID_MAX - 1}}}")


def is_safe_name(name: Any) -> bool:
    """Whether ``name`` is a string following :data:`NAME_RULE`."""
    return isinstance(name, str) and _NAME_RE.fullmatch(name) is not None


def run_id(parts: list[str]) -> str:
    """The id of a run from its parts (type, preset, backend, scenario[, ``s<seed>``]): joined by
    ``.``, with every character other than letters, digits and ``_ . + -`` replaced by ``_``
    (e.g. the ``:`` of ``qpsolvers:osqp``). ``StudyError`` if the result is no safe file name
    (longer than :data:`RUN_ID_MAX` or starting with ``.``)."""
    rid = re.sub(r"[^A-Za-z0-9_.+-]", "_", ".".join(parts))
    if _RUN_ID_RE.fullmatch(rid) is None:
        short = rid if len(rid) <= 60 else rid[:57] + "..."
        raise StudyError(f"run id '{short}' ({len(rid)} characters): expected at most "
                         f"{RUN_ID_MAX} characters, not starting with '.' (it names the run's "
                         f"files)")
    return rid


@dataclass(frozen=True)
class Scenario:
    name: str
    reference: dict
    disturbance: dict
    plant: dict
    belief: dict
    switching: str
    window: tuple[float, float] | None
    gains: dict = field(default_factory=dict)
    coordinates: str = "as-posed"
    sensors: dict = field(default_factory=dict)
    """The ``sensors`` table (:class:`~mpcbench.model.sensors.SensorModel`); empty: the
    controllers see the true state. Left out of a run's spec dict when empty."""
    system: str = QUADROTOR_SYSTEM
    """The registered system the scenario flies (:mod:`mpcbench.systems`); the quadrotor by
    default. Left out of a run's spec dict when it is the quadrotor."""
    system_params: dict = field(default_factory=dict)
    """The system's parameters (the keys of the ``system`` table beside ``name``)."""
    duration: float | None = None
    """The scenario's flight length, replacing the study's (None: the study's)."""

    @property
    def quadrotor(self) -> bool:
        """Whether the scenario flies the seed's quadrotor."""
        return self.system == QUADROTOR_SYSTEM

    def plant_dt(self, study_dt: float) -> float:
        """The inner-loop and plant step of the scenario's runs: the plant's ``dt`` (RotorPy) or
        the study's."""
        return float(self.plant.get("dt", study_dt))

    @property
    def random(self) -> bool:
        """Whether the scenario itself draws random numbers (measurement noise): its runs are
        repeated once per seed of the study, as a stochastic backend's."""
        wind = self.plant.get("wind")
        return (any(float(self.sensors.get(k, 0.0)) > 0
                    for k in ("position", "velocity", "attitude", "rates"))
                or (isinstance(wind, dict) and wind.get("name") == "dryden"))

    @property
    def airframe(self) -> dict:
        """The ``plant`` table without the keys of an external plant model
        (:func:`external_plant_keys`): the fields of ``QuadrotorParams``."""
        external = external_plant_keys()
        return {k: v for k, v in self.plant.items() if k not in external}


@dataclass(frozen=True)
class ControllerGroup:
    type: str
    presets: tuple[str, ...]
    backends: tuple[str, ...]
    options: dict
    sweep: dict = field(default_factory=dict)
    """Option name -> the values to run every backend of the entry with (their product)."""
    settings: dict = field(default_factory=dict)
    """The controller's own settings (``ControllerType.settings``), for every backend."""

    def points(self) -> list[dict[str, Any]]:
        """The sweep's points (the product of its values, in file order); ``[{}]`` without one."""
        points: list[dict[str, Any]] = [{}]
        for name, values in self.sweep.items():
            points = [{**p, name: v} for p in points for v in values]
        return points


def flies(controller: str, scenario: Scenario) -> bool:
    """Whether a controller type flies the scenario's system: the quadrotor's types the
    quadrotor, the others (``ControllerType.system_build``) every other system that has what they
    need (``ControllerType.needs``)."""
    from mpcbench.control.registry import controller_type

    ct = controller_type(controller)
    if scenario.quadrotor:  # the common case, without a registry lookup per run
        return ct.quadrotor
    from mpcbench.systems.registry import flies as system_flies
    from mpcbench.systems.registry import system_class

    return system_flies(ct, system_class(scenario.system))


def sweep_label(backend: str, point: dict[str, Any]) -> str:
    """The backend column of a sweep point's runs: ``ssa[evaluations=110,population=10]``."""
    if not point:
        return backend

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        return f"{v:g}" if isinstance(v, float) else str(v)

    return f"{backend}[{','.join(f'{k}={fmt(v)}' for k, v in point.items())}]"


@dataclass(frozen=True)
class TableSpec:
    name: str
    title: str
    metrics: tuple[str, ...]
    scenarios: tuple[str, ...] | None
    baseline: str | None = None


@dataclass(frozen=True)
class RunSpec:
    """One grid point: everything a worker needs to run it (plain data, picklable)."""

    run_id: str
    controller: str
    preset: str
    backend: str
    options: dict
    scenario: Scenario
    seed: int
    duration: float
    dt: float
    window: tuple[float, float]
    settle_tol: float
    time_limit: float | None
    stochastic: bool
    label: str = ""
    """The backend column of tables and run ids: the backend's name, with the options of a sweep
    point (:func:`sweep_label`); empty means the name."""

    def key(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "controller": self.controller, "preset": self.preset,
                "backend": self.label or self.backend, "scenario": self.scenario.name,
                "seed": self.seed}


@dataclass
class Study:
    path: Path
    name: str
    description: str
    duration: float
    dt: float
    seeds: tuple[int, ...]
    time_limit: float | None
    window: tuple[float, float]
    settle_tol: float
    controllers: list[ControllerGroup]
    scenarios: list[Scenario]
    tables: list[TableSpec]
    sha256: str
    text: str = field(repr=False, default="")
    traces: bool = True
    """Whether each run's trace (``runs/<id>.npz``, for the figures) is stored; a large sweep
    keeps only its records. Not part of a run's identity."""
    memory_limit: float | None = None
    """GB of resident memory a run's process may use (``[study] memory_limit``; None: the
    runner's default, half the machine's memory over the workers). Not part of a run's
    identity."""

    def runs(self) -> list[RunSpec]:
        """Expand the grid (stochastic backends once per seed, the others once)."""
        from mpcbench.backends.registry import solver_class

        out: list[RunSpec] = []
        for group in self.controllers:
            backends = group.backends or (NO_BACKEND,)
            for preset in group.presets:
                for backend, point in ((b, p) for b in backends for p in group.points()):
                    stochastic = backend != NO_BACKEND and solver_class(backend).stochastic
                    label = sweep_label(backend, point)
                    options = {**group.settings, **group.options.get(backend, {}), **point}
                    for sc in self.scenarios:
                        if not flies(group.type, sc):
                            continue
                        seeded = stochastic or sc.random
                        for seed in (self.seeds if seeded else (0,)):
                            parts = [group.type, preset, label, sc.name] \
                                + ([f"s{seed}"] if seeded else [])
                            try:
                                rid = run_id(parts)
                            except StudyError as exc:
                                raise StudyError(f"{self.path}: {exc}") from None
                            out.append(RunSpec(rid, group.type, preset, backend, dict(options),
                                               sc, int(seed), sc.duration or self.duration,
                                               self.dt,
                                               sc.window or self.window, self.settle_tol,
                                               self.time_limit, stochastic,
                                               label if point else ""))
        ids = [r.run_id for r in out]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise StudyError(f"{self.path}: the grid has two runs named '{dup}' (repeated backend "
                             f"or preset? entries that differ only in options need a sweep, whose "
                             f"point names the run)")
        return out
