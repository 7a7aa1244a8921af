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
    """``"1/4"`` -> (1, 4); shards are numbered 0..n-1 (``"4/4"`` is refused, naming ``3/4``)."""
    index, _, count = str(text).partition("/")
    try:
        i, n = int(index), int(count)
    except ValueError:
        raise ValueError(f"--shard expects I/N, shard I of N numbered from 0 (0/4 is the first of four), "
                         f"got {text!r}") from None
    if n < 1:
        raise ValueError(f"--shard {text}: expected N, the number of shards, of at least 1, got {n}")
    if not 0 <= i < n:
        hint = f"; did you mean {n - 1}/{n}? (the last of {n})" if i == n else ""
        raise ValueError(f"--shard {text}: shards are 0-based, so I must be 0..{n - 1} for {n} shards "
                         f"({_listing(n)}), got I = {i}{hint}")
    return i, n


def _listing(n: int) -> str:
    names = [f"{i}/{n}" for i in range(n)]
    return " or ".join(names) if n <= 3 else f"{names[0]}, {names[1]}, ..., {names[-1]}"


def shard_cases(cases: list[Case], index: int, count: int) -> list[Case]:
    out = []
    for t, (_, group) in enumerate(groupby(cases, key=lambda c: c.task_key)):
        out.extend(c for j, c in enumerate(group) if (j + t) % count == index)
    return out
