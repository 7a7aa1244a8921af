"""Compact runs: the episodes of one policy configuration's bench runs, kept in the repository.

A bench run (``reports/<run-id>``) is not committed; what a committed table is computed from is.
A compact run (``<dir>/<label>.json``, a recorded baseline's one-episode-per-line layout) keeps,
per episode, the fields its table reads, and per source run its id, commit, config hash, episode
count and versions. Both the language table (``analysis.language``) and the delivery summary
(``analysis.delivery_summary``) are computed from these files only, and tests recompute their
committed summaries from them.

A compact run can be extended: a source may be a compact run written before, so a configuration's
runs can be played over several sessions. A source may also be a recorded baseline
(``baselines/recorded/*.json``, one suite's episodes of one run): the policy's and planner's kinds,
which a baseline does not keep, are read from their registered classes. A case recorded twice
must agree (outcome and trajectory hash), and all sources must share one config hash and one CPU
class: a trajectory replays only on its own class, so runs of two classes are refused rather
than paired.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from bridgelang.analysis.baselines import baseline_records, write_baseline
from bridgelang.core.cpu import UNKNOWN
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.store import read_run
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES

KEY = ("suite", "task_id", "init_state", "seed", "mode")
LABELS = ("policy", "policy_kind", "planner", "planner_kind")


class CompactRunError(ValueError):
    pass


def record_compact(sources: list[Path], *, kind: str, label: str, fields: tuple[str, ...], head: dict,
                   out_dir: Path) -> Path:
    """Write ``out_dir/<label>.json`` of ``kind`` from bench runs and compact runs of one
    configuration; ``head`` adds the kind's own fields to the file's head."""
    seen_sources, episodes, kinds = [], {}, set()
    for source in map(Path, sources):
        if source.is_file():
            doc = _read_json(source)
            if doc.get("kind") != "recorded":
                _check_kind(doc, kind, source)
                seen_sources.extend(doc["sources"])
                kinds.add(tuple(doc[k] for k in LABELS))
                for e in doc["episodes"]:
                    _keep(episodes, e, source)
                continue
            seen, records = _recorded(doc, source.name)
        else:
            meta, records = read_run(source)
            seen = {"run_id": meta.run_id, "commit": meta.commit, "config_hash": meta.config_hash,
                    "episodes": len(records), "versions": meta.versions}
        seen_sources.append(seen)
        for r in records:
            kinds.add(tuple(getattr(r, k) for k in LABELS))
            _keep(episodes, {**{k: _plain(getattr(r, k)) for k in fields}, "success": r.succeeded}, source)
    if len(kinds) != 1:
        raise CompactRunError(f"the runs of one label must have one policy and planner; got {sorted(kinds)}")
    hashes = sorted({s["config_hash"] for s in seen_sources})
    if len(hashes) != 1:
        raise CompactRunError(f"the runs of one label must share a config hash; got {hashes}")
    classes = sorted({str((s.get("versions") or {}).get("cpu_class", UNKNOWN)) for s in seen_sources})
    if len(classes) != 1:  # a replay on another class flips cases by rounding alone
        raise CompactRunError(f"the runs of one label must come from one CPU class (trajectories replay only on "
                              f"their own); got {', '.join(classes)}")
    labels, = kinds
    doc = {"kind": kind, "label": label, **dict(zip(LABELS, labels)), **head, "config_hash": hashes[0],
           "sources": _unique(seen_sources), "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    path = Path(out_dir) / f"{label}.json"
    write_baseline(path, {**doc, "episodes": [episodes[k] for k in sorted(episodes)]})
    return path


def read_compact(runs_dir: Path, kind: str, command: str) -> dict[str, tuple[dict, list[EpisodeRecord]]]:
    """label -> (the file's head, its episodes as records); ``command`` is what writes them."""
    out = {}
    for path in sorted(Path(runs_dir).glob("*.json")):
        doc = json.loads(path.read_text())
        if doc.get("kind") != kind:
            raise CompactRunError(f"{path}: expected kind {kind!r}, got {doc.get('kind')!r}")
        head = {k: v for k, v in doc.items() if k != "episodes"}
        labels = {k: head[k] for k in LABELS}
        out[doc["label"]] = (head, [EpisodeRecord.from_dict({**e, **labels}) for e in doc["episodes"]])
    if not out:
        raise CompactRunError(f"no {kind} in {runs_dir}: write them with `{command}`")
    return out


def _plain(value):
    return dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value


def _recorded(doc: dict, name: str) -> tuple[dict, list[EpisodeRecord]]:
    """A recorded baseline (file ``name``) as one source and its episodes, labelled with the kinds of
    its policy and planner (a baseline keeps their names; the kinds are their registered classes' own)."""
    config, source = doc["config"], doc.get("source") or {}
    labels = {"policy": config["policy"], "policy_kind": _registered_kind("policy", config["policy"]),
              "planner": config["planner"], "planner_kind": _registered_kind("planner", config["planner"])}
    records = [dataclasses.replace(r, **labels) for r in baseline_records(doc)]
    seen = {"run_id": source.get("run_id"), "commit": source.get("commit"), "config_hash": config["config_hash"],
            "episodes": len(records), "versions": source.get("versions") or {}, "baseline": name}
    return seen, records


def _registered_kind(role: str, name: str) -> str:
    registry = POLICIES if role == "policy" else PLANNERS
    info = getattr(registry.factory(name), "info", None)
    if info is None or not isinstance(getattr(info, "kind", None), str):
        raise CompactRunError(f"the {role} {name!r} has no kind of its own class; "
                              "record its bench runs instead of a baseline")
    return info.kind


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CompactRunError(f"{path}: expected a run directory or a compact run (.json): {e}") from None
    return doc if isinstance(doc, dict) else {"kind": type(doc).__name__}


def _check_kind(doc: dict, kind: str, path: Path) -> None:
    if doc.get("kind") != kind:
        raise CompactRunError(f"{path}: expected a run directory or a compact run of kind {kind!r}, "
                              f"got kind {doc.get('kind')!r}")


def _keep(episodes: dict, episode: dict, source: Path) -> None:
    key = tuple(episode[k] for k in KEY)
    seen = episodes.get(key)
    if seen is not None and (seen["success"], seen["trajectory_hash"]) != (episode["success"], episode["trajectory_hash"]):
        raise CompactRunError(f"{source}: the case {key} is recorded twice with different outcomes "
                              f"(success {seen['success']} hash {seen['trajectory_hash']} against "
                              f"{episode['success']} hash {episode['trajectory_hash']}): another CPU class or configuration")
    episodes[key] = episode


def _unique(sources: list[dict]) -> list[dict]:
    """Each source once; a run recorded before and again after it was resumed (one run id: the
    bench refuses a used id but to --resume it) is kept as its fuller record."""
    out: dict[tuple, dict] = {}
    for s in sources:
        key = (s["run_id"], s["commit"], s.get("baseline"))
        if key not in out or s["episodes"] > out[key]["episodes"]:
            out[key] = s
    return list(out.values())
