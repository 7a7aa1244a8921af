"""What a run is, as ``run.json`` records it: ``RunMeta``, written once when the run starts.

The bench writes it (``runner.config.BenchConfig.run_meta``), ``--resume`` appends a
``Resumed`` entry, ``merge`` writes the merged run's with ``merged_from``; every reader (the
gate, baselines, replay, the report, ``compare``, ``table``) reads it through
``core.store.read_run``. Like ``EpisodeRecord.from_dict``, reading refuses a field it does not
know: a run.json written by a newer or a broken writer fails loudly instead of half-read.

``config`` is the case selection with the run's backends beside it, flat, as baselines and
reports read it; ``run_config`` is ``runner.config.RunConfig.as_record()`` (everything that
the config hash covers, and the options with defaults filled in), turned back into a
``RunConfig`` by ``RunConfig.from_record``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

META = "run.json"  # a run directory's metadata file (core.store writes and reads it)


class RunMetaError(ValueError):
    """A run.json that is not what the bench writes; the message names the field."""


@dataclass(frozen=True)
class CaseSelection:
    """run.json's ``config``: the cases a run plays and who plays them."""

    suites: tuple[str, ...]
    modes: tuple[str, ...]
    init_states: tuple[int, ...]
    seeds: tuple[int, ...]
    policy: str
    planner: str
    protocol: str
    policy_options: dict = field(default_factory=dict)
    planner_options: dict = field(default_factory=dict)
    sim: str = "stock"  # runs recorded before the other simulator paths existed played stock


@dataclass(frozen=True)
class Resumed:
    """One ``--resume`` of the run: when, at which commit, with which bench arguments."""

    at: str
    commit: str | None
    args: tuple[str, ...] = ()


@dataclass(frozen=True)
class MergedFrom:
    """One run that ``merge`` joined into this one."""

    run_id: str
    commit: str | None
    shard: str | None
    episodes: int


@dataclass(frozen=True)
class RunMeta:
    """``run.json``. Only ``run_id`` is always there: a run written by a benchmark script
    (``benchmark`` says which) has no bench configuration."""

    run_id: str
    config_hash: str | None = None  # RunConfig.hash: what baselines, resume and merge key on
    config: CaseSelection | None = None
    run_config: dict | None = None  # RunConfig.as_record()
    commit: str | None = None  # the checkout's commit, "+dirty" with uncommitted changes
    seeding: str | None = None  # the protocol's seeding rule ("per-case")
    sim: str | None = None  # the simulator path
    shard: str | None = None  # "I/N" when the run is one shard
    plan_cache: str | None = None  # the plan cache's path, None when off
    versions: dict = field(default_factory=dict)
    failure_mode_thresholds: dict = field(default_factory=dict)  # analysis.failure_modes, as labelled then
    args: tuple[str, ...] = ()  # the bench's command line
    resumed: tuple[Resumed, ...] = ()
    merged_at: str | None = None
    merged_from: tuple[MergedFrom, ...] = ()
    benchmark: dict | None = None  # a benchmark script's settings, for a run it wrote

    def to_dict(self) -> dict:
        return json_ready(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict, where: str = META) -> "RunMeta":
        if not isinstance(data, dict):
            raise RunMetaError(f"{where}: expected a JSON object, got {type(data).__name__}")
        fields = dict(data)
        if fields.get("config") is not None:
            fields["config"] = _typed(CaseSelection, fields["config"], f"{where} config")
        fields["resumed"] = tuple(_typed(Resumed, r, f"{where} resumed") for r in fields.get("resumed") or ())
        fields["merged_from"] = tuple(_typed(MergedFrom, m, f"{where} merged_from") for m in fields.get("merged_from") or ())
        return _typed(cls, fields, where)

    def require_config(self) -> tuple[str, CaseSelection]:
        """(config hash, configuration): a run the bench wrote has both; else say so."""
        if not self.config_hash or self.config is None:
            raise RunMetaError(f"run {self.run_id!r} has no config_hash or config in its run.json: recorded before runs "
                               "were keyed by configuration, or not written by the bench; rerun it")
        return self.config_hash, self.config


def _typed(cls, data: dict, where: str):
    """``cls(**data)``, refusing unknown and missing fields with their names; lists become tuples
    where the field is a tuple."""
    if not isinstance(data, dict):
        raise RunMetaError(f"{where}: expected a JSON object, got {data!r}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise RunMetaError(f"{where}: unknown fields {unknown}; expected fields of {cls.__name__}: {', '.join(known)}")
    required = [n for n, f in known.items()
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    missing = [n for n in required if n not in data]
    if missing:
        raise RunMetaError(f"{where}: missing fields {missing} of {cls.__name__}")
    values = {k: tuple(v) if isinstance(v, list) and str(known[k].type).startswith("tuple") else v for k, v in data.items()}
    return cls(**values)


def json_ready(value):
    """JSON's shape of a dataclass dict: tuples as lists, all the way down."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    return value


def record_differences(old: dict, new: dict) -> list[str]:
    """``field: old -> new`` for every field of two recorded run configurations that differs."""
    return [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
