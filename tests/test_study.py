"""Study files, the runner (local and Dask), resume after a kill, and the report."""

import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest
from conftest import cli

from mpcbench import StudyError
from mpcbench.simulation.metrics import timing_metrics
from mpcbench.study.parse import load_study
from mpcbench.study.report import write_report
from mpcbench.study.runner import run_study
from mpcbench.study.storage import read_runs

TIMING_COLUMNS = timing_metrics()

TINY = """
[study]
name = "tiny"
duration = 1.5
window = [0.5, 1.5]

[[controllers]]
type = "smc"
presets = ["tuned", "seed"]

[[scenarios]]
name = "hover"
reference = { name = "hover", position = [0.0, 0.0, 0.5] }

[[scenarios]]
name = "helix"
reference = "helix"
disturbance = "seed"
plant = { kappa = 0.05 }

[[scenarios]]
name = "helix-heavy"
reference = "helix"
belief = { mass = 1.2, inertia = 1.2 }
switching = "sign"

[[tables]]
name = "accuracy"
metrics = ["rmse_x", "rmse_y", "rmse_z", "max_position_error", "settling_time", "chattering"]
"""


def _write(tmp_path, text, name="study.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def _stable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns]
                   ).sort_values("run_id").reset_index(drop=True)


def test_tiny_study_whole_path(tmp_path):
    study = load_study(_write(tmp_path, TINY))
    assert len(study.runs()) == 6
    out = tmp_path / "out"
    runs = run_study(study, out, progress=False)
    assert len(runs) == 6 and set(runs["status"]) <= {"completed", "diverged"}
    summary = write_report(out, study)
    assert (out / "runs.csv").exists() and (out / "summary.csv").exists()
    md = (out / "summary.md").read_text()
    assert "## accuracy" in md and "| smc | tuned | - | hover |" in md
    assert len(summary) == 6
    for f in ("trajectory_helix.png", "position_error_hover.png"):
        assert (out / "figures" / f).stat().st_size > 1000
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["study_sha256"] == study.sha256 and "numpy" in prov["libraries"] and prov["cpu"]
    csv = pd.read_csv(out / "runs.csv")
    assert list(csv["run_id"]) == sorted(csv["run_id"])


def test_report_keeps_the_figures_of_traces_that_are_not_there(tmp_path):
    """A clone of the repository has records and figures but no traces (results/.gitignore):
    rebuilding the report there keeps the figures the study drew. A study that stores no
    traces (traces = false) leaves no figure from before."""
    study = load_study(_write(tmp_path, TINY))
    out = tmp_path / "out"
    run_study(study, out, progress=False)
    write_report(out, study)
    fig = out / "figures" / "trajectory_helix.png"
    drawn = fig.read_bytes()
    for p in (out / "runs").glob("*.npz"):
        p.unlink()
    write_report(out, study)
    assert fig.read_bytes() == drawn
    no_traces = load_study(_write(tmp_path, TINY.replace('name = "tiny"',
                                                         'name = "tiny"\ntraces = false')))
    assert not no_traces.traces
    write_report(out, no_traces)
    assert not fig.exists()


def test_report_rebuilds_without_rerunning(tmp_path):
    study = load_study(_write(tmp_path, TINY))
    out = tmp_path / "out"
    run_study(study, out, progress=False)
    assert not (out / "summary.md").exists()
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    r = subprocess.run([sys.executable, "-m", "mpcbench.cli", "report", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (out / "summary.md").exists()
    assert mtimes == {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}


@pytest.mark.fault
def test_resume_after_kill_9_gives_the_same_table(tmp_path):
    path = _write(tmp_path, TINY)
    full = tmp_path / "full"
    ref = run_study(load_study(path), full, progress=False)
    part = tmp_path / "part"
    script = textwrap.dedent(f"""
        import os, signal
        from mpcbench.study.parse import load_study
        from mpcbench.study.runner import run_study
        n = []
        def cb(result):
            n.append(1)
            if len(n) == 2:
                os.kill(os.getpid(), signal.SIGKILL)
        run_study(load_study({str(path)!r}), {str(part)!r}, progress=False, on_result=cb)
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert r.returncode == -signal.SIGKILL
    assert len(read_runs(part)) == 2
    resumed = run_study(load_study(path), part, progress=False, resume=True)
    assert len(resumed) == len(ref) and resumed["run_id"].is_unique
    pd.testing.assert_frame_equal(_stable(resumed), _stable(ref))


@pytest.mark.fault
def test_interrupt_keeps_finished_runs(tmp_path):
    study = load_study(_write(tmp_path, TINY))
    out = tmp_path / "out"

    def cb(result):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(study, out, progress=False, on_result=cb)
    assert len(read_runs(out)) == 1
    assert len(pd.read_csv(out / "runs.csv")) == 1


def test_parallel_pool_matches_serial(tmp_path):
    study = load_study(_write(tmp_path, TINY))
    a = run_study(study, tmp_path / "a", progress=False, executor="inline")
    b = run_study(study, tmp_path / "b", progress=False, workers=2)
    pd.testing.assert_frame_equal(_stable(a), _stable(b))


def test_dask_executor_matches_local(tmp_path):
    pytest.importorskip("distributed")
    study = load_study(_write(tmp_path, TINY))
    a = run_study(study, tmp_path / "local", progress=False)
    b = run_study(study, tmp_path / "dask", progress=False, executor="dask", workers=2)
    pd.testing.assert_frame_equal(_stable(a), _stable(b))


BAD = {
    "syntax": ("[study\nname = 1", "TOML syntax error"),
    "unknown top key": (TINY + "\n[extra]\na = 1\n", "extra: expected one of the keys"),
    "unknown study key": (TINY.replace('name = "tiny"', 'name = "tiny"\ndurration = 3'),
                          "study.durration"),
    "wrong type": (TINY.replace("duration = 1.5", 'duration = "long"'),
                   "study.duration: expected a finite number"),
    "negative duration": (TINY.replace("duration = 1.5", "duration = -1.0"),
                          "study.duration: expected a positive"),
    "missing name": (TINY.replace('name = "tiny"\n', ""), "study.name: missing required key"),
    "unknown controller": (TINY.replace('type = "smc"', 'type = "pid"'), "controllers[0].type"),
    "unknown backend": (TINY.replace('type = "smc"\npresets = ["tuned", "seed"]',
                                     'type = "mpc-smc"\nbackends = ["gurobi"]'),
                        "controllers[0].backends[0]: unknown backend 'gurobi'"),
    "empty grid": (TINY.replace('presets = ["tuned", "seed"]', "presets = []"),
                   "controllers[0].presets: expected a non-empty list"),
    "no controllers": ("controllers = []\n"
                       + TINY.replace('[[controllers]]\ntype = "smc"\n'
                                      'presets = ["tuned", "seed"]\n', ""),
                       "controllers: expected a non-empty array"),
    "empty backends": (TINY.replace('type = "smc"\npresets = ["tuned", "seed"]',
                                    'type = "mpc-smc"\nbackends = []'),
                       "controllers[0].backends: expected a non-empty list"),
    "bad reference": (TINY.replace('reference = "helix"\ndisturbance',
                                   'reference = "spiral"\ndisturbance'),
                      "scenarios[1].reference: unknown reference 'spiral'"),
    "bad plant": (TINY.replace("plant = { kappa = 0.05 }", "plant = { mass = -2.0 }"),
                  "scenarios[1].plant: mass must be positive"),
    "unknown plant key": (TINY.replace("plant = { kappa = 0.05 }", "plant = { wingspan = 2.0 }"),
                          "scenarios[1].plant.wingspan"),
    "bad switching": (TINY.replace('switching = "sign"', 'switching = "tanh"'),
                      "scenarios[2].switching"),
    "unknown metric": (TINY.replace('"chattering"]', '"happiness"]'), "tables[0].metrics"),
    "bad window": (TINY.replace("window = [0.5, 1.5]", "window = [1.5, 0.5]"),
                   "study.window: expected end > start"),
    "bad seeds": (TINY.replace('name = "tiny"', 'name = "tiny"\nseeds = [1, 1]'), "study.seeds"),
    "duplicate scenario": (TINY.replace('name = "helix-heavy"', 'name = "helix"'),
                           "unique scenario names"),
    "bad disturbance": (TINY.replace('disturbance = "seed"',
                                     'disturbance = { name = "terms", terms = '
                                     '[{ channel = "fq", amplitude = 1.0 }] }'),
                        "scenarios[1].disturbance"),
    "bad gains": (TINY.replace('switching = "sign"', 'switching = "sign"\ngains = { k_v = -1.0 }'),
                  "scenarios[2].gains: k_v must be non-negative"),
    "unknown gain": (TINY.replace('switching = "sign"', 'switching = "sign"\ngains = { kv = 1.0 }'),
                     "scenarios[2].gains.kv"),
    "bad baseline": (TINY.replace('"chattering"]', '"chattering"]\nbaseline = "moon"'),
                     "tables[0].baseline"),
    "missing tables": (TINY.split("[[tables]]")[0], "tables: missing required key"),
    "type not a string": (TINY.replace('type = "smc"', 'type = ["smc"]'),
                          "controllers[0].type: expected one of"),
    "scenario window past the end": (
        TINY.replace('switching = "sign"', 'switching = "sign"\nwindow = [2.0, 3.0]'),
        "scenarios[2].window: expected a window starting before the duration"),
    "window ending after the duration": (TINY.replace("window = [0.5, 1.5]", "window = [0.5, 2.0]"),
                                         "study.window: expected a window ending at or before"),
    "study name is a path": (TINY.replace('name = "tiny"', 'name = "../tiny"'),
                             "study.name: expected a name of 1 to 64 characters"),
    "scenario name with a slash": (TINY.replace('name = "helix-heavy"', 'name = "helix/heavy"'),
                                   "scenarios[2].name: expected a name of 1 to 64 characters"),
    "gain of the wrong type": (TINY.replace('switching = "sign"',
                                            'switching = "sign"\ngains = { k_v = "high" }'),
                               "scenarios[2].gains: k_v must be a number or 3 numbers"),
    "dt not dividing the period": (TINY.replace("duration = 1.5", "duration = 1.5\ndt = 0.003"),
                                   "study.dt: expected a step that divides the period of every "
                                   "controller"),
    "backend listed twice": (TINY.replace('type = "smc"\npresets = ["tuned", "seed"]',
                                          'type = "mpc-smc"\nbackends = ["daqp", "DAQP"]'),
                             "controllers[0].backends: expected distinct backend names"),
    "reference parameter of the wrong type": (
        TINY.replace('position = [0.0, 0.0, 0.5] }', 'position = [0.0, 0.0, 0.5], yaw = "north" }'),
        "scenarios[0].reference: hover yaw must be a finite number"),
}


@pytest.mark.bad_input
@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_study_files_get_one_line_errors(tmp_path, case):
    text, needle = BAD[case]
    path = _write(tmp_path, text, "bad.toml")
    with pytest.raises(StudyError) as exc:
        load_study(path)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and needle in msg and "\n" not in msg
    r = cli("run", path, "--out", tmp_path / "o")  # the entry point, in this process
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr


def test_table_with_a_baseline_reports_the_change(tmp_path):
    text = TINY.replace('"chattering"]', '"chattering"]\nbaseline = "helix"')
    study = load_study(_write(tmp_path, text))
    out = tmp_path / "out"
    run_study(study, out, progress=False)
    summary = write_report(out, study, figures=False)
    md = (out / "summary.md").read_text()
    assert "rmse_norm" in md and "vs_helix" in md
    row = next(line for line in md.splitlines() if line.startswith("| smc | tuned | - | helix |"))
    assert row.rstrip(" |").endswith("+0 %")  # the baseline against itself
    assert len(summary) == 6


@pytest.mark.bad_input
def test_missing_study_file(tmp_path):
    with pytest.raises(StudyError, match="no such study file"):
        load_study(tmp_path / "nope.toml")


def test_shipped_studies_are_valid():
    root = Path(__file__).resolve().parent.parent / "studies"
    files = sorted(root.glob("*.toml"))
    assert files, "no studies shipped"
    for f in files:
        try:
            study = load_study(f)
        except StudyError as exc:  # an optional extra it needs (rotorpy) is not installed here
            if "is not installed" not in str(exc):
                raise
            continue
        assert study.runs()


def test_a_shipped_study_by_name_beside_a_folder_of_that_name(tmp_path, monkeypatch):
    """``mpcbench run smoke`` where ``smoke/`` (its results, say) exists: the shipped study."""
    (tmp_path / "smoke").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_study("smoke").name == "smoke"
