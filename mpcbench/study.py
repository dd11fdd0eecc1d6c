"""Study definitions: a TOML file describing a grid of closed-loop runs.

A study is the grid controllers x backends x presets x scenarios x seeds, the
duration, the metrics window and the tables to produce. It is validated
completely before anything runs; every error is one line naming the file, the
key and what was expected (:class:`~mpcbench.errors.StudyError`).

Schema (see ``studies/*.toml`` for complete examples)::

    [study]
    name = "optimisers"          # required
    description = "..."          # optional
    duration = 60.0              # required, s
    dt = 0.001                   # inner step, s (default 0.001)
    seeds = [0, 1, 2, 3, 4]      # seeds of stochastic backends (default [0])
    time_limit = 900.0           # wall-clock budget per run, s (default none)
    window = [10.0, 60.0]        # metrics window, s (default [0, duration])
    settle_tol = 0.1             # settling threshold, m

    [[controllers]]              # one or more
    type = "mpc-smc"             # "mpc-smc", "smc" or "nmpc"
    presets = ["tuned"]          # default ["tuned"]
    backends = ["exact", "ssa"]  # mpc-smc: backend names, "exact" = every installed exact QP backend;
                                 # nmpc: "nmpc-ipopt" / "nmpc-rti"; smc: none
    [controllers.options.ssa]    # options per backend (optional)
    population = 20

    [[scenarios]]                # one or more
    name = "helix"               # required, unique
    reference = "helix"          # a name or a table {name = "helix", radius = 20.0, ...}
    disturbance = "seed"         # a name or a table {name = "terms", terms = [...]}
    plant = { kappa = 0.05 }     # overrides of the plant's true parameters
    belief = { mass = 1.2, inertia = 1.2 }  # controller's believed mass/inertia as factors of the plant's
    switching = "sat"            # SMC switching function: "sat" or "sign"
    gains = { k_v = 1.0 }        # overrides of the preset's SMC gains (SMCGains fields)
    window = [10.0, 60.0]        # optional override of the study's window

    [[tables]]                   # one or more
    name = "accuracy"            # required
    title = "..."                # optional
    metrics = ["rmse_x", "max_position_error"]
    scenarios = ["helix"]        # optional filter
    baseline = "nominal"         # optional: add the RMSE norm and its change against this scenario
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import MpcbenchError, StudyError

__all__ = ["Study", "Scenario", "ControllerGroup", "TableSpec", "RunSpec", "load_study", "parse_study",
           "CONTROLLER_TYPES", "KNOWN_METRICS"]

CONTROLLER_TYPES = ("mpc-smc", "smc", "nmpc")
KNOWN_METRICS = ("rmse_x", "rmse_y", "rmse_z", "max_position_error", "settling_time", "max_attitude_error",
                 "control_effort", "chattering", "solve_time_mean", "solve_time_median", "solve_time_p95",
                 "solve_time_max", "deadline_misses", "deadline_miss_rate", "cost_gap_mean", "cost_gap_p95",
                 "cost_gap_max", "violation_max", "first_move_error_mean", "evaluations_mean", "solver_failures",
                 "fallback_mean", "t_end", "wall_time")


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
        from .registry import solver_class

        out: list[RunSpec] = []
        for group in self.controllers:
            backends = group.backends or ("-",)
            for preset in group.presets:
                for backend in backends:
                    stochastic = backend != "-" and solver_class(backend).stochastic
                    for sc in self.scenarios:
                        for seed in (self.seeds if stochastic else (0,)):
                            parts = [group.type, preset, backend, sc.name] + ([f"s{seed}"] if stochastic else [])
                            run_id = re.sub(r"[^A-Za-z0-9_.+-]", "_", ".".join(parts))
                            out.append(RunSpec(run_id, group.type, preset, backend,
                                               dict(group.options.get(backend, {})), sc, int(seed),
                                               self.duration, self.dt, sc.window or self.window,
                                               self.settle_tol, self.time_limit, stochastic))
        ids = [r.run_id for r in out]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise StudyError(f"{self.path}: the grid has two runs named '{dup}' (repeated backend or preset?)")
        return out


# --------------------------------------------------------------------- parsing
class _Ctx:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, expected: str, got: Any = None) -> None:
        found = "" if got is None else f", got {got!r}"
        raise StudyError(f"{self.path}: {key}: expected {expected}{found}")


def _check_keys(ctx: _Ctx, table: Any, where: str, allowed: set[str], required: set[str] = frozenset()):
    if not isinstance(table, dict):
        ctx.fail(where, "a table", table)
    for k in table:
        if k not in allowed:
            ctx.fail(f"{where}.{k}" if where else k, f"one of the keys {', '.join(sorted(allowed))} (unknown key)")
    for k in sorted(required):
        if k not in table:
            raise StudyError(f"{ctx.path}: {where + '.' if where else ''}{k}: missing required key")


def _number(ctx, key, v, *, positive=False, nonneg=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        ctx.fail(key, "a finite number", v)
    if positive and not v > 0:
        ctx.fail(key, "a positive number", v)
    if nonneg and v < 0:
        ctx.fail(key, "a non-negative number", v)
    return float(v)


def _str(ctx, key, v):
    if not isinstance(v, str) or not v:
        ctx.fail(key, "a non-empty string", v)
    return v


def _str_list(ctx, key, v, *, allow_empty=False):
    if not isinstance(v, list) or (not v and not allow_empty) or not all(isinstance(s, str) and s for s in v):
        ctx.fail(key, "a non-empty list of strings", v)
    return tuple(v)


def _window(ctx, key, v):
    if not isinstance(v, list) or len(v) != 2:
        ctx.fail(key, "a list [start, end] of two numbers", v)
    a, b = (_number(ctx, key, x, nonneg=True) for x in v)
    if b <= a:
        ctx.fail(key, "end > start", v)
    return (a, b)


def _named_table(ctx, key, v, default_name=None):
    if isinstance(v, str):
        return {"name": v}
    if isinstance(v, dict):
        if "name" not in v:
            raise StudyError(f"{ctx.path}: {key}.name: missing required key")
        _str(ctx, f"{key}.name", v["name"])
        return dict(v)
    ctx.fail(key, "a name or a table with a 'name' key", v)


def _validate_scenario_objects(ctx, key, sc: Scenario):
    """Build the reference, disturbance and parameters once, to fail before running."""
    from .disturbances import make_disturbance
    from .params import QuadrotorParams
    from .references import make_reference

    try:
        r = dict(sc.reference)
        make_reference(r.pop("name"), **r)
    except (MpcbenchError, TypeError, ValueError) as exc:
        raise StudyError(f"{ctx.path}: {key}.reference: {exc}") from None
    try:
        d = dict(sc.disturbance)
        make_disturbance(d.pop("name"), **d)
    except (MpcbenchError, TypeError, ValueError) as exc:
        raise StudyError(f"{ctx.path}: {key}.disturbance: {exc}") from None
    try:
        QuadrotorParams(**sc.plant)
    except TypeError as exc:
        bad = str(exc).split("'")[1] if "'" in str(exc) else str(exc)
        raise StudyError(f"{ctx.path}: {key}.plant.{bad}: unknown parameter of the quadrotor") from None
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}.plant: {exc}") from None


def _validate_gains(ctx, key, gains: dict) -> None:
    import dataclasses

    from .params import SMCGains

    names = {f.name for f in dataclasses.fields(SMCGains)}
    for k in gains:
        if k not in names:
            ctx.fail(f"{key}.{k}", f"an SMC gain among {', '.join(sorted(names))}")
    try:
        SMCGains.tuned(**gains)
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}: {exc}") from None


def _validate_backend(ctx, key, name: str, ctype: str, options: dict) -> None:
    from .backend import Kind
    from .registry import solver_class

    try:
        cls = solver_class(name)
        cls.check_installed()
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}: {exc}") from None
    if ctype == "mpc-smc" and cls.kind not in (Kind.EXACT_QP, Kind.METAHEURISTIC):
        ctx.fail(key, "a QP backend (exact or metaheuristic) for an mpc-smc controller", name)
    if ctype == "nmpc" and name not in ("nmpc-ipopt", "nmpc-rti"):
        ctx.fail(key, "an NMPC backend (nmpc-ipopt or nmpc-rti) for an nmpc controller", name)
    try:
        cls.parse_options(dict(options))
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}: {exc}") from None


def parse_study(text: str, path: str | Path = "<study>") -> Study:
    """Parse and validate a study from TOML text (``path`` is used in messages)."""
    path = Path(path)
    ctx = _Ctx(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: TOML syntax error: {exc}") from None
    _check_keys(ctx, data, "", {"study", "controllers", "scenarios", "tables"},
                {"study", "controllers", "scenarios", "tables"})
    st = data["study"]
    _check_keys(ctx, st, "study", {"name", "description", "duration", "dt", "seeds", "time_limit", "window",
                                   "settle_tol"}, {"name", "duration"})
    name = _str(ctx, "study.name", st["name"])
    description = st.get("description", "")
    if not isinstance(description, str):
        ctx.fail("study.description", "a string", description)
    duration = _number(ctx, "study.duration", st["duration"], positive=True)
    dt = _number(ctx, "study.dt", st.get("dt", 1e-3), positive=True)
    seeds = st.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                          for s in seeds):
        ctx.fail("study.seeds", "a non-empty list of non-negative integers", seeds)
    if len(set(seeds)) != len(seeds):
        ctx.fail("study.seeds", "distinct seeds", seeds)
    time_limit = st.get("time_limit")
    if time_limit is not None:
        time_limit = _number(ctx, "study.time_limit", time_limit, positive=True)
    window = _window(ctx, "study.window", st["window"]) if "window" in st else (0.0, duration)
    settle_tol = _number(ctx, "study.settle_tol", st.get("settle_tol", 0.1), positive=True)

    ctrls = data["controllers"]
    if not isinstance(ctrls, list) or not ctrls:
        ctx.fail("controllers", "a non-empty array of tables [[controllers]]", ctrls)
    groups = []
    for i, c in enumerate(ctrls):
        key = f"controllers[{i}]"
        _check_keys(ctx, c, key, {"type", "presets", "backends", "options"}, {"type"})
        ctype = c["type"]
        if ctype not in CONTROLLER_TYPES:
            ctx.fail(f"{key}.type", f"one of {', '.join(CONTROLLER_TYPES)}", ctype)
        if ctype == "nmpc":
            if "presets" in c:
                ctx.fail(f"{key}.presets", "no presets for an nmpc controller (set its backend options)")
            presets = ("-",)
        else:
            presets = _str_list(ctx, f"{key}.presets", c.get("presets", ["tuned"]))
        allowed = _cascade_presets() if ctype == "mpc-smc" else ("seed", "tuned")
        for p in (() if ctype == "nmpc" else presets):
            if p not in allowed:
                ctx.fail(f"{key}.presets", f"presets among {', '.join(allowed)}", p)
        options = c.get("options", {})
        if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
            ctx.fail(f"{key}.options", "a table of per-backend option tables", options)
        if ctype == "smc":
            if "backends" in c:
                ctx.fail(f"{key}.backends", "no backends for an smc controller (it has no optimiser)", c["backends"])
            backends: tuple[str, ...] = ()
        else:
            if "backends" not in c:
                raise StudyError(f"{path}: {key}.backends: missing required key (a {ctype} controller needs backends)")
            raw = _str_list(ctx, f"{key}.backends", c["backends"])
            backends = tuple(_expand_backends(raw))
            if not backends:
                ctx.fail(f"{key}.backends", "at least one installed backend", list(raw))
            for j, b in enumerate(backends):
                _validate_backend(ctx, f"{key}.backends[{j}]", b, ctype, options.get(b, {}))
        for b in options:
            if b not in backends:
                ctx.fail(f"{key}.options.{b}", f"options only for the listed backends ({', '.join(backends) or 'none'})")
        groups.append(ControllerGroup(ctype, presets, backends, {k: dict(v) for k, v in options.items()}))

    scs = data["scenarios"]
    if not isinstance(scs, list) or not scs:
        ctx.fail("scenarios", "a non-empty array of tables [[scenarios]]", scs)
    scenarios = []
    for i, s in enumerate(scs):
        key = f"scenarios[{i}]"
        _check_keys(ctx, s, key, {"name", "reference", "disturbance", "plant", "belief", "switching", "window",
                                  "gains"}, {"name", "reference"})
        sname = _str(ctx, f"{key}.name", s["name"])
        ref = _named_table(ctx, f"{key}.reference", s["reference"])
        dist = _named_table(ctx, f"{key}.disturbance", s.get("disturbance", "none"))
        plant = s.get("plant", {})
        if not isinstance(plant, dict):
            ctx.fail(f"{key}.plant", "a table of quadrotor parameters", plant)
        belief = s.get("belief", {})
        _check_keys(ctx, belief, f"{key}.belief", {"mass", "inertia"})
        belief = {k: _number(ctx, f"{key}.belief.{k}", v, positive=True) for k, v in belief.items()}
        sw = s.get("switching", "sat")
        if sw not in ("sat", "sign"):
            ctx.fail(f"{key}.switching", "'sat' or 'sign'", sw)
        win = _window(ctx, f"{key}.window", s["window"]) if "window" in s else None
        gains = s.get("gains", {})
        if not isinstance(gains, dict):
            ctx.fail(f"{key}.gains", "a table of SMC gain overrides", gains)
        if "switching" in gains:
            ctx.fail(f"{key}.gains.switching", f"the switching function in {key}.switching, not in gains")
        _validate_gains(ctx, f"{key}.gains", gains)
        sc = Scenario(sname, ref, dist, dict(plant), belief, sw, win, dict(gains))
        _validate_scenario_objects(ctx, key, sc)
        scenarios.append(sc)
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        ctx.fail("scenarios", "unique scenario names", names)

    tbs = data["tables"]
    if not isinstance(tbs, list) or not tbs:
        ctx.fail("tables", "a non-empty array of tables [[tables]]", tbs)
    tables = []
    for i, t in enumerate(tbs):
        key = f"tables[{i}]"
        _check_keys(ctx, t, key, {"name", "title", "metrics", "scenarios", "baseline"}, {"name", "metrics"})
        tname = _str(ctx, f"{key}.name", t["name"])
        metrics = _str_list(ctx, f"{key}.metrics", t["metrics"])
        for m in metrics:
            if m not in KNOWN_METRICS:
                ctx.fail(f"{key}.metrics", f"metric names among {', '.join(KNOWN_METRICS)}", m)
        tsc = t.get("scenarios")
        if tsc is not None:
            tsc = _str_list(ctx, f"{key}.scenarios", tsc)
            for s in tsc:
                if s not in names:
                    ctx.fail(f"{key}.scenarios", f"scenario names among {', '.join(names)}", s)
        title = t.get("title", tname)
        if not isinstance(title, str):
            ctx.fail(f"{key}.title", "a string", title)
        baseline = t.get("baseline")
        if baseline is not None and baseline not in names:
            ctx.fail(f"{key}.baseline", f"a scenario name among {', '.join(names)}", baseline)
        tables.append(TableSpec(tname, title, metrics, tsc, baseline))

    study = Study(path, name, description, duration, dt, tuple(seeds), time_limit, window, settle_tol,
                  groups, scenarios, tables, hashlib.sha256(text.encode()).hexdigest(), text)
    if window[0] >= duration:
        ctx.fail("study.window", f"a window starting before the duration ({duration} s)", list(window))
    if not study.runs():
        ctx.fail("controllers", "a grid with at least one run")
    return study


def _cascade_presets() -> tuple[str, ...]:
    from .cascade import PRESETS

    return tuple(PRESETS)


def _expand_backends(raw) -> list[str]:
    from .backend import Kind
    from .registry import available_solvers, solver_class

    out: list[str] = []
    for name in raw:
        if name == "exact":
            for n in available_solvers():
                if solver_class(n).kind is Kind.EXACT_QP and n not in out:
                    out.append(n)
        elif name not in out:
            out.append(name)
    return out


def load_study(path: str | Path) -> Study:
    """Read and validate a study file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise StudyError(f"{path}: no such study file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: cannot read the study file: {exc}") from None
    return parse_study(text, path)


def spec_to_json(spec: RunSpec) -> str:
    d = dict(spec.__dict__)
    d["scenario"] = dict(spec.scenario.__dict__)
    return json.dumps(d, sort_keys=True, default=list)
