"""The README's plugin example works as a backend (registered in-process here; the example
package declares the same class as an entry point)."""

import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import mpcbench
from mpcbench import OptionError, Status
from mpcbench.backends.registry import register, unregister

EXAMPLE = Path(__file__).resolve().parent.parent / "docs" / "plugin_example"


@pytest.fixture()
def slsqp():
    sys.path.insert(0, str(EXAMPLE))
    try:
        from mpcbench_slsqp import SLSQPBackend
        register("slsqp", SLSQPBackend)
        yield SLSQPBackend
    finally:
        unregister("slsqp")
        sys.path.remove(str(EXAMPLE))


def test_entry_point_declared_in_the_example():
    meta = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())
    assert meta["project"]["entry-points"]["mpcbench.solvers"]["slsqp"] \
        == "mpcbench_slsqp:SLSQPBackend"


def test_example_backend_solves_and_is_listed(slsqp):
    assert "slsqp" in mpcbench.available_solvers()
    b = mpcbench.get_solver("slsqp", maxiter=200)
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    qp = mpcbench.QP(H, [-1.0, -1.0], np.eye(2), [-np.inf, -np.inf], [0.2, np.inf])
    r = b.solve(qp)
    assert r.status is Status.OPTIMAL
    # KKT by hand: x1 = 0.2 active, x2 minimises 0.5 x2^2 + (0.5*0.2 - 1) x2
    np.testing.assert_allclose(r.x, [0.2, 0.9], atol=1e-6)
    assert r.violation <= 1e-8
    with pytest.raises(OptionError, match="maxiterations"):
        mpcbench.get_solver("slsqp", maxiterations=3)
