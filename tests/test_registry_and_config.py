import pytest

from bridgelang.core.config import BenchConfig, Case
from bridgelang.envs.protocol import SETTLE_ACTION, get_protocol
from bridgelang.text.fuse import check_modes, fuse
from bridgelang.registry import Registry, UnknownNameError


def test_registry_builds_lazy_targets_and_names_unknown_ones():
    reg = Registry("thing")
    reg.register("counter", "collections:Counter")
    assert reg.build("counter") == {}
    with pytest.raises(UnknownNameError, match=r"unknown thing 'countr'; did you mean 'counter'\? available: counter"):
        reg.build("countr")
    with pytest.raises(ValueError, match="already registered"):
        reg.register("counter", dict)


def test_protocol_constants_are_the_openvla_ones():
    p = get_protocol("openvla")
    assert p.settle_steps == 10 and SETTLE_ACTION == (0, 0, 0, 0, 0, 0, -1)
    assert [p.max_steps_for(s) for s in ("libero_spatial", "libero_object", "libero_goal", "libero_10")] == [220, 280, 300, 520]
    assert get_protocol("lerobot").max_steps_for("libero_spatial") == 280
    with pytest.raises(UnknownNameError, match="available: lerobot, openvla"):
        get_protocol("openvl")
    with pytest.raises(UnknownNameError, match="libero_1O"):
        p.max_steps_for("libero_1O")


def test_case_ids_are_selectable():
    assert Case("libero_goal", 3, 7, 7, "none").id == "libero_goal-t03-i07-s7-none"


def test_config_rejects_bad_values_with_the_valid_ones():
    with pytest.raises(UnknownNameError, match="libero_10"):
        BenchConfig(suites=("libero_1O",))
    with pytest.raises(UnknownNameError, match="available: scripted"):
        BenchConfig(policy="openvl")
    with pytest.raises(ValueError, match="init states must be in 0..49"):
        BenchConfig(init_states=(50,))
    with pytest.raises(ValueError, match="--seeds takes comma-separated integers"):
        BenchConfig.from_options(suites="libero_goal", modes="none", episodes=5, init_states="", seeds="7,x",
                                 policy="scripted", planner="none", protocol="openvla")


def test_cases_cover_the_grid_grouped_by_task():
    cfg = BenchConfig.from_options(suites="libero_goal,libero_10", modes="none", episodes=2, init_states="",
                                   seeds="7,8", policy="scripted", planner="none", protocol="openvla")
    cases = cfg.cases(lambda suite: 3)
    assert len(cases) == 2 * 3 * 2 * 2
    keys = [c.task_key for c in cases]
    assert keys == sorted(keys, key=keys.index)  # each task's cases are contiguous
    assert len({c.id for c in cases}) == len(cases)
    explicit = BenchConfig.from_options(suites="libero_goal", modes="none", episodes=5, init_states="0,3,7",
                                        seeds="7", policy="scripted", planner="none", protocol="openvla")
    assert explicit.init_states == (0, 3, 7)


def test_plan_modes_need_a_planner():
    assert check_modes("all") == ("none", "cleaned", "raw", "full", "random", "common_action")
    assert fuse("put the bowl on the plate", "none") == "put the bowl on the plate"
    with pytest.raises(UnknownNameError, match="fusion mode 'clean'; did you mean 'cleaned'"):
        check_modes("none,clean")
    with pytest.raises(ValueError, match="cleaned need a plan, and --planner none makes none"):
        BenchConfig(modes=("none", "cleaned"), planner="none")
