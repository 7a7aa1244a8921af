"""The session's short result tables: successes / trials, rate and 95% Wilson interval, and mean
partial credit (``progress``) with its interval where the records have it."""

from __future__ import annotations

from collections import defaultdict

from tabulate import tabulate

from bridgelang.analysis.failure_modes import failure_line, partial_credit_line
from bridgelang.analysis.pairs import asymmetry, null_floor, ratio_text, split_null
from bridgelang.analysis.stats import Mean, Rate
from bridgelang.core.case import mode_order, suite_order


def suites_of(records) -> list[str]:
    """The suites present, in the paper's order (spatial, object, goal, 10), others after."""
    return suite_order({r.suite for r in records})


def modes_of(records) -> list[str]:
    """The modes present, in the tables' order (none first)."""
    return mode_order({r.mode for r in records})


def rates_by(records: list, keys: tuple[str, ...]) -> dict[tuple, Rate]:
    wins, trials = defaultdict(int), defaultdict(int)
    for r in records:
        k = tuple(getattr(r, key) for key in keys)
        trials[k] += 1
        wins[k] += r.succeeded
    return {k: Rate(wins[k], trials[k]) for k in sorted(trials)}


def progress_by(records: list, keys: tuple[str, ...]) -> dict[tuple, Mean]:
    """Mean partial credit (``progress``) per key, over the records that have it."""
    values = defaultdict(list)
    for r in records:
        if r.progress is not None:
            values[tuple(getattr(r, key) for key in keys)].append(r.progress)
    return {k: Mean.of(v) for k, v in sorted(values.items())}


def suite_mode_table(records: list) -> str:
    """Rates per suite and mode; mean progress beside them where the records have partial credit."""
    rows = []
    errors, refused = defaultdict(int), defaultdict(int)
    for r in records:
        errors[(r.suite, r.mode)] += r.is_error
        refused[(r.suite, r.mode)] += r.is_refused
    rates = rates_by(records, ("suite", "mode"))
    progress = progress_by(records, ("suite", "mode"))
    suites, modes = suites_of(records), modes_of(records)
    for (suite, mode), rate in sorted(rates.items(), key=lambda kv: (suites.index(kv[0][0]), modes.index(kv[0][1]))):
        lo, hi = rate.interval
        row = [suite, mode, f"{rate.successes}/{rate.trials}", f"{100 * rate.value:.1f}%",
               f"[{100 * lo:.1f}, {100 * hi:.1f}]", errors[(suite, mode)], refused[(suite, mode)]]
        if progress:
            row.append(progress[(suite, mode)].percent() if (suite, mode) in progress else "-")
        rows.append(row)
    headers = ["suite", "mode", "successes/trials", "rate", "95% Wilson", "errors", "refused"]
    return tabulate(rows, headers=headers + (["progress [95%]"] if progress else []))


def labels(records: list) -> str:
    """Who produced these numbers, so a reference policy is never read as a VLA."""
    pairs = sorted({(r.policy, r.policy_kind, r.planner, r.planner_kind) for r in records})
    return "; ".join(f"policy {p} ({pk} policy, not a VLA)" if pk == "reference" else f"policy {p} ({pk})"
                     for p, pk, _, _ in pairs) + "; " + "; ".join(f"planner {q} ({qk})" for _, _, q, qk in pairs)


def timing_line(records: list) -> str:
    n = max(len(records), 1)
    wall = sum(r.wall_s for r in records)
    return (f"{len(records)} episodes, {wall:.0f} s in episodes: policy {sum(r.policy_s for r in records) / n:.2f} s, "
            f"simulator {sum(r.sim_s for r in records) / n:.2f} s, planner {sum(r.plan_s for r in records) / n:.2f} s"
            " per episode")


def per_task_rows(records: list) -> list:
    """One row per (suite, task, mode): successes / trials, rate, interval, errors, language."""
    language = {(r.suite, r.task_id): r.task for r in records}
    errors = defaultdict(int)
    for r in records:
        errors[(r.suite, r.task_id, r.mode)] += r.is_error
    rows = []
    for (suite, task_id, mode), rate in rates_by(records, ("suite", "task_id", "mode")).items():
        lo, hi = rate.interval
        rows.append({"suite": suite, "task_id": task_id, "mode": mode, "successes": rate.successes,
                     "trials": rate.trials, "rate": round(rate.value, 4), "wilson95": [round(lo, 4), round(hi, 4)],
                     "errors": errors[(suite, task_id, mode)], "task": language[(suite, task_id)]})
    return rows


def per_task_markdown(records: list) -> str:
    rows = [[row["suite"], f"t{row['task_id']:02d}", row["mode"], f"{row['successes']}/{row['trials']}",
             f"{100 * row['rate']:.0f}%", row["errors"], row["task"]] for row in per_task_rows(records)]
    return tabulate(rows, headers=["suite", "task", "mode", "successes/trials", "rate", "errors", "instruction"],
                    tablefmt="github")


def planner_line(records: list) -> str | None:
    """First-frame planner calls made vs. served from the cache, plan statuses, the plan's share of
    time, and the sequenced arms' replans."""
    planned = [r for r in records if r.plan_status is not None]
    if not planned:
        return None
    statuses = defaultdict(int)
    for r in planned:
        statuses[r.plan_status] += 1
    fallback = sum(1 for r in planned if r.plan_fallback)
    made = [r for r in planned if not r.plan_cached]
    calls = len(made)
    latency = sum(r.plan_s for r in made) / calls if calls else 0.0
    share = sum(r.plan_s for r in planned) / max(sum(r.wall_s for r in planned), 1e-9)
    status_text = ", ".join(f"{k} {v}" for k, v in sorted(statuses.items()))
    replans = [r.sequenced.replans for r in planned if r.sequenced is not None]
    again = f"; sequenced arms: {sum(replans)} replans in {sum(n > 0 for n in replans)} of {len(replans)} episodes" \
        if replans else ""
    return (f"planner: {calls} calls made, {len(planned) - calls} plans from the cache; plan status: {status_text}; "
            f"{fallback} fell back to the task alone; plan latency {latency:.3f} s per call made, "
            f"{100 * share:.1f}% of planned episodes' time{again}")


def asymmetry_lines(records: list) -> list[str]:
    """The asymmetry check's short form: per mode and suite, fixes, breaks, ratio and McNemar p,
    and the null flips a ``none`` replay under another seed showed (when one was played)."""
    arms, replay = split_null(records)
    null = {row.suite: row for row in null_floor(arms, replay)}
    rows = [[a.mode, a.suite, a.paired.n, f"{100 * a.paired.reference_rate.value:.1f}%",
             f"{100 * a.paired.other_rate.value:.1f}%", a.paired.fixes, a.paired.breaks,
             ratio_text(a.paired.break_fix_ratio), f"{a.paired.p_value:.3g}",
             null[a.suite].text() if a.suite in null else "not measured"] for a in asymmetry(arms)]
    lines = []
    if rows:
        lines = ["asymmetry against none on identical (task, init state, seed) cases:",
                 tabulate(rows, headers=["mode", "suite", "pairs", "none", "mode", "fixes", "breaks", "break/fix",
                                         "McNemar p (exact, two-sided)", "null flips (none, another seed)"])]
    if null and not rows:
        lines.append("null flips, none against none under another seed: " +
                     "; ".join(f"{row.suite} {row.text()}" for row in null.values()))
    return lines


def short_form(records: list) -> list[str]:
    """What the terminal shows after a run: who, rates, asymmetry, failure modes, timing, plans."""
    lines = [labels(records), suite_mode_table(records), *asymmetry_lines(records), failure_line(records)]
    lines += [line for line in (partial_credit_line(records), timing_line(records), planner_line(records)) if line]
    return lines
