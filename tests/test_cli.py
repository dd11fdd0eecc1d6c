"""The command line: help everywhere, one-line errors with exit code 2."""

import subprocess
import sys

import pytest

from mpcbench.cli import build_parser, main

SUBCOMMANDS = list(build_parser()._subparsers._group_actions[0].choices)


def _run(*args):
    return subprocess.run([sys.executable, "-m", "mpcbench.cli", *args], capture_output=True,
                          text=True)


@pytest.mark.parametrize("sub", SUBCOMMANDS)
def test_every_subcommand_has_help(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        main([sub, "--help"])
    assert exc.value.code == 0
    assert "usage: mpcbench " + sub in capsys.readouterr().out


def test_top_level_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for sub in SUBCOMMANDS:
        assert sub in out


@pytest.mark.bad_input
@pytest.mark.parametrize("args, needle", [
    (["simulate", "--duration", "-3"], "--duration"),
    (["simulate", "--reference", "spiral"], "--reference"),
    (["bench", "sim", "--repeat", "0"], "--repeat"),
    (["nonsense"], "invalid choice"),
])
def test_bad_arguments_exit_2_with_one_line(args, needle):
    r = _run(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert needle in r.stderr.strip().splitlines()[-1]


def test_simulate_prints_metrics(tmp_path):
    r = _run("simulate", "--reference", "hover", "--duration", "1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "rmse_x" in r.stdout
    assert (tmp_path / "metrics.csv").exists() and (tmp_path / "trajectory.png").exists()


def test_solvers_lists_backends():
    r = _run("solvers")
    assert r.returncode == 0, r.stderr
    assert "backend" in r.stdout and "kind" in r.stdout
