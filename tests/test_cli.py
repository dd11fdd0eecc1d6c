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
    (["simulate", "--controller", "mpc-smc"], "--backend: missing required key"),
    (["simulate", "--controller", "mpc-smc", "--backend", "daqpx"], "did you mean 'daqp'?"),
    (["simulate", "--controller", "mpc-smc", "--backend", "nmpc-rti"], "--backend: expected a "
                                                                         "backend of kind"),
    (["simulate", "--controller", "se3", "--preset", "tuned"], "--preset: expected no presets"),
    (["simulate", "--controller", "mpc-smc", "--backend", "daqp", "--gains", "seed"],
     "--gains: only for --controller smc"),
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


@pytest.mark.parametrize("args", [
    ["--controller", "mpc-smc", "--preset", "tuned-attitude", "--backend", "daqp"],
    ["--controller", "nmpc", "--backend", "nmpc-rti"],
    ["--controller", "se3"],
    ["--gains", "seed"],
], ids=["mpc-smc", "nmpc", "se3", "smc-seed-gains"])
def test_simulate_flies_every_controller_type(args):
    import contextlib
    import io

    from mpcbench.cli import main

    with contextlib.redirect_stdout(io.StringIO()) as buf:
        assert main(["simulate", *args, "--reference", "hover", "--duration", "0.5"]) == 0
    lines = buf.getvalue().splitlines()
    status = next(line for line in lines if line.startswith("status"))
    assert status.split()[-1] == "completed", buf.getvalue()


def test_solvers_lists_backends():
    r = _run("solvers")
    assert r.returncode == 0, r.stderr
    assert "backend" in r.stdout and "kind" in r.stdout
