"""Studies: a study file -> a grid of runs -> stored results -> tables and figures.

``schema`` (the study's data) <- ``parse`` (a TOML file, validated) -> ``runner`` (every
run in a process pool or on Dask, each stored as it ends by ``storage``, with
``provenance``) -> ``report`` (summary tables, ``figures``); ``single`` is the one-run job
behind ``mpcbench simulate``.

The names below are imported on first use (as in ``mpcbench`` itself): a command that stops at
a study file's first error does not load pandas or the runner.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_LAZY = {"load_study": "parse", "parse_study": "parse", "summarise": "report",
         "write_report": "report", "execute_run": "runner", "run_study": "runner",
         "RunSpec": "schema", "Study": "schema", "read_runs": "storage"}

__all__ = ["RunSpec", "Study", "execute_run", "load_study", "parse_study", "read_runs", "run_study",
           "summarise", "write_report"]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mpcbench.study' has no attribute '{name}'")
    value = getattr(importlib.import_module(f"mpcbench.study.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # pragma: no cover
    from mpcbench.study.parse import load_study as load_study
    from mpcbench.study.parse import parse_study as parse_study
    from mpcbench.study.report import summarise as summarise
    from mpcbench.study.report import write_report as write_report
    from mpcbench.study.runner import execute_run as execute_run
    from mpcbench.study.runner import run_study as run_study
    from mpcbench.study.schema import RunSpec as RunSpec
    from mpcbench.study.schema import Study as Study
    from mpcbench.study.storage import read_runs as read_runs
