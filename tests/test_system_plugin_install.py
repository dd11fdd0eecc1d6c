"""The system plugin example (docs/system_example, written from docs/systems.md alone) installed
as a package with pip: listed by ``mpcbench systems`` and flown in a study, in spawned workers,
beside a shipped system."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pandas as pd
import pytest
from conftest import cli_in_site, install_into_site

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "docs" / "system_example"


@pytest.fixture(scope="module")
def system_site(tmp_path_factory) -> Path:
    """The example package installed into a folder a subprocess puts on its path."""
    return install_into_site(tmp_path_factory, EXAMPLE, "mpcbench-thermal")


def test_the_installed_system_is_listed(system_site, tmp_path):
    r = cli_in_site(system_site, "systems", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if x.startswith("thermal "))
    assert "linear-mpc" in line and "capacity=3000000.0" in line


def test_the_installed_system_flies_in_a_study_beside_a_shipped_one(system_site, tmp_path):
    study = tmp_path / "thermal.toml"
    study.write_text(textwrap.dedent("""
        [study]
        name = "thermal"
        duration = 10.0

        [[controllers]]
        type = "linear-mpc"
        backends = ["daqp", "pso"]

        [[controllers]]
        type = "linear-mpc"
        backends = ["clarabel"]
        settings = { formulation = "sparse" }

        [[scenarios]]
        name = "house"
        system = { name = "thermal", sun = 0.2 }
        duration = 86400.0

        [[scenarios]]
        name = "aircraft"
        system = "afti16"

        [[tables]]
        name = "t"
        metrics = ["tracking_rmse", "energy_kwh", "comfort_violation_max", "solver_failures"]
    """))
    out = tmp_path / "out"
    r = cli_in_site(system_site, "run", str(study), "--workers", "2", "--quiet", "--no-figures",
                  "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = pd.read_csv(out / "runs.csv").set_index(["backend", "scenario"])
    assert len(runs) == 6 and set(runs["status"]) == {"completed"}
    house = runs.xs("house", level="scenario")
    assert house.loc["daqp", "solver_failures"] == 0 and house.loc["daqp", "energy_kwh"] > 0
    assert house.loc["daqp", "comfort_violation_max"] <= 1e-6
    # the exact backends fly the same flight in both formulations
    assert house.loc["daqp", "tracking_rmse"] == pytest.approx(house.loc["clarabel",
                                                                          "tracking_rmse"],
                                                               rel=1e-4)
    assert "| linear-mpc | - | pso | house |" in (out / "summary.md").read_text()
