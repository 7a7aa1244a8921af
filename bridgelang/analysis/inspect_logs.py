"""A run as Inspect AI eval logs, written by inspect_ai's own writer: ``bridgelang export --format inspect``.

``inspect view`` then browses a bridgelang run: one log per (suite, mode), each episode a
sample whose id is its case id. A sample's input is the instruction the policy got, its target
the task's own language, its score ``C``/``I`` for success as every table counts it (an episode
that ended in an error is a failure), and its metadata the whole record with the failure-mode
label (``analysis.failure_modes``) and the link to its video, if the run has one. The log's
spec carries what is true of the whole run (policy, planner, config hash, commit, versions),
its results the mode's success rate with its trials.

Errors stay scored failures rather than Inspect sample errors: Inspect leaves an errored sample
out of its accuracy, the project's tables count it as a failure, and the two must agree.

inspect_ai is the optional extra ``inspect``; it is imported inside the functions, so that
importing this module (and the command line) stays cheap.
"""

from __future__ import annotations

import os
from collections import defaultdict
from datetime import datetime, timedelta, timezone
from pathlib import Path

import bridgelang
from bridgelang.analysis.failure_modes import failure_label, failure_mode
from bridgelang.analysis.stats import Rate
from bridgelang.core.case import mode_order, suite_order
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.run import RunMeta
from bridgelang.core.store import read_run
from bridgelang.extras import require

EXTRA = "inspect"
SCORER = "success"  # the one score of every sample: the episode succeeded
LOG_SUFFIX = ".eval"  # Inspect's default format, the one `inspect view` lists whatever the file's name


def export_run(run_dir: Path, out_dir: Path | None = None) -> list[tuple[Path, int]]:
    """Write one Inspect log per (suite, mode) of the run into ``out_dir`` (default
    ``run_dir/inspect``): [(log path, samples)], in the tables' order."""
    log_module = require("inspect_ai.log", EXTRA)
    run_dir = Path(run_dir)
    meta, records = read_run(run_dir, need_meta=False)
    if not records:
        raise ValueError(f"{run_dir}: the run has no episodes to export; expected episode records in episodes.jsonl")
    refuse_repeated_cases(records, run_dir)
    out_dir = Path(out_dir) if out_dir is not None else run_dir / "inspect"
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for (suite, mode), group in grouped(records).items():
        path = out_dir / f"{suite}-{mode}{LOG_SUFFIX}"
        log = eval_log(meta, run_dir, suite, mode, group, out_dir)
        log_module.write_eval_log(log, str(path), format="eval")
        written.append((path, len(log.samples)))
    return written


def refuse_repeated_cases(records: list[EpisodeRecord], run_dir: Path) -> None:
    """A sample's id is its case id, and Inspect keeps one sample per id and epoch: a case recorded
    twice would lose an episode without a word, so it is refused instead."""
    seen, repeated = set(), set()
    for r in records:
        (repeated if r.case_id in seen else seen).add(r.case_id)
    if repeated:
        raise ValueError(f"{run_dir}: cases recorded more than once: {', '.join(sorted(repeated))}; expected each case "
                         "once (merge the run's shards with `bridgelang merge`, which checks that they agree)")


def grouped(records: list[EpisodeRecord]) -> dict[tuple[str, str], list[EpisodeRecord]]:
    """The records by (suite, mode), suites and modes in the tables' order, each group in case order."""
    groups = defaultdict(list)
    for r in records:
        groups[(r.suite, r.mode)].append(r)
    suites, modes = suite_order({r.suite for r in records}), mode_order({r.mode for r in records})
    keys = sorted(groups, key=lambda k: (suites.index(k[0]), modes.index(k[1])))
    return {k: sorted(groups[k], key=lambda r: (r.task_id, r.init_state, r.seed)) for k in keys}


def eval_log(meta: RunMeta | None, run_dir: Path, suite: str, mode: str, records: list[EpisodeRecord], out_dir: Path):
    """One (suite, mode) as an ``EvalLog``: spec, results and a sample per record."""
    from inspect_ai.log import EvalLog, EvalStats

    began, ended = time_span(records)
    return EvalLog(
        status="success",
        eval=eval_spec(meta, suite, mode, records, created=began or now()),
        results=eval_results(records),
        stats=EvalStats(started_at=began, completed_at=ended),
        samples=[sample(r, run_dir, out_dir) for r in records],
    )


def time_span(records: list[EpisodeRecord]) -> tuple[str, str]:
    """When the first of the episodes started and the last ended ("" for records without a start time)."""
    starts = [(datetime.fromisoformat(r.started_at), r.wall_s) for r in records if r.started_at]
    if not starts:
        return "", ""
    began = min(t for t, _ in starts)
    ended = max(t + timedelta(seconds=wall) for t, wall in starts)
    return began.isoformat(timespec="milliseconds"), ended.isoformat(timespec="milliseconds")


def run_facts(meta: RunMeta | None, records: list[EpisodeRecord]) -> dict:
    """What is true of the whole run, from run.json where it has it, else from the records
    (a run.json-less run, e.g. one written by a benchmark script)."""
    first = records[0]
    return {
        "run_id": (meta.run_id if meta else None) or first.run_id,
        "config_hash": (meta.config_hash if meta else None) or first.config_hash,
        "commit": meta.commit if meta else None,
        "policy": first.policy, "policy_kind": first.policy_kind,
        "planner": first.planner, "planner_kind": first.planner_kind,
        "protocol": first.protocol, "sim": first.sim, "max_steps": first.max_steps,
        "versions": (meta.versions if meta and meta.versions else None) or first.versions,
        "run_config": meta.run_config if meta else None,
    }


def eval_spec(meta: RunMeta | None, suite: str, mode: str, records: list[EpisodeRecord], created: str):
    from inspect_ai.log import EvalConfig, EvalDataset, EvalRevision, EvalSpec

    facts = run_facts(meta, records)
    commit = facts["commit"]
    task = f"{suite}/{mode}"
    return EvalSpec(
        eval_id=f"{facts['run_id']}-{suite}-{mode}",
        run_id=facts["run_id"],
        created=created,
        task=task,
        task_id=task,
        task_version=facts["config_hash"] or 0,
        task_attribs={"suite": suite, "mode": mode},
        solver=f"planner {facts['planner']}",
        dataset=EvalDataset(name=suite, samples=len(records), sample_ids=[r.case_id for r in records]),
        model=f"bridgelang/{facts['policy']}",
        config=EvalConfig(),
        revision=EvalRevision(type="git", origin="", commit=commit.removesuffix("+dirty"),
                              dirty=commit.endswith("+dirty")) if commit else None,
        packages={"bridgelang": bridgelang.__version__, **{k: str(v) for k, v in (facts["versions"] or {}).items()}},
        metadata={**facts, "suite": suite, "mode": mode},
    )


def eval_results(records: list[EpisodeRecord]):
    """The mode's success rate (Inspect's accuracy) with its trials and 95% Wilson interval."""
    from inspect_ai.log import EvalMetric, EvalResults, EvalScore

    rate = Rate(sum(r.succeeded for r in records), len(records))
    lo, hi = rate.interval
    counts = {"successes": rate.successes, "n": rate.trials, "wilson_95": [lo, hi]}
    score = EvalScore(name=SCORER, scorer=SCORER, scored_samples=rate.trials, unscored_samples=0,
                      metrics={"accuracy": EvalMetric(name="accuracy", value=rate.value, metadata=counts),
                               "n": EvalMetric(name="n", value=rate.trials)},
                      metadata=counts)
    return EvalResults(total_samples=rate.trials, completed_samples=rate.trials, scores=[score])


def sample(record: EpisodeRecord, run_dir: Path, out_dir: Path):
    """One episode: the instruction in, its plan and outcome out, success as its score."""
    from inspect_ai.log import EvalSample
    from inspect_ai.model import ChatMessageAssistant, ChatMessageUser, ModelOutput

    outcome = outcome_text(record)
    messages = [ChatMessageUser(content=record.instruction or record.task)]
    if record.plan_raw is not None:  # the planner's own words: what the instruction was built from
        messages.append(ChatMessageAssistant(content=record.plan_raw, model=f"planner/{record.planner}"))
    return EvalSample(
        id=record.case_id,
        epoch=1,
        input=record.instruction or record.task,
        target=record.task,
        messages=messages,
        output=ModelOutput.from_content(f"bridgelang/{record.policy}", outcome),
        scores={SCORER: score(record)},
        metadata=sample_metadata(record, run_dir, out_dir),
        started_at=record.started_at or None,
        total_time=record.wall_s,
        completed=True,
    )


def score(record: EpisodeRecord):
    from inspect_ai.scorer import CORRECT, INCORRECT, Score

    label = failure_mode(record)
    return Score(value=CORRECT if record.succeeded else INCORRECT, answer=record.status,
                 explanation=outcome_text(record),
                 metadata={"success": record.succeeded, "status": record.status, "steps": record.steps,
                           "error": record.error, "failure_mode": label})


def sample_metadata(record: EpisodeRecord, run_dir: Path, out_dir: Path) -> dict:
    """The whole record (nothing is lost in the export), its failure-mode label, and its video's
    path relative to the log's folder, so the link survives moving run and logs together."""
    video = None
    if record.video:
        video = Path(os.path.relpath((run_dir / record.video).resolve(), Path(out_dir).resolve())).as_posix()
    return {**record.to_dict(), "failure_mode": failure_mode(record), "video": video}


def outcome_text(record: EpisodeRecord) -> str:
    if record.succeeded:
        return f"success in {record.steps} steps"
    if record.is_error or record.is_refused:
        return f"{record.status} after {record.steps} steps: {record.error}"
    return f"failure ({failure_label(record)}) after {record.steps} of {record.max_steps} steps"


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
