"""What a planner returns: the raw text, what lenient parsing made of it, and its status."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass

import numpy as np

from bridgelang.text.lenient import parse_lenient
from bridgelang.text.plan import Finding, Plan

STATUSES = ("ok", "degenerate", "error")


@dataclass(frozen=True)
class PlanResult:
    raw: str
    plan: Plan | None
    findings: tuple[Finding, ...]
    status: str  # "ok", "degenerate" (unusable text) or "error" (no text: timeout, dead server)
    latency_s: float
    planner_id: str
    config_hash: str
    degenerate: str | None = None
    error: str | None = None
    cached: bool = False

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"plan status must be one of {', '.join(STATUSES)}, got {self.status!r}")


def result_from_text(raw: str, *, planner_id: str, config_hash: str, latency_s: float) -> PlanResult:
    parsed = parse_lenient(raw)
    status = "ok" if parsed.plan is not None else "degenerate"
    return PlanResult(raw, parsed.plan, parsed.findings, status, latency_s, planner_id, config_hash,
                      degenerate=parsed.degenerate)


def error_result(reason: str, *, planner_id: str, config_hash: str, latency_s: float) -> PlanResult:
    return PlanResult("", None, (), "error", latency_s, planner_id, config_hash, error=reason)


def timed_plan(produce, *, planner_id: str, config_hash: str, errors=(Exception,)) -> PlanResult:
    """Time ``produce()`` (-> raw text) and parse what it wrote; an exception of ``errors``
    becomes an ``error`` result with its reason, so a broken model or a dead server is
    recorded and the run goes on."""
    start = time.perf_counter()
    try:
        text = produce()
    except errors as exc:
        return error_result(f"{type(exc).__name__}: {exc}", planner_id=planner_id, config_hash=config_hash,
                            latency_s=time.perf_counter() - start)
    return result_from_text(text, planner_id=planner_id, config_hash=config_hash, latency_s=time.perf_counter() - start)


def config_hash(config: dict) -> str:
    """A short stable hash of a planner's configuration (sorted JSON)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def image_hash(image: np.ndarray | None) -> str:
    if image is None:
        return "no-image"
    arr = np.ascontiguousarray(image)
    h = hashlib.sha256(f"{arr.shape}|{arr.dtype}|".encode())
    h.update(arr.tobytes())
    return h.hexdigest()[:24]
