"""The ``mpcbench`` command line. Every subcommand has ``--help``.

Bad input ends with one line on stderr naming what was wrong, and exit code 2.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
import time
from pathlib import Path

from mpcbench.cli.arguments import (
    MAX_WORKERS,
    check_out,
    check_scheduler_reachable,
    positive_float,
    positive_int,
    scheduler_address,
    workers,
)
from mpcbench.errors import MpcbenchError, StudyError

#: the errors of a full, read-only or forbidden disk (reported in one line, not a traceback)
_STORAGE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}

#: the most runs ``mpcbench run`` starts without ``--max-runs``
MAX_RUNS = 5000


#: where ``mpcbench run`` writes without ``--out``: ``out/<study name>`` in the current directory
#: (the committed tables under ``results/`` are rewritten only on purpose, by ``make studies``)
DEFAULT_OUT = Path("out")


# ------------------------------------------------------------------- commands
def cmd_run(args) -> int:
    from mpcbench.study.parse import load_study

    # every argument, the study file and the output folder are checked before anything is written
    if args.resume and args.overwrite:
        raise StudyError("--resume and --overwrite: give one of them")
    if args.scheduler is not None and args.executor != "dask":
        raise MpcbenchError(f"--scheduler {args.scheduler}: only used with --executor dask "
                            f"(the executor is {args.executor})")
    if args.executor == "dask":
        import importlib.util

        if importlib.util.find_spec("distributed") is None:
            raise MpcbenchError("--executor dask needs dask.distributed: "
                                "pip install 'mpcbench[dask]'")
    if args.out is not None and not args.out.strip():
        raise MpcbenchError("--out: expected a directory, got an empty path")
    study = load_study(args.study)
    n_runs = len(study.runs())
    if n_runs > args.max_runs:
        raise StudyError(f"{args.study}: {n_runs} runs, more than the limit of {args.max_runs}; "
                         f"give --max-runs {n_runs} to run them all")
    out = Path(args.out) if args.out else DEFAULT_OUT / study.name
    check_out(out, "--out" if args.out else "the results directory (see --out)")
    if args.dry_run:  # everything checked; the grid and the estimate shown, nothing written
        from mpcbench.study.plan import plan_text

        stored = ({p.stem for p in (out / "runs").glob("*.json")}
                  if (out / "runs").is_dir() else None)
        print(plan_text(study, args.workers, stored))
        return 0
    if args.resume and not any((out / "runs").glob("*.json")):
        # an interrupted runner may have stored nothing yet (killed while it started): resuming
        # nothing is starting, said in one line (stored runs of another study are still refused)
        print(f"mpcbench run: --resume: no run of this study is stored in {out} yet; "
              f"starting it", file=sys.stderr)
    if args.scheduler is not None:
        check_scheduler_reachable(args.scheduler)
    from mpcbench.study.report import write_report  # pandas and the runner: after the checks
    from mpcbench.study.runner import run_study

    t0 = time.perf_counter()
    runs = run_study(study, out, workers=args.workers, executor=args.executor,
                     scheduler=args.scheduler, resume=args.resume, overwrite=args.overwrite,
                     progress=not args.quiet, memory_limit=args.memory_limit)
    write_report(out, study, figures=not args.no_figures)
    print(run_summary(runs, time.perf_counter() - t0, out, figures=not args.no_figures))
    return 0


def run_summary(runs, seconds: float, out: Path, figures: bool = True) -> str:
    """What ``run`` prints at the end: the runs by outcome (a diverged flight is a result of the
    controller, not a failure of the tool), the time, and where the tables are (the whole
    table is in summary.md, not on the terminal)."""
    status = runs["status"].value_counts().to_dict() if len(runs) else {}
    n_ok, n_div = status.pop("completed", 0), status.pop("diverged", 0)
    failed = ", ".join(f"{n} {k}" for k, n in sorted(status.items())) or "none"
    return (f"{len(runs)} runs in {seconds:.1f} s: {n_ok} completed, {n_div} diverged (the "
            f"controller lost the plant), failed or stopped: {failed}\n"
            f"tables: {out}/summary.md (and summary.csv, runs.csv), "
            + (f"figures: {out}/figures/; " if figures
               else f"no figures (mpcbench report {out} draws them); ")
            + f"wrote {out}/")


def cmd_studies(args) -> int:
    from tabulate import tabulate

    from mpcbench.study.parse import parse_study, shipped_studies
    from mpcbench.study.plan import duration_text, estimate_seconds

    rows: list[tuple[str, int | str, str, str, str]] = []
    for name, res in shipped_studies().items():
        try:
            study = parse_study(res.read_text(), f"{name} (shipped study)")
            first = " ".join(study.description.split()).split(". ")[0].rstrip(".")
            specs = study.runs()
            rows.append((name, len(specs), f"{study.duration:g} s",
                         f"~{duration_text(estimate_seconds(specs, 2))}",
                         first if len(first) <= 90 else first[:87] + "..."))
        except MpcbenchError as exc:  # e.g. a backend it names is not installed
            rows.append((name, "-", "-", "-", f"not runnable here: {exc}"))
    print(tabulate(rows, headers=["study", "runs", "duration", "wall (2 cores, est.)",
                                  "description"]))
    print("\nrun one by name: mpcbench run <study> (writes out/<study>/ unless --out is given)")
    return 0


def cmd_report(args) -> int:
    from mpcbench.study.report import write_report

    out = Path(args.dir)
    if not (out / "study.toml").exists() or not (out / "runs").is_dir():
        raise StudyError(f"{out}: not a study results directory (expected study.toml and runs/)")
    check_out(out, "the study folder", runs=False)  # the tables and figures go there
    n = sum(1 for _ in (out / "runs").glob("*.json"))
    _progress_line(f"mpcbench report: {n} records in {out}: checking them, then the tables, "
                   f"{'the figures, ' if not args.no_figures else ''}summary.md and report.html")
    t0 = time.perf_counter()
    write_report(out, figures=not args.no_figures)
    _progress_line(f"mpcbench report: done in {time.perf_counter() - t0:.1f} s")
    print((out / "summary.md").read_text())
    return 0


def cmd_frontier(args) -> int:
    from mpcbench.study.frontier import write_frontier

    out = Path(args.dir)
    if not (out / "study.toml").exists() or not (out / "runs").is_dir():
        raise StudyError(f"{out}: not a study results directory (expected study.toml and runs/)")
    check_out(out, "the study folder", runs=False)  # frontier.md and its figures go there
    print(write_frontier(out, figures=not args.no_figures))
    return 0


def cmd_simulate(args) -> int:
    from mpcbench.study.single import single_run
    from mpcbench.study.values import MAX_PLANT_STEPS

    if args.duration / args.dt > MAX_PLANT_STEPS:
        raise MpcbenchError(f"--duration {args.duration:g} --dt {args.dt:g}: "
                            f"{args.duration / args.dt:.3g} plant steps, expected at most "
                            f"{MAX_PLANT_STEPS} (a longer --dt or a shorter --duration)")
    if args.out is not None:
        check_out(Path(args.out), "--out")

    if args.gains is not None and (args.controller != "smc" or args.preset is not None):
        raise MpcbenchError("--gains: only for --controller smc, instead of --preset")
    preset = args.preset or args.gains
    if preset is None and args.controller in ("smc", "mpc-smc"):
        preset = "tuned"
    single_run(controller=args.controller, preset=preset, backend=args.backend,
               reference=args.reference, disturbance=args.disturbance, kappa=args.kappa,
               duration=args.duration, dt=args.dt, out=Path(args.out) if args.out else None,
               echo=print)
    return 0


def cmd_bench_nmpc(args) -> int:
    from mpcbench.bench.nmpc import bench_nmpc, format_table
    from mpcbench.model.params import QuadrotorParams

    params = QuadrotorParams(kappa=args.kappa) if args.kappa is not None else None
    df = bench_nmpc(args.duration, disturbance=args.disturbance, transient=args.transient,
                    horizon=args.horizon, step=args.step, plant=params, believed=params,
                    compare=args.compare, progress=_progress_line)
    print(format_table(df))
    return 0


def _progress_line(text: str) -> None:
    """A long command's progress, one line on stderr (the results go to stdout)."""
    print(text, file=sys.stderr, flush=True)


def cmd_solvers(args) -> int:
    from tabulate import tabulate

    from mpcbench.backends.registry import solver_info

    rows = [(i.name, i.kind, i.version, i.package, "yes" if i.warm_starts else "no",
             "yes" if i.stochastic else "no",
             "yes" if i.installed else f"no ({i.install_hint})" if i.install_hint else "no",
             i.warm_start_note)
            for i in solver_info(installed_only=False)]
    print(tabulate(rows, headers=["backend", "kind", "library version", "package", "warm-starts",
                                  "stochastic", "installed", "warm-start notes"]))
    return 0


# --------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpcbench", description="Compare optimisation backends in a "
                                "cascaded MPC-SMC quadrotor controller: closed-loop studies, QP "
                                "benchmarks, tables.")
    from mpcbench import __version__

    p.add_argument("--version", action="version", version=f"mpcbench {__version__}")
    p.add_argument("--portable", action="store_true",
                   help="run the command with every compiled kernel built for a generic x86-64 "
                        "CPU, so that its numbers reproduce bit for bit across CPUs "
                        "(docs/reproducibility.md; first run compiles again)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    r = sub.add_parser("run", help="run a study (a TOML file, or a shipped study by name) and "
                       "write its tables",
                       description="Run every grid point of a study, store each run as it ends, "
                                   "then write runs.csv, summary.csv, summary.md and figures.")
    r.add_argument("study", nargs="?", default="default",
                   help="a study TOML file, or the name of a shipped study (see 'mpcbench "
                        "studies'; default: default)")
    r.add_argument("--out",
                   help="results directory (default: out/<study name> in the current directory)")
    r.add_argument("--workers", type=workers, default=os.cpu_count() or 1,
                   help=f"parallel runs, 1 to {MAX_WORKERS} (8 per CPU, at least 64; default: "
                        f"the number of CPUs, {os.cpu_count() or 1} here)")
    r.add_argument("--executor", choices=["local", "dask", "inline"], default="local",
                   help="supervised local worker processes (default), a Dask distributed "
                        "cluster, or inline: one run after the other in this process, without "
                        "isolation (for debugging)")
    r.add_argument("--scheduler", type=scheduler_address,
                   help="address of a running Dask scheduler, host:port or tcp://host:port "
                        "(only with --executor dask; default: a local cluster of --workers)")
    r.add_argument("--resume", action="store_true",
                   help="run only the grid points missing from --out (the stored ones must match "
                        "the study)")
    r.add_argument("--overwrite", action="store_true",
                   help="delete the runs stored in --out and run the study again")
    r.add_argument("--memory-limit", type=positive_float, default=None, metavar="GB",
                   help="resident memory one run's process may use; a run over it is ended and "
                        "recorded as 'memory' (default: the study's memory_limit, else half the "
                        "machine's memory over --workers; local executor)")
    r.add_argument("--max-runs", type=positive_int, default=MAX_RUNS, metavar="N",
                   help=f"refuse a study of more than N runs (default {MAX_RUNS}: a grid that "
                        f"large is more often a mistake than a plan)")
    r.add_argument("--dry-run", action="store_true",
                   help="check the study and the arguments, print the run grid and an estimate "
                        "of the wall time, and run or write nothing")
    r.add_argument("--no-figures", action="store_true",
                   help="tables and report.html only, no figures (about half the time of a small "
                        "study; 'mpcbench report' draws them later from the stored traces)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    st = sub.add_parser("studies", help="list the shipped studies (runnable by name)",
                        description="List the studies that ship with mpcbench: name, number of "
                                    "runs, duration.")
    st.set_defaults(func=cmd_studies)

    rp = sub.add_parser("report", help="rebuild tables and figures from stored runs",
                        description="Rebuild summary.csv, summary.md and figures of a results "
                                    "directory without rerunning anything.")
    rp.add_argument("dir", help="a results directory written by 'mpcbench run'")
    rp.add_argument("--no-figures", action="store_true", help="tables only")
    rp.set_defaults(func=cmd_report)

    fr = sub.add_parser("frontier", help="the accuracy-time frontier of a budget sweep",
                        description="From the runs of a study that sweeps effort knobs (e.g. "
                                    "'budgets'): frontier.csv, frontier.md (the smallest budget "
                                    "that flies every seed) and figures/frontier_<preset>.png.")
    fr.add_argument("dir", help="a results directory written by 'mpcbench run'")
    fr.add_argument("--no-figures", action="store_true", help="tables only")
    fr.set_defaults(func=cmd_frontier)

    s = sub.add_parser("simulate",
                       help="one closed-loop run, metrics printed (and written with --out)",
                       description="Run one closed-loop simulation and print its metrics.")
    s.add_argument("--controller", choices=["smc", "mpc-smc", "nmpc", "se3"], default="smc",
                   help="controller type (default smc): the standalone SMC, the MPC-SMC cascade "
                        "(needs --backend), the NMPC (needs an nmpc-* --backend) or the SE(3) "
                        "geometric controller")
    s.add_argument("--preset", default=None,
                   help="the controller's preset: smc seed|tuned, mpc-smc seed|tuned|"
                        "tuned-attitude (default tuned; nmpc and se3 have none)")
    s.add_argument("--gains", choices=["tuned", "seed"], default=None,
                   help="the same as --preset for the smc (kept for older scripts)")
    s.add_argument("--backend", default=None,
                   help="the optimisation backend of mpc-smc (daqp, osqp, ssa, ...; see "
                        "`mpcbench solvers`) or nmpc (nmpc-rti, nmpc-ipopt, nmpc-fatrop)")
    s.add_argument("--reference", choices=["helix", "hover", "step", "lemniscate"],
                   default="helix", help="the reference with its default parameters "
                                         "(default helix)")
    s.add_argument("--disturbance", choices=["none", "seed"], default="none",
                   help="external force and torque: none (default) or the seed's (metrics over "
                        "10-60 s)")
    s.add_argument("--kappa", type=positive_float, default=None,
                   help="rotor drag-to-thrust ratio of plant and model (m; default 0.016)")
    s.add_argument("--duration", type=positive_float, default=60.0,
                   help="simulated seconds (default 60)")
    s.add_argument("--dt", type=positive_float, default=1e-3,
                   help="inner-loop step (s, default 0.001)")
    s.add_argument("--out", help="directory for metrics.csv and figures")
    s.set_defaults(func=cmd_simulate)

    from mpcbench.cli.bench import add_parser as add_bench

    add_bench(sub)

    from mpcbench.cli.qp import add_parser as add_qp

    add_qp(sub)

    nm = sub.add_parser("bench-nmpc", help="the NMPC with IPOPT against the real-time iteration on "
                        "one closed loop",
                        description="Run the standalone NMPC with IPOPT and with the RTI on the "
                                    "same closed loop (the seed's helix from rest) and tabulate "
                                    "time per step and tracking, with ratios against IPOPT.")
    nm.add_argument("--duration", type=positive_float, default=20.0,
                    help="simulated seconds per run (default 20)")
    nm.add_argument("--transient", type=float, default=5.0,
                    help="start of the RMSE window (s, default 5)")
    nm.add_argument("--disturbance", choices=("none", "seed"), default="none")
    nm.add_argument("--horizon", type=positive_int, default=20,
                    help="shooting intervals N (default 20)")
    nm.add_argument("--step", type=positive_float, default=0.05,
                    help="interval length h (s, default 0.05)")
    nm.add_argument("--kappa", type=positive_float, default=None,
                    help="drag-to-thrust ratio (m) of both the plant and the believed model "
                         "(default: 0.016)")
    nm.add_argument("--compare", action="store_true",
                    help="also run each method without disturbance estimation "
                         "(rows <method>-no-est)")
    nm.set_defaults(func=cmd_bench_nmpc)

    from mpcbench.cli.horizon import add_parser as add_horizon

    add_horizon(sub)

    from mpcbench.cli.systems import add_parser as add_systems

    add_systems(sub)

    so = sub.add_parser("solvers", help="list every registered backend",
                        description="List every registered backend with its version, kind and "
                                    "warm-start support.")
    so.set_defaults(func=cmd_solvers)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.portable:
        from mpcbench.portable import is_portable, reexec_portable

        if not is_portable():  # the environment must be set before numba and numpy load
            rest = list(sys.argv[1:] if argv is None else argv)
            rest.remove("--portable")
            reexec_portable(rest)
    try:
        return int(args.func(args) or 0)
    except MpcbenchError as exc:
        print(f"mpcbench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.errno not in _STORAGE_ERRORS:
            raise
        # the disk, not the input: one line naming the path; a study keeps what it stored
        then = ("; every finished run is kept: free the space and run again with --resume"
                if args.command == "run" else "")
        print(f"mpcbench {args.command}: error: {exc.filename or ''}: {exc.strerror}{then}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"mpcbench {args.command}: interrupted", file=sys.stderr)
        return 130
