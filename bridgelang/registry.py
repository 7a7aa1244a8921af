"""Name -> backend registries with lazy "module:attr" targets.

Backends are chosen by name (``--policy scripted``); the module that implements one is
imported only when it is built, so listing names never drags in MuJoCo or torch.
"""

from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass, field
from typing import Any, Callable


class UnknownNameError(ValueError):
    """A name that is not registered; the message lists the valid ones."""


def unknown_name_message(kind: str, name: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(name, valid, n=1)
    hint = f" did you mean {close[0]!r}?" if close else ""
    return f"unknown {kind} {name!r};{hint} available: {', '.join(sorted(valid))}"


def check_name(kind: str, name: str, valid: list[str]) -> str:
    if name not in valid:
        raise UnknownNameError(unknown_name_message(kind, name, valid))
    return name


@dataclass
class Registry:
    """Maps names to factories given as callables or lazy ``"package.module:attr"`` strings."""

    kind: str
    _targets: dict[str, str | Callable[..., Any]] = field(default_factory=dict)

    def register(self, name: str, target: str | Callable[..., Any]) -> None:
        if name in self._targets:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self._targets[name] = target

    def names(self) -> list[str]:
        return sorted(self._targets)

    def check(self, name: str) -> str:
        return check_name(self.kind, name, self.names())

    def factory(self, name: str) -> Callable[..., Any]:
        target = self._targets[self.check(name)]
        if callable(target):
            return target
        module_name, _, attr = target.partition(":")
        return getattr(importlib.import_module(module_name), attr)

    def build(self, name: str, **options: Any) -> Any:
        return self.factory(name)(**options)
