import pytest

from bridgelang.core.case import Case, scene_seed
from bridgelang.envs.protocol import SETTLE_ACTION, get_protocol
from bridgelang.registry import Registry, UnknownNameError
from bridgelang.runner.config import BenchConfig, RunConfig
from bridgelang.text.fuse import check_modes, fuse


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
    # a perturbation suite takes the step limit of the suite it perturbs; libero_100 is not libero_10's
    assert [p.max_steps_for(s) for s in ("libero_goal_lan", "libero_10_with_mug", "libero_spatial_swap")] == [300, 520, 220]
    assert p.max_steps_for("libero_study_table") == p.max_steps_for("libero_100") == 400
    assert p.seeding == "per-case" and p.as_record()["seeding"] == "per-case"


def test_case_ids_are_selectable_and_parse_back():
    case = Case("libero_goal_lan", 3, 7, 7, "common_action")
    assert case.id == "libero_goal_lan-t03-i07-s7-common_action" and Case.parse(case.id) == case
    with pytest.raises(ValueError, match="not a case id: 'libero_goal-3-7'; expected SUITE-tNN-iNN-sSEED-MODE"):
        Case.parse("libero_goal-3-7")


def test_a_case_seeds_its_scene_from_itself_alone_and_every_mode_shares_it():
    none, cleaned = Case("libero_goal", 3, 7, 7, "none"), Case("libero_goal", 3, 7, 7, "cleaned")
    assert none.scene_seed == cleaned.scene_seed == scene_seed("libero_goal", 3, 7, 7)
    others = {Case("libero_goal", 3, 8, 7, "none"), Case("libero_goal", 4, 7, 7, "none"), Case("libero_goal", 3, 7, 8, "none"),
              Case("libero_10", 3, 7, 7, "none")}
    assert none.scene_seed not in {c.scene_seed for c in others} and 0 <= none.scene_seed < 2**32


def test_the_config_hash_covers_backends_options_protocol_and_simulator_and_names_what_changed():
    base = RunConfig()
    assert base.hash == RunConfig().hash and len(base.hash) == 12
    changed = [RunConfig(policy_options={"disabled_skills": "place"}), RunConfig(planner="none"),
               RunConfig(protocol="lerobot"), RunConfig(planner_options={"neighbours": "3"}),
               RunConfig(simulator={**base.simulator, "mujoco": "3.3.3"})]
    assert len({base.hash, *(c.hash for c in changed)}) == 6
    assert changed[0].differences(base.as_record()) == ["policy option disabled_skills: [] -> ['place']"]
    assert any(d.startswith("simulator:") for d in changed[4].differences(base.as_record()))
    assert any(d.startswith("protocol") for d in changed[2].differences(base.as_record()))


def test_shards_split_every_task_evenly_and_join_to_the_whole():
    from bridgelang.runner.shards import parse_shard, shard_cases

    cfg = BenchConfig.from_options(suites="libero_goal,libero_10", modes="none,cleaned", episodes=5, init_states="",
                                   seeds="7", policy="scripted", planner="scene", protocol="openvla")
    cases = cfg.cases(lambda suite: 10)
    parts = [shard_cases(cases, i, 3) for i in range(3)]
    assert sorted(c for p in parts for c in p) == sorted(cases) and sum(map(len, parts)) == len(cases)
    for task in {c.task_key for c in cases}:  # every shard gets an equal share of every task
        sizes = [sum(c.task_key == task for c in p) for p in parts]
        assert max(sizes) - min(sizes) <= 1
    assert max(map(len, parts)) - min(map(len, parts)) <= 1
    assert parts == [shard_cases(cases, i, 3) for i in range(3)]  # deterministic
    assert parse_shard("2/3") == (2, 3)  # what it refuses: tests/test_bench_usage.py


def test_config_rejects_bad_values_with_the_valid_ones():
    with pytest.raises(UnknownNameError, match="libero_10"):
        BenchConfig(suites=("libero_1O",))
    with pytest.raises(UnknownNameError, match="available: idle, .*openvla.*scripted"):
        RunConfig(policy="openvl")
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
    assert check_modes("paper") == ("none", "cleaned", "raw", "full", "random", "common_action")
    assert fuse("put the bowl on the plate", "none") == "put the bowl on the plate"
    with pytest.raises(UnknownNameError, match="fusion mode 'clean'; did you mean 'cleaned'"):
        check_modes("none,clean")
    with pytest.raises(ValueError, match="cleaned need a plan, and --planner none makes none"):
        BenchConfig(modes=("none", "cleaned"), run=RunConfig(planner="none"))
