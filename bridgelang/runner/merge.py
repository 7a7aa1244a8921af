"""Joining shards or partial runs of one configuration into one run.

Runs are merged only when they share a config hash. A case recorded in several runs is kept
once when its outcomes agree, and the merge is refused when they do not: a deterministic case
cannot have two outcomes, and a stochastic policy's disagreement must not be settled silently.

The merged records are written to a temporary file beside ``episodes.jsonl`` and renamed into
place last, after ``run.json``: a merge killed half-way leaves no ``episodes.jsonl`` (the
directory does not hold a run), so running the same merge again completes it.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from bridgelang.core.errors import StoreError
from bridgelang.core.run import MergedFrom, RunMeta
from bridgelang.core.store import RECORDS, read_run, write_atomic, write_meta


class MergeError(ValueError):
    pass


def merge_runs(run_dirs: list[Path], out_dir: Path) -> tuple[RunMeta, int]:
    """Write the merged run into ``out_dir``; returns its run.json and its number of records."""
    if not run_dirs:
        raise MergeError("nothing to merge: give at least one run directory")
    out_dir = Path(out_dir)
    if (out_dir / RECORDS).exists():
        raise MergeError(f"{out_dir} already holds a run; merge into a new directory")
    runs = [(Path(d), *read_run(d)) for d in run_dirs]
    hashes = {meta.config_hash for _, meta, _ in runs}
    if len(hashes) != 1 or None in hashes:
        listing = ", ".join(f"{d.name}: {meta.config_hash}" for d, meta, _ in runs)
        raise MergeError(f"runs of different configurations cannot be merged ({listing})")
    merged, source = {}, {}
    for d, _, records in runs:
        for r in records:
            kept = merged.get(r.case_id)
            if kept is not None and kept.outcome != r.outcome:
                raise MergeError(f"case {r.case_id} has different outcomes: {kept.outcome} in {source[r.case_id]}, "
                                 f"{r.outcome} in {d}")
            merged.setdefault(r.case_id, r)
            source.setdefault(r.case_id, d)
    first = runs[0][1]
    meta = dataclasses.replace(first, run_id=out_dir.name, shard=None, merged_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                               merged_from=tuple(MergedFrom(m.run_id, m.commit, m.shard, len(rs)) for _, m, rs in runs))
    records = sorted(merged.values(), key=lambda r: r.case)
    try:
        write_atomic(out_dir / RECORDS, (r.to_json() for r in records), before_rename=lambda: write_meta(out_dir, meta))
    except StoreError as exc:
        raise StoreError(f"{exc}; nothing was merged ({out_dir} holds no run) and the runs merged from are untouched") \
            from exc
    return meta, len(merged)
