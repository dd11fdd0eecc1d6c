"""The field's own tool on the same QPs: qpbenchmark's verdicts beside mpcbench's.

`qpbenchmark <https://github.com/qpsolvers/qpbenchmark>`__ (the ``test`` extra) runs every
solver qpsolvers has through ``qpsolvers.solve_problem`` at its accuracy settings and judges a
solution by qpsolvers' primal residual, dual residual and duality gap against the setting's
absolute tolerance (``low_accuracy`` 1e-3, ``mid_accuracy`` 1e-6, ``high_accuracy`` 1e-9).
:func:`qpbenchmark_verdicts` runs it, through a :class:`qpbenchmark.TestSet` that reads a
directory of qpsolvers ``Problem`` files, on the same files ``bench-qp --problems`` read;
:func:`agreement` compares the two verdicts problem by problem for every solver both ran
(mpcbench's ``qpsolvers:<solver>``: the same library through the same interface, each framework
asking it for the setting with its own mapping). qpbenchmark's ``default`` setting (every
solver's own defaults, judged at a tolerance of 1) is another setting than mpcbench's
``default`` and is not compared.

Where the two cannot agree, :data:`KNOWN_DISAGREEMENTS` says why (``docs/backends.md`` lists
the problems).
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["KNOWN_DISAGREEMENTS", "QPBENCHMARK_SETTINGS", "agreement", "qpbenchmark_verdicts"]

#: mpcbench's accuracy settings and qpbenchmark's names for them
QPBENCHMARK_SETTINGS = {"low": "low_accuracy", "mid": "mid_accuracy", "high": "high_accuracy"}
#: (solver, setting) where the verdicts differ by design, and why
_CVXOPT = ("mpcbench sets CVXOPT's gap tolerances too (abstol = the setting's tolerance, reltol = "
           "0); qpbenchmark leaves them at 1e-7 and 1e-6, so its CVXOPT stops at a relative gap of "
           "1e-6 and fails the absolute gap where the cost is large")
KNOWN_DISAGREEMENTS: dict[tuple[str, str], str] = {("cvxopt", "mid"): _CVXOPT,
                                                   ("cvxopt", "high"): _CVXOPT}


def _test_set(directory: Path, time_limit: float):
    import qpbenchmark

    files = sorted(directory.glob("*.npz"))

    class DirectoryTestSet(qpbenchmark.TestSet):
        """Every qpsolvers Problem file of one directory."""

        @property
        def description(self) -> str:
            return f"the qpsolvers Problem files of {directory}"

        @property
        def title(self) -> str:
            return f"QPs of {directory.name}"

        @property
        def sparse_only(self) -> bool:
            return False

        def define_tolerances(self, runtime: float = time_limit) -> None:
            super().define_tolerances(runtime=runtime)

        def __iter__(self):
            for path in files:
                yield qpbenchmark.Problem.load(str(path))

    return DirectoryTestSet()


def qpbenchmark_verdicts(directory: str | Path, solvers: Sequence[str],
                         settings: Sequence[str] = tuple(QPBENCHMARK_SETTINGS),
                         time_limit: float = 10.0) -> pd.DataFrame:
    """qpbenchmark's results on the files of ``directory`` for ``solvers`` (qpsolvers names) at
    ``settings`` (mpcbench's names): one row per problem, solver and setting with its runtime,
    residuals and verdict (``success``: found, and every residual below the setting's
    tolerance, qpbenchmark's test)."""
    import qpbenchmark

    test_set = _test_set(Path(directory), time_limit)
    test_set.solvers = set(solvers) & set(test_set.solvers)
    # qpbenchmark saves its results as it goes: to a file of its own, deleted afterwards
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stderr(io.StringIO()):
        results = qpbenchmark.Results(Path(tmp) / "results.csv", test_set)
        for setting in settings:  # (the redirection: its progress bar)
            qpbenchmark.run(test_set, results, only_settings=QPBENCHMARK_SETTINGS[setting])
        df = results.df.copy()
    back = {v: k for k, v in QPBENCHMARK_SETTINGS.items()}
    df["setting"] = df["settings"].map(back)
    tol = {s: test_set.tolerances[QPBENCHMARK_SETTINGS[s]] for s in settings}
    df["success"] = [bool(f) and p < tol[s].primal and d < tol[s].dual and g < tol[s].gap
                     for f, p, d, g, s in zip(df["found"], df["primal_residual"],
                                              df["dual_residual"], df["duality_gap"],
                                              df["setting"], strict=True)]
    return df.drop(columns=["settings"]).reset_index(drop=True)


def agreement(per: pd.DataFrame, qpb: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, setting) both ran: how often mpcbench's verdict on ``qpsolvers:<solver>``
    (``per``, from :func:`mpcbench.bench.problems.bench_problem_set`) equals qpbenchmark's
    (``qpb``, from :func:`qpbenchmark_verdicts`), and on which problems they differ."""
    mine = per[per["backend"].str.startswith("qpsolvers:")].copy()
    mine["solver"] = mine["backend"].str.removeprefix("qpsolvers:")
    merged = mine.merge(qpb, on=["problem", "solver", "setting"], suffixes=("", "_qpb"))
    rows = []
    for (solver, setting), g in merged.groupby(["solver", "setting"], sort=True):
        same = g["success"].to_numpy(bool) == g["success_qpb"].to_numpy(bool)
        rows.append({"solver": solver, "setting": setting, "problems": len(g),
                     "mpcbench_success": float(g["success"].mean()),
                     "qpbenchmark_success": float(g["success_qpb"].mean()),
                     "agreement": float(np.mean(same)),
                     "known": KNOWN_DISAGREEMENTS.get((solver, setting), ""),
                     "disagreeing": " ".join(sorted(g.loc[~same, "problem"]))})
    return pd.DataFrame(rows)
