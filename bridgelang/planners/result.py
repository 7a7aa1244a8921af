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
class Completion:
    """A backend's reply with what a chat server reports about it."""

    text: str
    finish_reason: str | None = None  # "stop", or "length" when generation hit max_tokens
    prompt_tokens: int | None = None
    completion_tokens: int | None = None

    @property
    def usage(self) -> dict | None:
        if self.prompt_tokens is None or self.completion_tokens is None:
            return None
        return {"prompt_tokens": self.prompt_tokens, "completion_tokens": self.completion_tokens,
                "total_tokens": self.prompt_tokens + self.completion_tokens}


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
    finish_reason: str | None = None  # the server's, where a chat server wrote the text
    usage: dict | None = None  # prompt, completion and total tokens, where the backend counts them

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"plan status must be one of {', '.join(STATUSES)}, got {self.status!r}")


def result_from_text(raw: str, *, planner_id: str, config_hash: str, latency_s: float,
                     finish_reason: str | None = None, usage: dict | None = None) -> PlanResult:
    """Parse what a planner wrote. A reply the server cut at max_tokens (``finish_reason ==
    "length"``) is a truncated plan even when what it holds parses."""
    parsed = parse_lenient(raw)
    findings, plan, degenerate = parsed.findings, parsed.plan, parsed.degenerate
    if finish_reason == "length":
        findings += (Finding("MAX_TOKENS", "the server stopped at max_tokens (finish_reason 'length')"),)
        plan, degenerate = None, "repetition" if degenerate == "repetition" else "truncation"  # a loop runs to the limit too
    status = "ok" if plan is not None else "degenerate"
    return PlanResult(raw, plan, findings, status, latency_s, planner_id, config_hash, degenerate=degenerate,
                      finish_reason=finish_reason, usage=usage)


def error_result(reason: str, *, planner_id: str, config_hash: str, latency_s: float) -> PlanResult:
    return PlanResult("", None, (), "error", latency_s, planner_id, config_hash, error=reason)


def timed_plan(produce, *, planner_id: str, config_hash: str, errors=(Exception,)) -> PlanResult:
    """Time ``produce()`` (-> raw text, or a ``Completion``) and parse what it wrote; an exception of ``errors``
    becomes an ``error`` result with its reason, so a broken model or a dead server is
    recorded and the run goes on."""
    start = time.perf_counter()
    try:
        out = produce()
    except errors as exc:
        return error_result(f"{type(exc).__name__}: {exc}", planner_id=planner_id, config_hash=config_hash,
                            latency_s=time.perf_counter() - start)
    reply = out if isinstance(out, Completion) else Completion(out)
    return result_from_text(reply.text, planner_id=planner_id, config_hash=config_hash,
                            latency_s=time.perf_counter() - start, finish_reason=reply.finish_reason, usage=reply.usage)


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
