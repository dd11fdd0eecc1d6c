"""mpcbench's verdicts cross-checked by the field's own tool: qpbenchmark (the ``test`` extra) runs
the same QP files through qpsolvers and judges them by its own residuals; for every solver both
run (``qpsolvers:<solver>`` here, ``<solver>`` there) at ``low``, ``mid`` and ``high``, the two
verdicts must agree on at least 95 % of the problems, except where
``mpcbench.bench.crosscheck.KNOWN_DISAGREEMENTS`` says why they cannot (``docs/backends.md``
lists those problems)."""

from __future__ import annotations

import numpy as np
import pytest

import mpcbench
from mpcbench.bench.crosscheck import KNOWN_DISAGREEMENTS, agreement, qpbenchmark_verdicts
from mpcbench.bench.problems import bench_problem_set, load_problem_set
from mpcbench.core.conversions import to_qpsolvers_problem
from mpcbench.core.problems import ill_conditioned_qp

pytest.importorskip("qpbenchmark")

FAMILY = [n for n in mpcbench.available_solvers() if n.startswith("qpsolvers:")]


def _closed_loop(directory):
    """A closed-loop set as ``bench-qp --export`` writes it (the seed's QPs along the tuned
    cascade's flight from rest: constraints active in most)."""
    from mpcbench.bench.qp import export_qpsolvers, record_qps

    export_qpsolvers(record_qps(40, "seed"), directory)


def _ill_conditioned(directory):
    rng = np.random.default_rng(17)
    directory.mkdir(parents=True, exist_ok=True)
    for k in range(30):
        qp = ill_conditioned_qp(rng, condition=10.0 ** rng.uniform(4, 9))
        to_qpsolvers_problem(qp).save(str(directory / f"ill_{k:03d}.npz"))


@pytest.mark.parametrize("make", [_closed_loop, _ill_conditioned],
                         ids=["closed-loop", "ill-conditioned"])
def test_verdicts_agree_with_qpbenchmark(make, tmp_path):
    directory = tmp_path / "qps"
    make(directory)
    problems = load_problem_set(directory)
    _, per = bench_problem_set(problems, FAMILY, settings=("low", "mid", "high"))
    qpb = qpbenchmark_verdicts(directory, [n.split(":", 1)[1] for n in FAMILY])
    table = agreement(per, qpb)
    assert len(table) == 3 * len(FAMILY)  # every solver at every setting, both ran
    bad = table[(table["agreement"] < 0.95) & (table["known"] == "")]
    assert bad.empty, "verdicts differ:\n" + bad.to_string()
    # the sets are hard enough to tell: not every verdict is a success
    assert table["qpbenchmark_success"].min() < 1.0 or make is _closed_loop
    for (solver, setting), why in KNOWN_DISAGREEMENTS.items():
        assert why and setting in ("low", "mid", "high"), solver
