"""The plugin example installed as a package (pip, entry point, spawned study workers): it is
listed with its own package and version and flies in a study beside daqp."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pandas as pd
import pytest
from conftest import cli_in_site, install_into_site

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "docs" / "plugin_example"


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    """The example package installed into a folder a subprocess puts on its path."""
    return install_into_site(tmp_path_factory, EXAMPLE, "mpcbench-slsqp")


def test_the_installed_plugin_is_listed_with_its_own_package(plugin_site, tmp_path):
    r = cli_in_site(plugin_site, "solvers", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if x.startswith("slsqp "))
    assert "mpcbench-slsqp 0.1.0" in line and "exact QP" in line
    import scipy

    assert scipy.__version__ in line  # the library's version beside the package's


def test_the_installed_plugin_flies_in_a_study_beside_daqp(plugin_site, tmp_path):
    study = tmp_path / "plugin.toml"
    study.write_text(textwrap.dedent("""
        [study]
        name = "plugin"
        duration = 2.0

        [[controllers]]
        type = "mpc-smc"
        presets = ["tuned-attitude"]
        backends = ["slsqp", "daqp"]

        [[scenarios]]
        name = "helix"
        reference = "helix"

        [[tables]]
        name = "t"
        metrics = ["rmse_x", "solver_failures", "solve_time_median"]
    """))
    out = tmp_path / "out"
    r = cli_in_site(plugin_site, "run", str(study), "--workers", "2", "--quiet", "--out", str(out),
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = pd.read_csv(out / "runs.csv").set_index("backend")
    assert set(runs.index) == {"slsqp", "daqp"} and set(runs["status"]) == {"completed"}
    assert runs.loc["slsqp", "solver_failures"] == 0
    # the same QPs solved to the same optimum: the same flight, to the solvers' tolerances
    ref = runs.loc["daqp", "rmse_x"]
    assert abs(runs.loc["slsqp", "rmse_x"] - ref) <= 1e-3 * ref
