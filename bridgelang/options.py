"""Typed backend options: every policy and planner declares a frozen dataclass of its options.

Options arrive as strings (``--policy-option replan=3``) or as Python values (a test, a
script). ``coerce`` turns either into the backend's options object by each field's type, and
refuses what does not fit with the backend's name, the key, the value and what was expected
(an unknown key with did-you-mean). Every backend parses its options here, so ``1``, ``true``,
``yes`` and ``on`` mean the same everywhere.

Two readings of a coerced object:
- ``filled(options)``: every field, defaults included: what run.json records;
- ``identity(options)``: only what makes two runs' episodes differ, spelled as the command
  line spells it: fields at their default are left out (so ``replan=6`` spelled out hashes as
  leaving it out), and so are transport-only fields (``option(transport=True)``: an address, a
  timeout, a retry count), which change how a model is reached, not what it does.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from dataclasses import MISSING, field
from typing import Any, Mapping

TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off")
NONE = ("", "none", "null")


class OptionError(ValueError):
    """An option that does not fit its backend; the message says which and what was expected."""


def option(default: Any = MISSING, *, transport: bool = False, help: str = ""):  # noqa: A002 - as argparse spells it
    """A field of an options dataclass. ``transport``: how the backend is reached, not what it
    does (left out of the config hash). A tuple default is fine: options are frozen."""
    return field(default=default, metadata={"transport": transport, "help": help})


def fields_of(cls) -> list[dataclasses.Field]:
    return list(dataclasses.fields(cls))


def coerce(cls, given: Mapping[str, Any] | None, owner: str):
    """``cls`` built from ``given``: strings parsed by field type, unknown keys refused."""
    given = dict(given or {})
    known = {f.name: f for f in fields_of(cls)}
    for key in given:
        if key not in known:
            raise OptionError(unknown_key_message(owner, key, list(known)))
    missing = [n for n, f in known.items() if n not in given and f.default is MISSING and f.default_factory is MISSING]
    if missing:
        raise OptionError(f"{owner} needs option {', '.join(missing)} (--{_flag_kind(owner)}-option "
                          f"{missing[0]}=...)")
    values = {key: coerce_one(cls, key, value, owner) for key, value in given.items()}
    try:
        return cls(**values)
    except OptionError:
        raise
    except (ValueError, TypeError) as exc:
        raise OptionError(f"{owner}: {exc}") from None


def coerce_one(cls, key: str, value, owner: str):
    """One option's value parsed by its field's type; an unknown key is refused with did-you-mean
    (what ``coerce`` checks of each key, for a caller that reports every bad option at once)."""
    if key not in {f.name for f in fields_of(cls)}:
        raise OptionError(unknown_key_message(owner, key, [f.name for f in fields_of(cls)]))
    return parse_value(typing.get_type_hints(cls)[key], value, f"{owner} option {key}")


def unknown_key_message(owner: str, key: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" did you mean {close[0]!r}?" if close else ""
    listing = ", ".join(valid) if valid else "none (it takes no options)"
    return f"unknown {owner} option {key!r};{hint} its options: {listing}"


def _flag_kind(owner: str) -> str:
    return "planner" if owner.startswith("planner") else "policy"


def parse_value(kind, value, what: str):
    """``value`` as ``kind`` (str, int, float, bool, tuple[str, ...], or X | None)."""
    args = typing.get_args(kind)
    if type(None) in args:  # Optional[X]
        if value is None or (isinstance(value, str) and value.strip().lower() in NONE):
            return None
        kind = next(a for a in args if a is not type(None))
    if kind is bool:
        return _bool(value, what)
    if kind is int:
        return _number(int, value, what, "an integer")
    if kind is float:
        return float(_number(float, value, what, "a number"))
    if typing.get_origin(kind) is tuple:
        return _words(value, what)
    if kind is str:
        if not isinstance(value, str):
            raise OptionError(f"{what}: expected text, got {value!r}")
        return value
    raise OptionError(f"{what}: options of type {kind!r} cannot be given")  # a backend declared an unparseable type


def _bool(value, what: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in TRUE:
        return True
    if text in FALSE:
        return False
    raise OptionError(f"{what}: expected true or false ({'/'.join(TRUE)} or {'/'.join(FALSE)}), got {value!r}")


def _number(cast, value, what: str, expected: str):
    if isinstance(value, bool):
        raise OptionError(f"{what}: expected {expected}, got {value!r}")
    if cast is int and isinstance(value, float):
        raise OptionError(f"{what}: expected {expected}, got {value!r}")
    if isinstance(value, (int, float)):
        return cast(value)
    try:
        return cast(str(value).strip())
    except ValueError:
        raise OptionError(f"{what}: expected {expected}, got {value!r}") from None


def _words(value, what: str) -> tuple[str, ...]:
    if isinstance(value, str):
        return tuple(w.strip() for w in value.split(",") if w.strip())
    if isinstance(value, (list, tuple)) and all(isinstance(w, str) for w in value):
        return tuple(value)
    raise OptionError(f"{what}: expected comma-separated words, got {value!r}")


def filled(options) -> dict:
    """Every field with its value, defaults filled in (JSON-ready: tuples as lists)."""
    return {f.name: _json(getattr(options, f.name)) for f in fields_of(options)}


def identity(options, *, served: bool = False) -> dict[str, str]:
    """The fields that change what the backend does and are not at their default, each spelled
    as the command line spells it (``spelled``): the part of the config hash options make.

    A client whose options class names an ``ADDRESS`` (the url, or host and port) reaches a
    model it cannot see: when the server did not say what it hosts (``served``) and no
    ``model`` option names it, the address is all that tells two models apart, so it stays in."""
    out = {}
    for f in fields_of(options):
        value = getattr(options, f.name)
        if f.metadata.get("transport") or (f.default is not MISSING and value == f.default):
            continue
        out[f.name] = spelled(value)
    address = getattr(type(options), "ADDRESS", ())
    if address and not served and not getattr(options, "model", ""):
        out.update({name: spelled(getattr(options, name)) for name in address})
    return out


def transport_fields(cls) -> list[str]:
    return [f.name for f in fields_of(cls) if f.metadata.get("transport")]


def spelled(value) -> str:
    """A value as ``--policy-option KEY=VALUE`` would give it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return ",".join(str(v) for v in value)
    return "" if value is None else str(value)


def _json(value):
    return list(value) if isinstance(value, tuple) else value


@dataclasses.dataclass(frozen=True)
class NoOptions:
    """A backend that takes no options."""
