"""A study's run on a system of :mod:`mpcbench.systems`: the system built from the scenario, the
controller from its type (``ControllerType.system_build``), the flight and its metrics."""

from __future__ import annotations

from mpcbench.errors import MpcbenchError
from mpcbench.study.schema import RunSpec

__all__ = ["fly_system", "system_run"]


def system_run(spec: RunSpec, duration: float | None = None):
    """A run on a system of :mod:`mpcbench.systems`: ``(system, controller)``."""
    from mpcbench.control.registry import SystemRequest, controller_type
    from mpcbench.systems.registry import get_system

    system = get_system(spec.scenario.system, **spec.scenario.system_params)
    options = dict(spec.options)
    if spec.stochastic and "seed" not in options:
        options["seed"] = spec.seed
    ctype = controller_type(spec.controller)
    if ctype.system_build is None:
        raise MpcbenchError(f"controller type '{spec.controller}' does not fly the system "
                            f"'{system.name}'")
    return system, ctype.system_build(SystemRequest(system, spec.backend, options))


def fly_system(spec: RunSpec, duration: float | None = None):
    """Fly a run on a system; ``(log, metrics)``."""
    from mpcbench.simulation.system_loop import fly, system_metrics

    system, controller = system_run(spec)
    log = fly(system, controller, duration=spec.duration if duration is None else duration,
              seed=spec.seed, time_limit=None if duration is not None else spec.time_limit)
    return log, system_metrics(system, log)
