"""Reading and validating a study file into a :class:`~mpcbench.study.schema.Study`.

The study is validated completely before anything runs; every error is one line naming
the file, the key and what was expected (:class:`~mpcbench.errors.StudyError`). What a
controller entry may contain (presets, backends and their kinds; parsed by
:mod:`mpcbench.study.controller_table`) comes from its controller
type (:mod:`mpcbench.control.registry`), the metric names of a table from the metric table
(:func:`mpcbench.simulation.metrics.metric_table`). The schema, key by key, is
``docs/studies.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tomllib
from pathlib import Path
from typing import Any

from mpcbench.backends.base import Kind
from mpcbench.errors import MpcbenchError, StudyError
from mpcbench.study.controller_table import controller_group
from mpcbench.study.plant_table import sensor_table, validate_plant_model, validate_sensors
from mpcbench.study.schema import (
    BELIEF_KEYS,
    NO_BACKEND,
    QUADROTOR,
    QUADROTOR_KEYS,
    SCENARIO_KEYS,
    STUDY_KEYS,
    TABLE_KEYS,
    TOP_KEYS,
    ControllerGroup,
    Scenario,
    Study,
    TableSpec,
    flies,
)
from mpcbench.study.values import (
    MAX_PLANT_STEPS,
    Ctx,
    check_keys,
    did_you_mean,
    distinct,
    is_number,
    named_table,
    number,
    safe_name,
    seed_list,
    str_list,
    time_window,
)

__all__ = ["load_study", "parse_study", "shipped_studies"]

def _validate_scenario_objects(ctx, key, sc: Scenario):
    """Build the reference, disturbance and parameters once, to fail before running."""
    from mpcbench.model.disturbances import make_disturbance
    from mpcbench.model.params import QuadrotorParams
    from mpcbench.model.references import make_reference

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
    known = {f.name for f in dataclasses.fields(QuadrotorParams)}
    validate_plant_model(ctx, key, sc)
    for k, v in sc.airframe.items():
        if k not in known:
            raise StudyError(f"{ctx.path}: {key}.plant.{k}: unknown parameter of the quadrotor "
                             f"(parameters: {', '.join(sorted(known))})")
        if k == "inertia":
            rows = v if isinstance(v, list) and len(v) == 3 else None
            if rows is None or not (all(is_number(x) for x in rows) or all(
                    isinstance(r, list) and len(r) == 3 and all(is_number(x) for x in r)
                    for r in rows)):
                ctx.fail(f"{key}.plant.inertia", "3 numbers (principal moments, kg m^2) or a 3x3 "
                                                 "array of arrays of numbers", v)
        elif not is_number(v):
            ctx.fail(f"{key}.plant.{k}", "a number", v)
    try:
        QuadrotorParams(**sc.airframe)
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}.plant: {exc}") from None
    validate_sensors(ctx, key, sc.sensors)


def _validate_gains(ctx, key, gains: dict) -> None:
    from mpcbench.model.smc import SMCGains

    names = {f.name for f in dataclasses.fields(SMCGains)} - {"switching"}
    for k in gains:
        if k not in names:
            ctx.fail(f"{key}.{k}", f"an SMC gain among {', '.join(sorted(names))}")
    try:
        SMCGains.tuned(**gains)
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}: {exc}") from None


def parse_study(text: str, path: str | Path = "<study>") -> Study:
    """Parse and validate a study from TOML text (``path`` is used in messages)."""
    path = Path(path)
    ctx = Ctx(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: TOML syntax error: {exc}") from None
    check_keys(ctx, data, "", TOP_KEYS)
    st = data["study"]
    check_keys(ctx, st, "study", STUDY_KEYS)
    name = safe_name(ctx, "study.name", st["name"])
    description = st.get("description", "")
    if not isinstance(description, str):
        ctx.fail("study.description", "a string", description)
    duration = number(ctx, "study.duration", st["duration"], positive=True)
    dt = number(ctx, "study.dt", st.get("dt", 1e-3), positive=True)
    if duration / dt > MAX_PLANT_STEPS:
        ctx.fail("study.duration", f"at most {MAX_PLANT_STEPS} plant steps of study.dt = {dt:g} s "
                 f"(a longer dt or a shorter duration)", duration)
    seeds = seed_list(ctx, "study.seeds", st.get("seeds", [0]))
    time_limit, memory_limit = (
        None if st.get(k) is None else number(ctx, f"study.{k}", st[k], positive=True)
        for k in ("time_limit", "memory_limit"))
    window = (time_window(ctx, "study.window", st["window"], duration) if "window" in st
              else (0.0, duration))
    settle_tol = number(ctx, "study.settle_tol", st.get("settle_tol", 0.1), positive=True)
    traces = st.get("traces", True)
    if not isinstance(traces, bool):
        ctx.fail("study.traces", "true or false", traces)

    ctrls = data["controllers"]
    if not isinstance(ctrls, list) or not ctrls:
        ctx.fail("controllers", "a non-empty array of tables [[controllers]]", ctrls)
    groups = [controller_group(ctx, f"controllers[{i}]", c) for i, c in enumerate(ctrls)]
    for i, g in enumerate(groups):
        _check_periods(ctx, f"controllers[{i}]", g, dt)

    scs = data["scenarios"]
    if not isinstance(scs, list) or not scs:
        ctx.fail("scenarios", "a non-empty array of tables [[scenarios]]", scs)
    scenarios = [_scenario(ctx, f"scenarios[{i}]", s, groups, dt, duration)
                 for i, s in enumerate(scs)]
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        ctx.fail("scenarios", "unique scenario names", names)
    _check_flown(ctx, groups, scenarios)

    tables = _tables(ctx, data["tables"], names)

    study = Study(path, name, description, duration, dt, tuple(seeds), time_limit, window,
                  settle_tol, groups, scenarios, tables, hashlib.sha256(text.encode()).hexdigest(),
                  text, traces, memory_limit)
    if not study.runs():
        ctx.fail("controllers", "a grid with at least one run")
    return study


def _tables(ctx: Ctx, tbs: Any, names: list[str]) -> list[TableSpec]:
    """The ``[[tables]]`` entries: known metric names, scenarios among the study's."""
    if not isinstance(tbs, list) or not tbs:
        ctx.fail("tables", "a non-empty array of tables [[tables]]", tbs)
    from mpcbench.simulation.metrics import metric_table

    known_metrics = metric_table()
    tables = []
    for i, t in enumerate(tbs):
        key = f"tables[{i}]"
        check_keys(ctx, t, key, TABLE_KEYS)
        tname = safe_name(ctx, f"{key}.name", t["name"])
        metrics = str_list(ctx, f"{key}.metrics", t["metrics"])
        distinct(ctx, f"{key}.metrics", metrics, "metric names")
        for i, m in enumerate(metrics):
            if m not in known_metrics:
                hint = did_you_mean(m, known_metrics) or (
                    f"; e.g. {', '.join(list(known_metrics)[:6])}")
                ctx.fail(f"{key}.metrics[{i}]", f"a metric name (docs/metrics.md{hint})", m)
        tsc = t.get("scenarios")
        if tsc is not None:
            tsc = str_list(ctx, f"{key}.scenarios", tsc)
            for s in tsc:
                if s not in names:
                    ctx.fail(f"{key}.scenarios", f"scenario names among {', '.join(names)}", s)
            distinct(ctx, f"{key}.scenarios", tsc, "scenario names")
        title = t.get("title", tname)
        if not isinstance(title, str):
            ctx.fail(f"{key}.title", "a string", title)
        baseline = t.get("baseline")
        if baseline is not None and baseline not in names:
            ctx.fail(f"{key}.baseline", f"a scenario name among {', '.join(names)}", baseline)
        tables.append(TableSpec(tname, title, metrics, tsc, baseline))
    return tables


def _scenario(ctx: Ctx, key: str, s: Any, groups: list[ControllerGroup], dt: float,
              study_duration: float) -> Scenario:
    """One ``[[scenarios]]`` entry, validated: a scenario of the quadrotor or of another system."""
    check_keys(ctx, s, key, SCENARIO_KEYS)
    sname = safe_name(ctx, f"{key}.name", s["name"])
    sc_duration = None
    if "duration" in s:
        sc_duration = number(ctx, f"{key}.duration", s["duration"], positive=True)
    system = named_table(ctx, f"{key}.system", s.get("system", QUADROTOR))
    if system["name"] != QUADROTOR:
        return _system_scenario(ctx, key, s, sname, system, sc_duration)
    if "reference" not in s:
        raise StudyError(f"{ctx.path}: {key}.reference: missing required key (a quadrotor "
                         f"scenario names its reference)")
    duration = sc_duration or study_duration
    ref = named_table(ctx, f"{key}.reference", s["reference"])
    dist = named_table(ctx, f"{key}.disturbance", s.get("disturbance", "none"))
    plant = s.get("plant", {})
    if not isinstance(plant, dict):
        ctx.fail(f"{key}.plant", "a table of quadrotor parameters", plant)
    belief = s.get("belief", {})
    check_keys(ctx, belief, f"{key}.belief", BELIEF_KEYS)
    belief = {k: number(ctx, f"{key}.belief.{k}", v, positive=True) for k, v in belief.items()}
    sw = s.get("switching", "sat")
    if sw not in ("sat", "sign"):
        ctx.fail(f"{key}.switching", "'sat' or 'sign'", sw)
    win = time_window(ctx, f"{key}.window", s["window"], duration) if "window" in s else None
    gains = s.get("gains", {})
    if not isinstance(gains, dict):
        ctx.fail(f"{key}.gains", "a table of SMC gain overrides", gains)
    if "switching" in gains:
        ctx.fail(f"{key}.gains.switching",
                 f"the switching function in {key}.switching, not in gains")
    _validate_gains(ctx, f"{key}.gains", gains)
    coords = _coordinates(ctx, key, s, groups)
    sc = Scenario(sname, ref, dist, dict(plant), belief, sw, win, dict(gains), coords,
                  sensor_table(ctx, key, s), duration=sc_duration)
    _validate_scenario_objects(ctx, key, sc)
    if "dt" in sc.plant:
        for i_g, grp in enumerate(groups):
            _check_periods(ctx, f"controllers[{i_g}]", grp, sc.plant_dt(dt), f"{key}.plant.dt")
    return sc


def _coordinates(ctx: Ctx, key: str, s: dict, groups: list[ControllerGroup]) -> str:
    from mpcbench.control.registry import controller_type
    from mpcbench.core.transform import COORDINATES

    coords = s.get("coordinates", "as-posed")
    if coords not in COORDINATES:
        ctx.fail(f"{key}.coordinates", f"one of {', '.join(map(repr, COORDINATES))}", coords)
    if coords != "as-posed":
        for i_g, grp in enumerate(groups):
            if Kind.EXACT_QP not in controller_type(grp.type).backend_kinds:
                ctx.fail(f"{key}.coordinates", f"'as-posed' in a study with a "
                         f"'{grp.type}' controller (controllers[{i_g}]), which solves no QP",
                         coords)
    return str(coords)


def _system_scenario(ctx: Ctx, key: str, s: dict, sname: str, system: dict,
                     duration: float | None) -> Scenario:
    """A scenario of a registered system: its parameters checked by building it (the System
    contract's checks included), the quadrotor's keys refused."""
    from mpcbench.systems.registry import get_system

    name = system.pop("name")
    for k in (*QUADROTOR_KEYS, "window"):
        if k in s:
            ctx.fail(f"{key}.{k}", f"no '{k}' in a scenario of the system '{name}' (a "
                                   f"quadrotor key; the system's metrics cover the whole flight "
                                   f"and its parameters go in {key}.system)")
    try:
        sys_ = get_system(name, **system)
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}.system: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a system plugin's constructor that raises
        raise StudyError(f"{ctx.path}: {key}.system: system '{name}' could not be built: "
                         f"{type(exc).__name__}: {exc}") from None
    length = duration or float(sys_.duration)
    return Scenario(sname, {}, {}, {}, {}, "sat", (0.0, length), system=name,
                    system_params=dict(system), duration=length)


def _check_flown(ctx: Ctx, groups: list[ControllerGroup], scenarios: list[Scenario]) -> None:
    """Every controller entry flies some scenario's system, and every scenario is flown."""
    from mpcbench.control.registry import controller_type

    systems = sorted({sc.system for sc in scenarios})
    for i, g in enumerate(groups):
        if not any(flies(g.type, sc) for sc in scenarios):
            ct = controller_type(g.type)
            what = "the quadrotor only" if ct.system_build is None else (
                "the systems of mpcbench.systems only" if not ct.quadrotor else
                "systems that have " + ", ".join(ct.needs))
            ctx.fail(f"controllers[{i}].type", f"a controller type that flies a system of the "
                     f"study's scenarios ({', '.join(systems)}); '{g.type}' flies {what}")
        _check_system_backends(ctx, f"controllers[{i}]", g,
                               [sc for sc in scenarios if not sc.quadrotor and flies(g.type, sc)])
    for i, sc in enumerate(scenarios):
        if not any(flies(g.type, sc) for g in groups):
            types = ", ".join(sorted({g.type for g in groups}))
            ctx.fail(f"scenarios[{i}].system", f"a system one of the study's controller types "
                     f"({types}) flies, got '{sc.system}'")


def _check_system_backends(ctx: Ctx, key: str, g: ControllerGroup,
                           systems: list[Scenario]) -> None:
    """The entry's backends, with their options, fly the systems of its scenarios (the type's
    ``system_check``)."""
    from mpcbench.control.registry import controller_type

    check = controller_type(g.type).system_check
    if check is None or not systems:
        return
    for j, b in enumerate(g.backends):
        for point in g.points():
            try:
                check(b, {**g.options.get(b, {}), **point})
            except MpcbenchError as exc:
                raise StudyError(f"{ctx.path}: {key}.backends[{j}]: {exc} (scenario "
                                 f"'{systems[0].name}', system '{systems[0].system}')") from None


def _check_periods(ctx: Ctx, key: str, group: ControllerGroup, dt: float,
                   dt_key: str = "study.dt") -> None:
    """``dt`` must divide the period of every controller of the group, as the simulator requires
    (the same test and tolerance as :func:`mpcbench.simulation.simulate.simulate`)."""
    from mpcbench.control.registry import controller_type

    ctype = controller_type(group.type)
    if ctype.period is None:  # known only once the controller is built: checked per run
        return
    for preset in group.presets:
        for backend, point in ((b, p) for b in group.backends or (NO_BACKEND,)
                               for p in group.points()):
            period = ctype.period(preset, backend, {**group.options.get(backend, {}), **point})
            n_sub = round(period / dt)
            if n_sub < 1 or abs(n_sub * dt - period) > 1e-9 * max(1.0, period):
                where = ", ".join(f"{k} {v}" for k, v in (("preset", preset),
                                                         ("backend", backend)) if v != "-")
                raise StudyError(f"{ctx.path}: {dt_key}: expected a step that divides the period "
                                 f"of every controller, got {dt:g} s ({key}: {group.type}"
                                 f"{', ' + where if where else ''}, period {period:g} s)")


def shipped_studies() -> dict[str, Any]:
    """The study files that ship with mpcbench (the repository's ``studies/``, installed as
    ``mpcbench.studies``) by name, as ``importlib.resources`` traversables."""
    from importlib.resources import files

    return {p.name.removesuffix(".toml"): p
            for p in sorted(files("mpcbench.studies").iterdir(), key=str)
            if p.name.endswith(".toml")}


def load_study(path: str | Path) -> Study:
    """Read and validate a study file, or a shipped study given by name (``"default"``).

    An existing file wins; a bare name (no folder, no suffix) that is not a file names a
    shipped study (:func:`shipped_studies`), also where a folder of that name exists (``mpcbench
    run default`` next to the results folder ``default/``).
    """
    p = Path(path)
    if not p.is_file() and p.suffix == "" and p.name == str(path):
        shipped = shipped_studies()
        if str(path) in shipped:
            return parse_study(shipped[str(path)].read_text(), f"{path} (shipped study)")
        raise StudyError(f"{path}: no such study file, nor a shipped study (shipped: "
                         f"{', '.join(shipped)})")
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise StudyError(f"{p}: no such study file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{p}: cannot read the study file: {exc}") from None
    return parse_study(text, p)
