"""Studies: a study file -> a grid of runs -> stored results -> tables and figures.

``schema`` (the study's data) <- ``parse`` (a TOML file, validated) -> ``runner`` (every
run in a process pool or on Dask, each stored as it ends by ``storage``, with
``provenance``) -> ``report`` (summary tables, ``figures``); ``single`` is the one-run job
behind ``mpcbench simulate``.
"""

from mpcbench.study.parse import load_study, parse_study
from mpcbench.study.report import summarise, write_report
from mpcbench.study.runner import execute_run, run_study
from mpcbench.study.schema import RunSpec, Study
from mpcbench.study.storage import read_runs

__all__ = ["RunSpec", "Study", "execute_run", "load_study", "parse_study", "read_runs", "run_study",
           "summarise", "write_report"]
