"""Fusion: what instruction the policy receives for a task and a plan, by mode name."""

from __future__ import annotations

from bridgelang.registry import check_name

MODES = ("none",)


def check_modes(spec: str) -> tuple[str, ...]:
    """Parse ``"a,b"`` or ``"all"`` into mode names, rejecting unknown ones."""
    names = list(MODES) if spec.strip() == "all" else [m.strip() for m in spec.split(",") if m.strip()]
    if not names:
        raise ValueError(f"no fusion mode given in {spec!r}; available: {', '.join(MODES)}")
    return tuple(check_name("fusion mode", m, list(MODES)) for m in names)


def fuse(task: str, mode: str, plan=None) -> str:
    check_name("fusion mode", mode, list(MODES))
    return task
