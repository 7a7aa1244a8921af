"""Camera shading: the protocol's frames are the golden frames; ``flat`` is labelled and measured."""

import numpy as np
import pytest

from bridgelang.envs.shading import DEFAULT_SHADING, SHADINGS, check_shading
from bridgelang.runner.config import RunConfig


def test_an_unknown_shading_is_refused_naming_the_choices():
    assert DEFAULT_SHADING == "protocol" and check_shading("flat") == "flat"
    with pytest.raises(ValueError, match=r"unknown shading 'shiny'; expected one of protocol, flat"):
        check_shading("shiny")
    with pytest.raises(ValueError, match="unknown shading"):
        RunConfig(shading="shiny")


def test_the_protocol_s_frames_keep_every_hash_and_flat_is_another_configuration():
    plain, flat = RunConfig(), RunConfig(shading="flat")
    assert "shading" not in plain.identity() and plain.hash == RunConfig(shading="protocol").hash
    assert flat.hash != plain.hash and flat.identity()["shading"] == "flat"
    assert RunConfig.from_record(flat.as_record()).hash == flat.hash
    assert RunConfig.from_record({k: v for k, v in plain.as_record().items() if k != "shading"}).hash == plain.hash
    assert any("shading" in line for line in flat.differences(plain.as_record()))
    assert set(SHADINGS) == {"protocol", "flat"}


@pytest.mark.sim
def test_protocol_frames_equal_the_golden_frames_and_flat_frames_differ_by_little():
    from fixtures.make_golden_frames import OUT, frames

    from bridgelang.core.cpu import cpu_class

    golden = np.load(OUT)
    protocol, flat = frames("protocol"), frames("flat")
    assert protocol.keys() == flat.keys() == set(golden.files) - {"cpu_class"}
    # shading never touches the physics: the step lands on the same state
    assert np.array_equal(protocol["state@step"], flat["state@step"])
    views = [k for k in protocol if not k.startswith("state")]
    assert sorted(views) == ["agentview@reset", "agentview@step", "robot0_eye_in_hand@reset", "robot0_eye_in_hand@step"]
    same_class = str(golden["cpu_class"]) == cpu_class()
    for view in views:
        differ = (protocol[view] != golden[view]).any(axis=-1).mean()
        # the rasteriser compiles for its CPU: another class may move a few edge pixels
        assert differ == 0 if same_class else differ < 0.002, (view, differ)
    agentview = (flat["agentview@step"] != protocol["agentview@step"]).any(axis=-1).mean()
    assert 0.002 < agentview < 0.15, agentview  # reflections gone (the table, the floor), the scene as it was
    assert np.abs(flat["agentview@step"].astype(int) - protocol["agentview@step"].astype(int)).mean() < 5


def test_the_episode_benchmark_pairs_flat_with_the_protocol_s_frames_and_the_kept_reset_with_the_full():
    from benchmarks.episode_speed import summarise

    def row(arm, seconds, digest, task=0):
        return {"arm": arm, "suite": "libero_goal", "task_id": task, "init_state": 0, "seconds": seconds,
                "trajectory_hash": digest}

    rows = [row("stock+full", 30, "a"), row("fast+full", 10, "a"), row("fast+kept", 8, "a"),
            row("fast+full+camera", 40, "b"), row("fast+kept+camera", 36, "b"), row("fast+kept+camera+flat", 18, "c")]
    s = summarise(rows)
    assert (s["episode_speedup"], s["camera_speedup"], s["flat_speedup"]) == (30 / 8, 40 / 36, 2.0)
    assert (s["identical"], s["compared"]) == (2, 3) and s["differing"] == ["libero_goal-t00-i00 (fast+kept+camera+flat)"]
