"""Splitting a run's cases into shards: deterministic, and balanced by task.

Shard ``i`` of ``n`` takes, of every task's cases (in case order), those at positions
``j`` with ``(j + task index) % n == i``: each shard gets an equal share (±1) of every task, so
a suite of long tasks does not land on one shard, and the rotation by task index keeps the
remainders from piling up on shard 0. The same case set always splits the same way.
"""

from __future__ import annotations

from itertools import groupby

from bridgelang.core.case import Case


def parse_shard(text: str) -> tuple[int, int]:
    """``"1/4"`` -> (1, 4); shards are numbered 0..n-1."""
    index, sep, count = str(text).partition("/")
    try:
        i, n = int(index), int(count)
    except ValueError:
        i, n = -1, 0
    if not sep or n < 1 or not 0 <= i < n:
        raise ValueError(f"--shard expects I/N with 0 <= I < N, e.g. 0/4, got {text!r}")
    return i, n


def shard_cases(cases: list[Case], index: int, count: int) -> list[Case]:
    out = []
    for t, (_, group) in enumerate(groupby(cases, key=lambda c: c.task_key)):
        out.extend(c for j, c in enumerate(group) if (j + t) % count == index)
    return out
