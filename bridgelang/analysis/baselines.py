"""Baselines: the paper's published tables, and our recorded per-episode baselines.

Published tables (``baselines/published/``) are the paper's numbers with their source. They
are shown beside ours and never gated.

A recorded baseline is one configuration's per-episode outcomes, so that a later run can be
paired with it case by case. Its file is named for people and keyed by the run's config hash
(``baselines/recorded/<policy>__<planner>__<modes>__<suite>__<config hash>.json``): two
checkpoints of one policy, or two model paths of one planner, never share a baseline. It is
written one episode per line so that an update reads as a reviewable diff, and only by an
explicit ``--force-regen`` (which then fails the run, so a regeneration is never a green run by
accident) or ``bridgelang baseline update RUN``; when the gate finds no baseline it writes one
and fails the run, so a baseline never appears silently.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from bridgelang import options as opts
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.run import RunMeta, RunMetaError
from bridgelang.core.store import read_run
from bridgelang.policies import POLICIES

DEFAULT_DIR = Path("baselines")
PUBLISHED_FILE = "published/plug-and-think-tables.json"
EPISODE_FIELDS = ("task_id", "init_state", "seed", "mode", "success", "status", "steps", "trajectory_hash")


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
    """The configuration a recorded baseline belongs to: a readable name and the config hash."""

    policy: str
    planner: str
    modes: tuple[str, ...]
    suite: str
    config_hash: str

    @property
    def name(self) -> str:
        return f"{self.policy}__{self.planner}__{'+'.join(self.modes)}__{self.suite}"

    def filename(self) -> str:
        return f"{self.name}__{self.config_hash}.json"


def keys_of_run(records: list[EpisodeRecord], meta: RunMeta) -> list[BaselineKey]:
    """One key per suite that the run played: its policy, planner, configured modes and hash."""
    return keys_of_suites(meta, sorted({r.suite for r in records}))


def keys_of_suites(meta: RunMeta, suites) -> list[BaselineKey]:
    try:
        digest, config = meta.require_config()
    except RunMetaError as exc:
        raise BaselineError(str(exc)) from None
    return [BaselineKey(config.policy, config.planner, tuple(config.modes), s, digest) for s in suites]


def recorded_outcomes(root: Path, meta: RunMeta, suites, against: str | None = None) -> dict[str, bool]:
    """Case id -> success of the baseline episodes the gate pairs with a run of ``meta``'s
    configuration on ``suites`` (before it is played: ``pytest bench --gate --sequential``);
    a suite without a baseline adds nothing."""
    out = {}
    for key in keys_of_suites(meta, suites):
        path = find_baseline(root, key, against)
        if path is not None:
            out.update({r.case_id: r.succeeded for r in baseline_records(read_baseline(path))})
    return out


def baseline_path(root: Path, key: BaselineKey) -> Path:
    return Path(root) / "recorded" / key.filename()


def _parse_name(path: Path) -> tuple[str, str, tuple[str, ...], str, str | None] | None:
    """(policy, planner, modes, suite, hash or None for a file named before hashes)."""
    parts = path.stem.split("__")
    if len(parts) == 5:
        return parts[0], parts[1], tuple(parts[2].split("+")), parts[3], parts[4]
    if len(parts) == 4:
        return parts[0], parts[1], tuple(parts[2].split("+")), parts[3], None
    return None


def recorded_config_hashes(root: Path) -> list[str]:
    """The config hashes ``root/recorded`` holds baselines of (what ``--gate-against`` may name)."""
    parsed = (_parse_name(p) for p in (Path(root) / "recorded").glob("*.json"))
    return sorted({p[4] for p in parsed if p and p[4]})


def find_baseline(root: Path, key: BaselineKey, against: str | None = None) -> Path | None:
    """The baseline for ``key`` (or for config hash ``against``): its own file, else one of the
    same configuration and suite whose modes include all of the key's, the smallest such."""
    digest = against or key.config_hash
    exact = Path(root) / "recorded" / f"{key.name}__{digest}.json"
    if exact.exists():
        return exact
    wider = []
    for path in (Path(root) / "recorded").glob(f"*__{key.suite}__{digest}.json"):
        parsed = _parse_name(path)
        if parsed and (against or parsed[:2] == (key.policy, key.planner)) and set(key.modes) <= set(parsed[2]):
            wider.append((len(parsed[2]), path.name, path))
    return min(wider)[2] if wider else None


def predecessors(root: Path, key: BaselineKey, policy_options: dict | None = None) -> list[Path]:
    """Baselines of the same readable name under another config hash (or none): what a new
    protocol, simulator version or planner option set supersedes. Given the new run's
    ``policy_options``, a baseline whose policy options differ is left out: another checkpoint of
    the same policy is a configuration beside this one, not one it supersedes."""
    same_name = sorted(p for p in (Path(root) / "recorded").glob(f"{key.name}*.json")
                       if p.name != key.filename()
                       and (_parse_name(p) or (None,) * 4)[:4] == (key.policy, key.planner, key.modes, key.suite))
    if policy_options is None:
        return same_name
    wanted = _filled_policy_options(key.policy, policy_options)
    return [p for p in same_name
            if _filled_policy_options(key.policy, read_baseline(p)["config"].get("policy_options") or {}) == wanted]


def _filled_policy_options(policy: str, given: dict) -> dict:
    """Options as a run config stores them (every default filled in): older baselines kept only
    the options given."""
    try:
        return opts.filled(POLICIES.options(policy, given))
    except (ValueError, TypeError):  # an option this code no longer has: compared as written
        return dict(given)


def make_baseline(key: BaselineKey, records: list[EpisodeRecord], run_meta: RunMeta) -> dict:
    """The baseline document for ``key`` from a run's records (that suite, those modes)."""
    chosen = {}
    for r in records:
        if r.suite == key.suite and r.mode in key.modes:
            chosen[(r.mode, r.pair_key)] = r  # a case played twice keeps its last record
    episodes = [_episode(r) for _, r in sorted(chosen.items())]
    if not episodes:
        raise BaselineError(f"run {run_meta.run_id!r} has no episodes for {key}")
    _, config = run_meta.require_config()
    return {
        "kind": "recorded",
        "config": {"policy": key.policy, "planner": key.planner, "modes": list(key.modes), "suite": key.suite,
                   "protocol": config.protocol, "policy_options": config.policy_options,
                   "planner_options": config.planner_options, "config_hash": key.config_hash,
                   "run": run_meta.run_config},
        "source": {"run_id": run_meta.run_id, "commit": run_meta.commit,
                   "versions": run_meta.versions, "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
        "episodes": episodes,
    }


def _episode(r: EpisodeRecord) -> dict:
    out = {k: getattr(r, k) for k in EPISODE_FIELDS}
    out["success"] = r.succeeded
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


def baseline_records(doc: dict) -> list[EpisodeRecord]:
    """A baseline's episodes as records (the fields a baseline keeps, and the versions of the run
    it was written from, its CPU class among them; the rest default)."""
    suite = doc["config"]["suite"]
    recorded = dict((doc.get("source") or {}).get("versions") or {})
    return [EpisodeRecord.from_dict({**e, "suite": suite, "versions": recorded}) for e in doc["episodes"]]


def diff_baselines(old: dict | None, new: dict) -> dict:
    """What a regeneration changes: cases added, removed, flipped (with the new outcome), and
    cases whose outcome held but whose trajectory changed."""
    def index(doc):
        return {} if doc is None else {(e["mode"], e["task_id"], e["init_state"], e["seed"]): e for e in doc["episodes"]}
    a, b = index(old), index(new)
    shared = a.keys() & b.keys()
    return {"added": sorted(b.keys() - a.keys()), "removed": sorted(a.keys() - b.keys()),
            "flipped": sorted((k, b[k]["success"]) for k in shared if a[k]["success"] != b[k]["success"]),
            "retraced": sorted(k for k in shared if a[k]["success"] == b[k]["success"]
                               and a[k].get("trajectory_hash") and b[k].get("trajectory_hash")
                               and a[k]["trajectory_hash"] != b[k]["trajectory_hash"]),
            "unhashed": sum(1 for k in shared if not a[k].get("trajectory_hash"))}


def diff_text(path: Path, diff: dict, old_path: Path | None = None) -> str:
    flips = ", ".join(f"{m} t{t:02d} i{i:02d} s{s} -> {'success' if ok else 'failure'}"
                      for (m, t, i, s), ok in diff["flipped"][:10])
    more = f" (+{len(diff['flipped']) - 10} more)" if len(diff["flipped"]) > 10 else ""
    against = f" (against {old_path.name})" if old_path is not None and old_path != path else ""
    return (f"{path}{against}: {len(diff['added'])} episodes added, {len(diff['removed'])} removed, "
            f"{len(diff['flipped'])} flipped, {len(diff['retraced'])} same outcome on another trajectory"
            + (f" ({diff['unhashed']} old episodes had no trajectory hash to compare)" if diff.get("unhashed") else "")
            + (f"; flipped: {flips}{more}" if flips else ""))


def regenerate(path: Path, key: BaselineKey, records: list[EpisodeRecord], run_meta: RunMeta,
               previous: Path | None = None) -> str:
    """Write ``key``'s baseline at ``path`` from a run; returns what changed against the file it
    replaces (``path`` itself, else ``previous``)."""
    old_path = path if path.exists() else previous
    old = read_baseline(old_path) if old_path is not None else None
    new = make_baseline(key, records, run_meta)
    write_baseline(path, new)
    return diff_text(path, diff_baselines(old, new), old_path)


def update_from_run(run_dir: Path, root: Path = DEFAULT_DIR, replace: bool = False) -> list[str]:
    """Write (or overwrite) the baselines of a recorded run; one diff line per file, against the
    file of the same name and hash, else its predecessor under another hash, which ``replace``
    deletes."""
    meta, records = read_run(run_dir)
    _, config = meta.require_config()
    lines = []
    for key in keys_of_run(records, meta):
        path, older = baseline_path(root, key), predecessors(root, key, config.policy_options)
        lines.append(regenerate(path, key, records, meta, older[-1] if older else None))
        for p in older:
            if replace:
                p.unlink()
                lines.append(f"removed superseded baseline {p}")
            else:
                lines.append(f"superseded by this configuration: {p} (remove it with --replace)")
    return lines
