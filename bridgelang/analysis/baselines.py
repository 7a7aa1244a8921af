"""Baselines: the paper's published tables, and our recorded per-episode baselines.

Published tables (``baselines/published/``) are the paper's numbers with their source. They
are shown beside ours and never gated.

A recorded baseline (``baselines/recorded/<policy>__<planner>__<modes>__<suite>.json``) is one
configuration's per-episode outcomes, so that a later run can be paired with it case by case.
It is written one episode per line so that an update reads as a reviewable diff, and only by
an explicit ``--force-regen`` or ``bridgelang baseline update RUN``; when the gate finds no
baseline it writes one and fails the run, so a baseline is never created silently.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from bridgelang.analysis.pairs import case_key, succeeded

DEFAULT_DIR = Path("baselines")
PUBLISHED_FILE = "published/plug-and-think-tables.json"
EPISODE_FIELDS = ("task_id", "init_state", "seed", "mode", "success", "status", "steps")


class BaselineError(ValueError):
    pass


# -- published ------------------------------------------------------------------------------
def published_tables(root: Path = DEFAULT_DIR) -> dict:
    path = Path(root) / PUBLISHED_FILE
    data = json.loads(path.read_text())
    if data.get("kind") != "published":
        raise BaselineError(f"{path}: expected kind 'published', got {data.get('kind')!r}")
    return data


def published_row(tables: dict, table: str, field_name: str, value: str) -> dict | None:
    """The row of a published table whose ``mode`` (T1-T3) or ``planner`` (T4) is ``value``."""
    rows = tables["tables"].get(table, {}).get("rows", [])
    return next((row for row in rows if row.get(field_name) == value), None)


def published_rate(tables: dict, table: str, suite: str, *, mode: str | None = None, planner: str | None = None):
    """The published percentage for (table, row, suite), or None if the paper has no such cell."""
    row = published_row(tables, table, "mode", mode) if mode is not None else published_row(tables, table, "planner", planner)
    if row is None or suite not in tables["suites"]:
        return None
    return row["rates"][tables["suites"].index(suite)]


# -- recorded -------------------------------------------------------------------------------
@dataclass(frozen=True)
class BaselineKey:
    """The configuration a recorded baseline belongs to."""

    policy: str
    planner: str
    modes: tuple[str, ...]
    suite: str

    def filename(self) -> str:
        return f"{self.policy}__{self.planner}__{'+'.join(self.modes)}__{self.suite}.json"


def keys_of_run(records: list[dict], run_config: dict) -> list[BaselineKey]:
    """One key per suite that the run played: its policy, planner and configured modes."""
    modes = tuple(run_config["modes"])
    return [BaselineKey(run_config["policy"], run_config["planner"], modes, s)
            for s in sorted({r["suite"] for r in records})]


def baseline_path(root: Path, key: BaselineKey) -> Path:
    return Path(root) / "recorded" / key.filename()


def find_baseline(root: Path, key: BaselineKey) -> Path | None:
    """The baseline for ``key``: its own file, else one of the same policy, planner and suite
    whose modes include all of the key's (the same cases, more modes), the smallest such."""
    exact = baseline_path(root, key)
    if exact.exists():
        return exact
    wider = []
    for path in (Path(root) / "recorded").glob(f"{key.policy}__{key.planner}__*__{key.suite}.json"):
        modes = path.name[len(f"{key.policy}__{key.planner}__"):-len(f"__{key.suite}.json")].split("+")
        if set(key.modes) <= set(modes):
            wider.append((len(modes), path.name, path))
    return min(wider)[2] if wider else None


def make_baseline(key: BaselineKey, records: list[dict], run_meta: dict) -> dict:
    """The baseline document for ``key`` from a run's records (that suite, those modes)."""
    chosen = {}
    for r in records:
        if r["suite"] == key.suite and r["mode"] in key.modes:
            chosen[(r["mode"], case_key(r))] = r  # a case played twice keeps its last record
    episodes = [_episode(r) for _, r in sorted(chosen.items())]
    if not episodes:
        raise BaselineError(f"run {run_meta.get('run_id')!r} has no episodes for {key}")
    return {
        "kind": "recorded",
        "config": {"policy": key.policy, "planner": key.planner, "modes": list(key.modes), "suite": key.suite,
                   "protocol": run_meta["config"]["protocol"], "policy_options": run_meta["config"].get("policy_options", {})},
        "source": {"run_id": run_meta.get("run_id"), "commit": run_meta.get("commit"),
                   "versions": run_meta.get("versions"), "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
        "episodes": episodes,
    }


def _episode(r: dict) -> dict:
    out = {k: r[k] for k in EPISODE_FIELDS}
    out["success"] = succeeded(r)
    return out


def write_baseline(path: Path, doc: dict) -> None:
    """JSON with one episode per line: a regenerated baseline diffs line by line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    head = {k: v for k, v in doc.items() if k != "episodes"}
    lines = [json.dumps(e, sort_keys=True) for e in doc["episodes"]]
    body = json.dumps(head, indent=2, sort_keys=True)[:-2]  # drop the closing "\n}"
    text = body + ',\n  "episodes": [\n    ' + ",\n    ".join(lines) + "\n  ]\n}\n"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def read_baseline(path: Path) -> dict:
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise BaselineError(f"{path}: not a baseline JSON file ({exc.msg} at line {exc.lineno})") from exc
    if doc.get("kind") != "recorded" or not isinstance(doc.get("episodes"), list):
        raise BaselineError(f"{path}: expected a recorded baseline with an 'episodes' list")
    return doc


def baseline_records(doc: dict) -> list[dict]:
    """A baseline's episodes in the record shape the statistics read."""
    suite = doc["config"]["suite"]
    return [{**e, "suite": suite} for e in doc["episodes"]]


def diff_baselines(old: dict | None, new: dict) -> dict:
    """What a regeneration changes: cases added, removed, and flipped (with the new outcome)."""
    def index(doc):
        return {} if doc is None else {(e["mode"], e["task_id"], e["init_state"], e["seed"]): e["success"]
                                       for e in doc["episodes"]}
    a, b = index(old), index(new)
    return {"added": sorted(b.keys() - a.keys()), "removed": sorted(a.keys() - b.keys()),
            "flipped": sorted((k, b[k]) for k in a.keys() & b.keys() if a[k] != b[k])}


def diff_text(path: Path, diff: dict) -> str:
    flips = ", ".join(f"{m} t{t:02d} i{i:02d} s{s} -> {'success' if ok else 'failure'}"
                      for (m, t, i, s), ok in diff["flipped"][:10])
    more = f" (+{len(diff['flipped']) - 10} more)" if len(diff["flipped"]) > 10 else ""
    return (f"{path}: {len(diff['added'])} episodes added, {len(diff['removed'])} removed, "
            f"{len(diff['flipped'])} flipped" + (f": {flips}{more}" if flips else ""))


def regenerate(path: Path, key: BaselineKey, records: list[dict], run_meta: dict) -> str:
    """Write ``key``'s baseline at ``path`` from a run; returns what changed against the old file."""
    old = read_baseline(path) if path.exists() else None
    new = make_baseline(key, records, run_meta)
    write_baseline(path, new)
    return diff_text(path, diff_baselines(old, new))


def update_from_run(run_dir: Path, root: Path = DEFAULT_DIR) -> list[str]:
    """Write (or overwrite) the baselines of a recorded run; returns one diff line per file."""
    from bridgelang.core.record import read_run

    meta, records = read_run(run_dir)
    return [regenerate(baseline_path(root, key), key, records, meta) for key in keys_of_run(records, meta["config"])]
