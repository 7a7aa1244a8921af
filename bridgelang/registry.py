"""Name -> backend registries with lazy "module:attr" targets and typed options.

Backends are chosen by name (``--policy scripted``); the module that implements one is
imported only when it is needed, so listing names never drags in MuJoCo or torch (a backend
module imports its heavy packages inside the functions that use them). Every backend class has
``Options``, a frozen dataclass of its options (``bridgelang.options``): ``options(name, given)``
coerces and checks them before anything is built, and ``build`` builds with them.
"""

from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

from bridgelang import options as opts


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

    def options_class(self, name: str) -> type:
        return getattr(self.factory(name), "Options", opts.NoOptions)

    def options(self, name: str, given: dict | None = None):
        """``name``'s options object from ``given`` (strings or values); an unknown key or a value
        of the wrong type is an ``OptionError`` naming the backend, the key and the value."""
        return opts.coerce(self.options_class(name), given, f"{self.kind} {name!r}")

    def build(self, name: str, **options: Any) -> Any:
        checked = self.options(name, options)
        return self.factory(name)(**opts.filled(checked))
