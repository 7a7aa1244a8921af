"""The gate and what it reads and writes: ``gate``, ``baseline update`` and ``report``."""

from __future__ import annotations

from pathlib import Path

from bridgelang.analysis.baselines import update_from_run
from bridgelang.analysis.settings import GateSettings
from bridgelang.cli.common import add, suites_list, warn_if_dirty


def add_parsers(sub) -> None:
    p = add(sub, "gate", "gate a run against the recorded baseline of its configuration (exit 1 on a regression)",
            run_gate)
    p.add_argument("run", help="reports/<run-id>")
    p.add_argument("--baselines", default="baselines", help="baselines directory (default: baselines)")
    p.add_argument("--strict", action="store_true", help="also fail on any flipped paired episode (deterministic policies)")
    p.add_argument("--against", metavar="CONFIG_HASH", help="gate against the baselines of another configuration")
    d = GateSettings()
    p.add_argument("--alpha", type=float, default=d.alpha, help=f"significance level after Holm (default {d.alpha})")
    p.add_argument("--min-effect", type=float, default=d.min_effect,
                   help=f"smallest drop in success rate that counts, 0-1 (default {d.min_effect})")
    p.add_argument("--max-error-rate", type=float, default=d.max_error_rate,
                   help=f"largest share of episodes ending in an error per suite (default {d.max_error_rate})")
    p = add(sub, "baseline", "recorded baselines", None)
    bsub = p.add_subparsers(dest="baseline_command", required=True, metavar="ACTION")
    q = add(bsub, "update", "write or overwrite the baselines of a run's configuration, printing the change",
            run_baseline_update)
    q.add_argument("run", help="reports/<run-id>")
    q.add_argument("--baselines", default="baselines", help="baselines directory (default: baselines)")
    q.add_argument("--replace", action="store_true",
                   help="delete the baselines this one supersedes (same name and policy options, another config hash)")
    p = add(sub, "report", "write a run's markdown and self-contained HTML report with plots", run_report)
    p.add_argument("runs", nargs="+", help="reports/<run-id> (several: their records are reported together)")
    p.add_argument("--out", help="output directory (default: the first run's directory)")
    p.add_argument("--baselines", default="baselines", help="where the published tables are (default: baselines)")
    p.add_argument("--suites", help="report only these suites, comma-separated (default: all in the runs)")


def run_gate(args) -> int:
    from bridgelang.analysis.gate import gate_run, save_gate  # scipy: only when gating
    from bridgelang.analysis.sequential_bench import read_plan

    settings = GateSettings(alpha=args.alpha, min_effect=args.min_effect, max_error_rate=args.max_error_rate,
                            strict=args.strict)
    # a --sequential run's plan: its decisions gate as they did in the run, and its skipped cases
    # never become a baseline
    result = gate_run(Path(args.run), Path(args.baselines), settings, against=args.against,
                      sequential=read_plan(Path(args.run)))
    save_gate(result, Path(args.run))
    for line in result.lines():
        print(line)
    return 1 if result.failed else 0


def run_baseline_update(args) -> int:
    for line in update_from_run(Path(args.run), Path(args.baselines), replace=args.replace):
        print(line)
    print("review the change with `git diff baselines/` before committing it")
    return 0


def run_report(args) -> int:
    from bridgelang.analysis.report import write_report

    suites = suites_list(args.suites) if args.suites else None
    warn_if_dirty()  # before writing: the commit the report names
    md, page = write_report([Path(r) for r in args.runs], Path(args.out) if args.out else None, Path(args.baselines), suites)
    print(f"wrote {md} and {page}")
    return 0
