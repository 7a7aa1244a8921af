"""The bench's options, every one checked before anything is built, collected or played.

``problems(values)`` takes the options as ``pytest bench`` parsed them (flag -> value) and
returns one line per bad option: the flag, the value given, what was expected and, for a name
(a suite, a mode, a backend, an option key, a run id, a config hash), the closest valid one.
The bench turns them into one usage error (exit status 4) at configure time, so a bad value
never surfaces as a collection error, and never after some episodes were played. Checks that
need LIBERO's tables (how many init states a suite's tasks have) run only once the cheap ones
passed (``init_state_problems``).
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from bridgelang import options as opts
from bridgelang.core.run import META
from bridgelang.envs.kept_reset import check_reset
from bridgelang.envs.shading import check_shading
from bridgelang.envs.protocol import check_sim, get_protocol
from bridgelang.envs.suites import N_INIT_STATES, check_suite
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES
from bridgelang.registry import check_name, unknown_name_message
from bridgelang.runner.shards import parse_shard
from bridgelang.text.fuse import check_modes

RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
CONFIG_HASH = re.compile(r"[0-9a-f]{12}")
VIDEO_CHOICES = ("none", "failures", "all")
# the options ``problems`` reads (pytest's own --strict and the --sequential ones are checked elsewhere)
FLAGS = ("--suites", "--modes", "--policy", "--planner", "--policy-option", "--planner-option", "--protocol", "--sim",
         "--reset", "--shading", "--episodes", "--init-states", "--seeds", "--shard", "--video", "--plan-cache",
         "--reports-dir", "--baselines-dir", "--run-id", "--resume", "--gate-against")


def problems(values: Mapping[str, object], recorded_hashes: Callable[[Path], list[str]] = lambda root: []) -> list[str]:
    """Every bad option among ``values`` (flag -> value, as pytest parsed them), one line each.
    ``recorded_hashes(baselines_dir)``: the config hashes of its recorded baselines (``--gate-against``)."""
    v = dict(values)
    out = []
    out += _names("--suites", v.get("--suites"), check_suite, "suites")
    out += _one("--modes", v.get("--modes"), check_modes)
    for flag, registry in (("--policy", POLICIES), ("--planner", PLANNERS)):
        out += _one(flag, v.get(flag), registry.check)
    out += _backend_options("--policy", v.get("--policy"), v.get("--policy-option"), POLICIES)
    out += _backend_options("--planner", v.get("--planner"), v.get("--planner-option"), PLANNERS)
    out += _one("--protocol", v.get("--protocol"), get_protocol)
    out += _one("--sim", v.get("--sim"), check_sim)
    out += _one("--reset", v.get("--reset"), check_reset)
    out += _one("--shading", v.get("--shading"), check_shading)
    out += _init_states(v.get("--episodes"), v.get("--init-states"))
    out += _one("--seeds", v.get("--seeds"), lambda text: _integers(text, "seeds", 0))
    out += _one("--shard", v.get("--shard"), parse_shard, skip_none=True)
    out += _one("--video", v.get("--video"), lambda x: check_name("--video setting", x, list(VIDEO_CHOICES)))
    out += _one("--plan-cache", v.get("--plan-cache"), _plan_cache)
    for flag in ("--reports-dir", "--baselines-dir"):
        out += _one(flag, v.get(flag), _directory, skip_none=True)
    out += _runs(v.get("--run-id"), v.get("--resume"), Path(str(v.get("--reports-dir") or "reports")))
    baselines = Path(str(v.get("--baselines-dir") or "baselines"))
    out += _one("--gate-against", v.get("--gate-against"), lambda h: _config_hash(h, baselines, recorded_hashes),
                skip_none=True)
    return out


def init_state_problems(suites: Iterable[str], init_states: tuple[int, ...], n_init_states: Callable[[str], int],
                        by_episodes: bool) -> list[str]:
    """The init states asked for that a suite's tasks do not have (some LIBERO-PRO suites have
    10 per task, LIBERO's own 50)."""
    out = []
    for suite in suites:
        n, top = n_init_states(suite), max(init_states)
        if top < n:
            continue
        if by_episodes:
            out.append(f"--episodes {top + 1}: {suite} has {n} init states per task (0..{n - 1}); "
                       f"expected --episodes {n} or fewer")
        else:
            out.append(f"--init-states {','.join(map(str, init_states))}: {suite} has {n} init states per task; "
                       f"expected init states in 0..{n - 1}, got {top}")
    return out


def _shown(value) -> str:
    return shlex.quote(str(value))


def _one(flag: str, value, check: Callable, skip_none: bool = False) -> list[str]:
    """``check(value)``'s ValueError as one line naming the flag and the value."""
    if value is None and skip_none:
        return []
    try:
        check(value)
    except ValueError as exc:
        return [_line(flag, value, str(exc))]
    return []


def _line(flag: str, value, message: str) -> str:
    # a message that names its flag already (parse_shard's) is not prefixed twice
    return message if message.startswith(flag + " ") else f"{flag} {_shown(value)}: {message}"


def _words(text) -> list[str]:
    return [w.strip() for w in str(text or "").split(",") if w.strip()]


def _names(flag: str, text, check: Callable, what: str) -> list[str]:
    names = _words(text)
    if not names:
        return [_line(flag, text, f"expected comma-separated {what}, got none")]
    out = [line for name in dict.fromkeys(names) for line in _one(flag, name, check)]
    return out + [_line(flag, text, f"{n!r} is given twice: each is played once") for n in _twice(names)]


def _twice(items: list) -> list:
    return sorted({x for x in items if items.count(x) > 1}, key=items.index)


def _integers(text, what: str, lowest: int, highest: int | None = None) -> list[int]:
    words = _words(text)
    try:
        numbers = [int(w) for w in words]
    except ValueError:
        raise ValueError(f"expected comma-separated integers ({what}), e.g. 0,3,7, got {str(text)!r}") from None
    if not numbers:
        raise ValueError(f"expected at least one of the {what}, got none")
    bad = [x for x in numbers if x < lowest or (highest is not None and x > highest)]
    if bad:
        span = f"in {lowest}..{highest}" if highest is not None else f"of {lowest} or more"
        raise ValueError(f"expected {what} {span}, got {', '.join(map(str, bad))}")
    twice = _twice(numbers)
    if twice:
        raise ValueError(f"{', '.join(map(str, twice))} given twice: each of the {what} is played once")
    return numbers


def _init_states(episodes, init_states) -> list[str]:
    if init_states:
        return _one("--init-states", init_states, lambda t: _integers(t, "init states", 0, N_INIT_STATES - 1))
    if not isinstance(episodes, int) or not 1 <= episodes <= N_INIT_STATES:
        return [_line("--episodes", episodes, f"expected 1..{N_INIT_STATES} (plays init states 0..N-1), got {episodes}")]
    return []


def _backend_options(backend_flag: str, name, pairs, registry) -> list[str]:
    """Each KEY=VALUE against the backend's options dataclass: the form, the key (did-you-mean)
    and the value's type; then the whole set (a required option, values that only clash together)."""
    flag, pairs = f"{backend_flag}-option", list(pairs or [])
    malformed = [p for p in pairs if not p.partition("=")[1] or not p.partition("=")[0].strip()]
    out = [_line(flag, p, f"expected KEY=VALUE, e.g. {flag} key=value, got {p!r}") for p in malformed]
    try:
        registry.check(str(name))
    except ValueError:
        return out  # --policy / --planner reports the name; its options cannot be checked
    cls, owner = registry.options_class(name), f"{registry.kind} {name!r}"
    given = {}
    for pair in pairs:
        if pair in malformed:
            continue
        key, _, value = pair.partition("=")
        try:
            opts.coerce_one(cls, key.strip(), value, owner)
        except opts.OptionError as exc:
            out.append(_line(flag, pair, str(exc)))
        given[key.strip()] = value
    if not out:  # a missing required option is the backend's: named with --policy / --planner
        out += _one(flag if pairs else backend_flag, " ".join(pairs) if pairs else name,
                    lambda _: registry.options(name, given))
    return out


def _plan_cache(value) -> None:
    if value != "off" and Path(str(value)).is_dir():
        raise ValueError("expected the path of a SQLite file, or off, got a directory")


def _directory(value) -> None:
    path = Path(str(value))
    if path.exists() and not path.is_dir():
        raise ValueError("expected a directory, got a file")


def _runs(run_id, resume, reports_dir: Path) -> list[str]:
    out = []
    for flag, value in (("--run-id", run_id), ("--resume", resume)):
        if value is not None and not RUN_ID.fullmatch(str(value)):
            out.append(_line(flag, value, "expected a run id: letters, digits, '.', '_' and '-', starting with a "
                                          f"letter or digit (it names the directory {reports_dir}/<run id>)"))
    if out or resume is None:
        return out
    if run_id is not None and run_id != resume:
        return [_line("--run-id", run_id, f"--resume {resume} continues the run it names; expected no --run-id, "
                                          "or the same one")]
    if not (reports_dir / resume / META).exists():
        known = sorted(p.parent.name for p in reports_dir.glob(f"*/{META}"))
        out.append(_line("--resume", resume, f"{unknown_name_message('run', resume, known)} (the runs in {reports_dir})"
                         if known else f"no run {resume!r} in {reports_dir} (it holds no runs)"))
    return out


def _config_hash(value, baselines: Path, recorded_hashes: Callable[[Path], list[str]]) -> None:
    if not CONFIG_HASH.fullmatch(str(value)):
        raise ValueError("expected a config hash, 12 lowercase hexadecimal digits (a run.json's config_hash, "
                         "the last part of a baseline's file name)")
    known = sorted(set(recorded_hashes(baselines)))
    if value not in known:
        where = f" (the configurations with a baseline in {baselines / 'recorded'})"
        raise ValueError(unknown_name_message("config hash", str(value), known) + where if known
                         else f"{baselines / 'recorded'} holds no recorded baseline to gate against")
