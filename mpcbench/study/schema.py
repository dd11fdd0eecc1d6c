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

__all__ = ["BELIEF_KEYS", "CONTROLLER_KEYS", "NO_BACKEND", "NO_PRESET", "SCENARIO_KEYS",
           "STUDY_KEYS", "TABLE_KEYS", "TOP_KEYS", "ControllerGroup", "RunSpec", "Scenario",
           "Study", "TableSpec"]

#: the keys of each section of a study file (required ones in the second set)
TOP_KEYS = ({"study", "controllers", "scenarios", "tables"},
            {"study", "controllers", "scenarios", "tables"})
STUDY_KEYS = ({"name", "description", "duration", "dt", "seeds", "time_limit", "window",
               "settle_tol"}, {"name", "duration"})
CONTROLLER_KEYS = ({"type", "presets", "backends", "options"}, {"type"})
SCENARIO_KEYS = ({"name", "reference", "disturbance", "plant", "belief", "switching", "window",
                  "gains"}, {"name", "reference"})
TABLE_KEYS = ({"name", "title", "metrics", "scenarios", "baseline"}, {"name", "metrics"})
BELIEF_KEYS: tuple[set[str], set[str]] = ({"mass", "inertia"}, set())
#: the preset and backend columns of a controller type without presets or backends
NO_PRESET = NO_BACKEND = "-"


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


@dataclass(frozen=True)
class ControllerGroup:
    type: str
    presets: tuple[str, ...]
    backends: tuple[str, ...]
    options: dict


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

    def key(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "controller": self.controller, "preset": self.preset,
                "backend": self.backend, "scenario": self.scenario.name, "seed": self.seed}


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

    def runs(self) -> list[RunSpec]:
        """Expand the grid (stochastic backends once per seed, the others once)."""
        from mpcbench.backends.registry import solver_class

        out: list[RunSpec] = []
        for group in self.controllers:
            backends = group.backends or (NO_BACKEND,)
            for preset in group.presets:
                for backend in backends:
                    stochastic = backend != NO_BACKEND and solver_class(backend).stochastic
                    for sc in self.scenarios:
                        for seed in (self.seeds if stochastic else (0,)):
                            parts = [group.type, preset, backend, sc.name] \
                                + ([f"s{seed}"] if stochastic else [])
                            run_id = re.sub(r"[^A-Za-z0-9_.+-]", "_", ".".join(parts))
                            out.append(RunSpec(run_id, group.type, preset, backend,
                                               dict(group.options.get(backend, {})), sc, int(seed),
                                               self.duration, self.dt, sc.window or self.window,
                                               self.settle_tol, self.time_limit, stochastic))
        ids = [r.run_id for r in out]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise StudyError(f"{self.path}: the grid has two runs named '{dup}' (repeated backend "
                             f"or preset?)")
        return out
