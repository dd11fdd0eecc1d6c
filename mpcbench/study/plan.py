"""What a study would run, without running it (``mpcbench run --dry-run``, ``mpcbench
studies``): the run grid by controller, backend and scenario, and an estimate of the wall time.

The estimate is a planning figure, not a measurement: each run's simulated duration over a
typical real-time factor of its kind of controller and backend (:data:`TYPICAL_RTF`, the
median real-time factor of the shipped studies' runs at their committed results on the 2-core
machine they were made on), plus :data:`RUN_OVERHEAD` per run, shared by the workers. Horizons,
budgets and diverging runs move a run's time by orders of magnitude, so where the study sets a
``time_limit`` the bound it implies (every run at its hard limit) is given beside it.
"""

from __future__ import annotations

from collections import Counter

from mpcbench.study.schema import RunSpec, Study

__all__ = ["RUN_OVERHEAD", "TYPICAL_RTF", "duration_text", "estimate_seconds", "plan_text"]

#: typical real-time factors (simulated s per wall s) by controller type, and for the cascade by
#: its backend's kind: medians over the committed results/*/runs.csv
TYPICAL_RTF = {"smc": 90.0, "se3": 30.0, "nmpc": 15.0, "mpc-smc": 15.0,
               "mpc-smc/metaheuristic": 7.0}
#: seconds per run besides its flight (a worker's warm-up, storing the run)
RUN_OVERHEAD = 0.3


def _rtf(spec: RunSpec) -> float:
    if spec.controller == "mpc-smc":
        from mpcbench.backends.base import Kind
        from mpcbench.backends.registry import solver_class

        try:
            if solver_class(spec.backend).kind is Kind.METAHEURISTIC:
                return TYPICAL_RTF["mpc-smc/metaheuristic"]
        except Exception:  # noqa: BLE001 - an unknown backend is refused before this
            pass
    return TYPICAL_RTF.get(spec.controller, 10.0)


def estimate_seconds(specs: list[RunSpec], workers: int) -> float:
    """The estimated wall time of ``specs`` over ``workers`` processes (see the module doc)."""
    total = sum(s.duration / _rtf(s) + RUN_OVERHEAD for s in specs)
    return total / max(1, min(workers, len(specs) or 1))


def duration_text(seconds: float) -> str:
    if seconds < 1:
        return "under a second"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_text(study: Study, workers: int, stored: set[str] | None = None) -> str:
    """The dry run's report: the grid's counts, the estimate and, with ``stored`` (the run ids
    already in the results folder), how many a ``--resume`` would run."""
    specs = study.runs()
    scenarios = [s.name for s in study.scenarios]
    counts = Counter((s.controller, s.preset, s.label or s.backend, s.scenario.name)
                     for s in specs)
    groups = list(dict.fromkeys(k[:3] for k in counts))
    lengths = sorted({s.duration for s in specs})
    length = f"{lengths[0]:g} s" if len(lengths) == 1 else \
        f"{lengths[0]:g} to {lengths[-1]:g} s"
    lines = [f"{study.name}: {len(specs)} runs of {length} "
             f"({len(groups)} controller/preset/backend groups x {len(scenarios)} scenarios)", "",
             "| controller | preset | backend | " + " | ".join(scenarios) + " | runs |",
             "|---|---|---|" + "---|" * (len(scenarios) + 1)]
    for g in groups:
        per = [counts.get((*g, sc), 0) for sc in scenarios]
        lines.append(f"| {' | '.join(g)} | " + " | ".join(map(str, per)) + f" | {sum(per)} |")
    todo = specs if stored is None else [s for s in specs if s.run_id not in stored]
    lines += ["", f"estimated wall time on {workers} workers: about "
                  f"{duration_text(estimate_seconds(todo, workers))} (typical real-time factors of "
                  f"the shipped studies' runs; horizons and budgets change it a lot)"]
    if study.time_limit is not None and todo:
        from mpcbench.study.executors import hard_limit

        bound = sum(hard_limit(s) or 0.0 for s in todo) / max(1, min(workers, len(todo)))
        lines.append(f"at most {duration_text(bound)}: every run at its hard limit "
                     f"(time_limit {study.time_limit:g} s plus the grace)")
    if stored is not None:
        lines.append(f"{len(specs) - len(todo)} of them are stored; --resume would run "
                     f"{len(todo)}")
    lines.append("nothing was run or written (--dry-run)")
    return "\n".join(lines)
