"""Typed backend options: coercion by field type, refusals that name the bad value, the options
every backend declares, and what of them the config hash covers."""

import dataclasses
import json
from pathlib import Path

import pytest

from bridgelang import options as opts
from bridgelang.options import OptionError, coerce, option
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES
from bridgelang.runner.config import RunConfig

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Example:
    count: int = option(3)
    rate: float = option(0.5)
    on: bool = option(False)
    words: tuple[str, ...] = option(())
    seed: int | None = option(None)
    name: str = option("x")
    url: str = option("http://h:1", transport=True)


def test_strings_become_the_fields_types():
    got = coerce(Example, {"count": "7", "rate": "2", "on": "yes", "words": "a, b,", "seed": "none", "name": "y"}, "thing")
    assert got == Example(count=7, rate=2.0, on=True, words=("a", "b"), seed=None, name="y")
    assert [coerce(Example, {"on": v}, "t").on for v in ("1", "true", "on", "YES", True)] == [True] * 5
    assert [coerce(Example, {"on": v}, "t").on for v in ("0", "false", "off", "No", False)] == [False] * 5
    assert coerce(Example, {"seed": "4", "words": ["c"]}, "t") == Example(seed=4, words=("c",))


def test_an_unknown_key_or_a_bad_value_is_named_with_what_was_expected():
    with pytest.raises(OptionError, match=r"unknown thing option 'cont'; did you mean 'count'\? its options: count, rate"):
        coerce(Example, {"cont": "1"}, "thing")
    with pytest.raises(OptionError, match=r"thing option count: expected an integer, got 'five'"):
        coerce(Example, {"count": "five"}, "thing")
    with pytest.raises(OptionError, match=r"thing option count: expected an integer, got 2.5"):
        coerce(Example, {"count": 2.5}, "thing")
    with pytest.raises(OptionError, match=r"thing option on: expected true or false .* got 'maybe'"):
        coerce(Example, {"on": "maybe"}, "thing")
    with pytest.raises(OptionError, match=r"thing option rate: expected a number, got True"):
        coerce(Example, {"rate": True}, "thing")


def test_a_backend_check_and_a_required_option_are_refused_with_the_backends_name():
    with pytest.raises(OptionError, match=r"policy 'learned-state': replan must be >= 1, got 0"):
        POLICIES.options("learned-state", {"replan": "0"})
    with pytest.raises(OptionError, match=r"planner 'hf' needs option model_path \(--planner-option model_path=\.\.\.\)"):
        PLANNERS.options("hf", {})
    with pytest.raises(OptionError, match=r"policy 'openvla-local' needs option path"):
        POLICIES.build("openvla-local")
    with pytest.raises(OptionError, match=r"unknown policy 'idle' option 'x'; its options: none \(it takes no options\)"):
        POLICIES.options("idle", {"x": "1"})


@pytest.mark.parametrize("registry", [POLICIES, PLANNERS], ids=["policies", "planners"])
def test_every_backend_declares_frozen_options_that_its_own_spelling_gives_back(registry):
    for name in registry.names():
        cls = registry.options_class(name)
        assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen, name
        defaults = {f.name: opts.spelled(f.default) for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
        required = {f.name: "x" for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING}
        got = coerce(cls, {**defaults, **required}, name)  # every option parses from the command line's spelling
        assert opts.identity(got, served=True) == required, name  # at the default: nothing but what had none


def test_a_spelled_out_default_hashes_as_the_omitted_one_and_a_change_does_not():
    assert RunConfig(policy="learned-state", policy_options={"replan": "6", "ensemble": "0"}).hash == \
        RunConfig(policy="learned-state").hash
    assert RunConfig(policy="learned-state", policy_options={"replan": "3"}).hash != RunConfig(policy="learned-state").hash
    assert RunConfig(planner_options={"neighbours": "2"}).hash == RunConfig().hash
    assert RunConfig(policy="learned-state", policy_options={"checkpoint": "shipped"}).hash == \
        RunConfig(policy="learned-state").hash  # the default checkpoint's name is the default
    filled = RunConfig(policy="learned-state").as_record()["policy_options"]
    assert filled == {"checkpoint": "", "threads": 1, "ensemble": 0.0, "replan": 6}  # recorded with defaults filled in


def test_transport_options_are_not_hashed_and_a_served_model_is():
    at = [RunConfig(policy="openvla", policy_options={"url": f"http://10.0.0.1:{port}", "timeout_s": t})
          for port, t in ((8000, "30"), (8001, "5"))]
    assert at[0].hash != at[1].hash  # the server said nothing of its model: the address is all that tells them apart
    served = [r.with_served({"policy": "openvla-local", "weights_sha256": "ab12"}) for r in at]
    assert served[0].hash == served[1].hash != at[0].hash  # the same model on another port: one configuration
    assert at[0].with_served({"policy": "openvla-local", "weights_sha256": "cd34"}).hash != served[0].hash
    named = [RunConfig(policy="openpi", policy_options={"port": port, "model": "pi05_libero"}) for port in (8000, 9000)]
    assert named[0].hash == named[1].hash
    planners = [RunConfig(planner="openai", planner_options={"base_url": f"http://h:{p}/v1", "concurrency": c})
                for p, c in ((8000, "4"), (9000, "16"))]
    assert planners[0].hash == planners[1].hash  # the served model's name is the identity; the address is transport
    assert RunConfig(planner="openai", planner_options={"model": "qwen-3b"}).hash != planners[0].hash


def test_every_committed_baseline_keeps_its_config_hash():
    files = sorted((ROOT / "baselines" / "recorded").glob("*.json"))
    assert files
    for path in files:
        doc = json.loads(path.read_text())
        recorded = doc["config"]["config_hash"]
        assert path.stem.endswith(recorded)
        assert RunConfig.from_record(doc["config"]["run"]).hash == recorded, path.name
