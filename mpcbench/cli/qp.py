"""``mpcbench bench-qp``: the open-loop QP benchmark, on recorded MPC sequences or on a test set of
QP files (``--problems``), judged by certificate, optionally beside qpbenchmark's verdicts."""

from __future__ import annotations

import sys
from pathlib import Path

from mpcbench.backends.accuracy import PROFILES
from mpcbench.cli.arguments import (
    add_memory_limit,
    backend_names,
    check_out,
    memory_bytes,
    positive_float,
    positive_int,
    settings_list,
)
from mpcbench.core.qpfile import MAX_VARIABLES
from mpcbench.errors import MpcbenchError

__all__ = ["add_parser", "cmd_bench_qp"]


def cmd_bench_qp(args) -> int:
    from mpcbench.bench.qp import (
        bench_qp,
        export_qpsolvers,
        format_report,
        record_qps,
        record_system_qps,
    )
    from mpcbench.study.storage import write_table

    names = None
    if args.backends is not None:
        names = backend_names(args.backends)
    if args.problems:
        if args.system is not None:
            raise MpcbenchError("--system records a system's QPs; --problems reads QP files: "
                                "give one of them")
        return _bench_problem_set(args, names)
    if args.system is None and args.formulation is not None:
        raise MpcbenchError("--formulation is the form of a system's QPs: give --system")
    if args.system is not None:
        from mpcbench.systems.registry import system_class

        system_class(args.system)  # an unknown system: one line, before anything is written
    for flag, where in (("--out", args.out), ("--export", args.export)):
        if where is not None:  # before the benchmark, not after it
            check_out(Path(where), flag)
    if args.system is not None:
        seq = record_system_qps(args.system, args.steps, args.formulation or "condensed")
    else:
        seq = record_qps(args.steps, args.preset)
    tag = seq.tag
    out = Path(args.out) if args.out else None
    done: list[int] = []

    def write(table, over, steps) -> None:  # after every backend: an interruption keeps them
        done.append(1)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_table(table, out / f"bench_qp_{tag}.csv")
            write_table(over, out / f"bench_qp_{tag}_overhead.csv")
            write_table(steps, out / f"bench_qp_{tag}_step.csv")

    try:  # each backend in a supervised worker
        table, over, steps = bench_qp(seq, names, isolate=True, time_limit=args.time_limit,
                                      on_backend=write,
                                      memory_limit=memory_bytes(args.memory_limit))
    except KeyboardInterrupt:
        where = f"; kept in {out}/bench_qp_{tag}.csv" if out is not None and done else ""
        print(f"mpcbench bench-qp: interrupted after {len(done)} backends{where}",
              file=sys.stderr)
        return 130
    text = format_report(seq, table, over, steps)
    print(text)
    if out is not None:
        write(table, over, steps)
        (out / f"bench_qp_{tag}.md").write_text(text)
        print(f"wrote {out}/bench_qp_{tag}.*")
    if args.export:
        paths = export_qpsolvers(seq, args.export)
        print(f"exported {len(paths)} qpsolvers Problem files to {args.export}/")
    return 0


def _bench_problem_set(args, names) -> int:
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import available_solvers, solver_class
    from mpcbench.bench.problems import (
        bench_problem_set,
        format_problem_report,
        load_problem_set,
        report_header,
    )
    from mpcbench.bench.profiles import plot_profiles

    out = Path(args.out) if args.out else None
    if out is not None:
        check_out(out, "--out")
    problems = load_problem_set(args.problems, max_variables=args.max_variables)  # all checked
    if names is None:
        names = [n for n in available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
    settings = args.settings or list(PROFILES)
    done: list[dict] = []
    try:  # each solve in a supervised worker; the rows written as they finish
        summary, per = bench_problem_set(problems, names, settings=settings,
                                         time_limit=args.time_limit, isolate=True,
                                         on_row=_writer(out, done),
                                         memory_limit=memory_bytes(args.memory_limit))
    except KeyboardInterrupt:
        where = f"; kept in {out}/problems.csv" if out is not None and done else ""
        print(f"mpcbench bench-qp: interrupted after {len(done)} solves{where}", file=sys.stderr)
        return 130
    header = report_header(names, settings, args.time_limit)
    figures = []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        per.to_csv(out / "problems.csv", index=False)
        summary.to_csv(out / "problems_summary.csv", index=False)
        figures = [str(p) for p in plot_profiles(per, out, title=f"{len(problems)} QPs from "
                                                                 f"{args.problems}")]
    text = format_problem_report(args.problems, summary, len(problems), header, figures)
    if args.qpbenchmark:
        text += "\n" + _qpbenchmark_section(args, names, settings, per, out)
    print(text)
    if out is not None:
        (out / "problems.md").write_text(text)
        print(f"wrote {out}/problems.csv, problems_summary.csv, problems.md and "
              f"{len(figures)} profile figures")
    return 0


def _writer(out: Path | None, done: list[dict]):
    """``on_row``: keep each row, and append it to ``out/problems.csv`` as it comes (the file
    is rewritten whole at the end)."""
    import csv

    def on_row(row: dict) -> None:
        done.append(row)
        if out is None:
            return
        out.mkdir(parents=True, exist_ok=True)
        path = out / "problems.csv"
        with open(path, "a" if len(done) > 1 else "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(row))
            if len(done) == 1:
                w.writeheader()
            w.writerow(row)

    return on_row


def _qpbenchmark_section(args, names, settings, per, out) -> str:
    """qpbenchmark's verdicts on the same files beside mpcbench's (``--qpbenchmark``)."""
    from mpcbench.bench.crosscheck import QPBENCHMARK_SETTINGS, agreement, qpbenchmark_verdicts

    try:
        import qpbenchmark  # noqa: F401 - installed?
    except ImportError:
        raise MpcbenchError("--qpbenchmark needs qpbenchmark: pip install 'mpcbench[test]'") \
            from None
    family = [n.split(":", 1)[1] for n in names if n.startswith("qpsolvers:")]
    compared = [s for s in settings if s in QPBENCHMARK_SETTINGS]
    if not family or not compared:
        raise MpcbenchError("--qpbenchmark compares qpsolvers:<solver> backends at low, mid or "
                            "high: none of those were run")
    qpb = qpbenchmark_verdicts(args.problems, family, compared, args.time_limit)
    table = agreement(per, qpb)
    if out is not None:
        qpb.to_csv(out / "qpbenchmark.csv", index=False)
        table.to_csv(out / "agreement.csv", index=False)
    shown = table.drop(columns=["disagreeing"]).assign(
        known=table["known"].map(lambda k: "yes (docs/backends.md)" if k else ""))
    return "\n".join([
        "## qpbenchmark's verdicts on the same files", "",
        "qpbenchmark runs each solver through qpsolvers with its own settings and judges it by "
        "its residuals; mpcbench's verdict is that of `qpsolvers:<solver>`. `agreement`: the "
        "fraction of the problems with the same verdict; `known`: a difference by design.", "",
        shown.to_markdown(index=False, floatfmt=".3g"), ""])


def add_parser(sub) -> None:
    """The ``bench-qp`` subcommand."""
    q = sub.add_parser("bench-qp", help="record an MPC QP sequence and solve it with every backend,"
                       " cold and warm",
                       description="Open-loop QP benchmark: record consecutive MPC QPs of a "
                                   "closed-loop run on the helix, solve them with each backend "
                                   "cold and warm, and report success rate, solve times, deadline "
                                   "misses, cost gaps and violations (CSV and markdown).")
    q.add_argument("--steps", type=positive_int, default=2000,
                   help="consecutive MPC steps to record (default 2000)")
    q.add_argument("--preset", choices=["tuned", "seed"], default="seed",
                   help="whose QPs (default seed)")
    q.add_argument("--system",
                   help="instead of the quadrotor: record the QPs of a system of mpcbench.systems "
                        "(mpcbench systems) along its linear MPC's flight with DAQP (at most its "
                        "flight's steps)")
    q.add_argument("--formulation", choices=["condensed", "sparse"],
                   help="with --system: the QPs' form (default condensed)")
    q.add_argument("--backends",
                   help="comma-separated backend names (default: every installed QP backend)")
    q.add_argument("--out", help="directory for bench_qp_<preset or system>.csv/.md")
    q.add_argument("--export",
                   help="directory to write the sequence as qpsolvers Problem .npz files")
    q.add_argument("--problems",
                   help="instead: a directory of QPs in the qpsolvers Problem .npz format (your "
                        "test set); every exact backend at every accuracy setting, certified "
                        "verdicts")
    q.add_argument("--time-limit", type=positive_float, default=10.0,
                   help="seconds per solve (default 10): with --problems a solve over it fails; "
                        "on a recorded sequence a solve that has not returned 5 s after it ends "
                        "that backend's supervised worker")
    q.add_argument("--max-variables", type=positive_int, default=MAX_VARIABLES, metavar="N",
                   help=f"with --problems: refuse a problem file of more than N variables "
                        f"(default {MAX_VARIABLES}: its dense P is 8 N^2 bytes)")
    q.add_argument("--qpbenchmark", action="store_true",
                   help="with --problems: also run qpbenchmark on the same files and compare its "
                        "verdicts with mpcbench's (needs the test extra)")
    q.add_argument("--settings", type=settings_list,
                   help="with --problems: comma-separated accuracy settings (default: "
                        + ", ".join(PROFILES) + ")")
    add_memory_limit(q, "a backend (or a problem's solve, with --problems)")
    q.set_defaults(func=cmd_bench_qp)
