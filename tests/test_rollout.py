"""The episode loop against stand-in env and policy (no simulator)."""

from bridgelang.runner.instruct import Instruction
from tests.factories import play
from tests.fakes import FakeEnv, FakePolicy


def test_success_stops_the_episode_and_is_recorded():
    env, policy = FakeEnv(succeed_at=15), FakePolicy()
    rec = play(env, policy, instruction="do it", max_steps=100)
    assert rec.success and rec.status == "ok"
    assert rec.steps == 5 and rec.first_success_step == 5  # 10 settle steps come first
    seed = rec.case.scene_seed  # the case's seed, not the bare seed 7: it seeds the scene and the policy
    assert env.resets == [0] and env.seeds == [seed] and policy.instructions == [("do it", seed)] and rec.scene_seed == seed
    assert rec.trajectory_hash and len(rec.trajectory_hash) == 20
    assert all(list(a) == [0, 0, 0, 0, 0, 0, -1] for a in env.actions[:10])


def test_failure_runs_to_max_steps():
    env = FakeEnv()
    rec = play(env, FakePolicy(), max_steps=30)
    assert not rec.success and rec.steps == 30 and rec.status == "ok" and len(env.actions) == 40
    # the trajectory's tail: 1 mm a step (the stand-in env), no action at all -> no reversals
    assert rec.trajectory.steps_seen == 30 and rec.trajectory.tail_path_m == 0.029
    assert rec.trajectory.tail_reversal_rate == 0.0 and rec.trajectory.window == 50


def test_the_trajectory_hash_names_the_actions_and_the_final_state():
    from bridgelang.runner.trajectory import trajectory_hash

    a = play(FakeEnv(succeed_at=15), FakePolicy(), max_steps=100)
    b = play(FakeEnv(succeed_at=15), FakePolicy(), max_steps=100)
    c = play(FakeEnv(succeed_at=16), FakePolicy(), max_steps=100)
    assert a.trajectory_hash == b.trajectory_hash != c.trajectory_hash  # one more step: another trajectory
    assert trajectory_hash([[0.0] * 7], b"s") != trajectory_hash([[0.0] * 6 + [1e-12]], b"s")
    assert trajectory_hash([[0.0] * 7], b"s") != trajectory_hash([[0.0] * 7], b"t")


def test_a_refusal_is_a_failed_episode_not_an_error():
    from bridgelang.core.errors import Refusal

    class Refusing(FakePolicy):
        def act(self, obs):
            raise Refusal("no known verb 'stack'")

    rec = play(FakeEnv(), Refusing(), max_steps=30)
    assert rec.status == "refused" and rec.error == "no known verb 'stack'" and not rec.succeeded
    assert rec.is_refused and not rec.is_error and rec.steps == 0


def test_an_exception_ends_the_episode_as_an_error_with_its_reason():
    env = FakeEnv(fail_at=20)
    rec = play(env, FakePolicy(), max_steps=30)
    assert rec.status == "error" and not rec.success
    assert rec.error.startswith("RuntimeError: simulator exploded (stand-in)")
    assert rec.wall_s >= rec.sim_s >= 0
    assert rec.trajectory.steps_seen == 10  # the actions sent before the error are kept


class _CameraEnv(FakeEnv):
    """The stand-in env with a camera switch, to see when the rollout turns rendering off."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.switches = []

    def set_cameras(self, on):
        self.switches.append((on, self.t))


def test_rendering_stops_after_the_first_frame_unless_the_policy_needs_images():
    env, seen = _CameraEnv(), []
    play(env, FakePolicy(), max_steps=5, instruct=lambda e, c, t: seen.append(e.t) or Instruction(t))
    assert seen == [10] and env.switches == [(False, 10)]  # after the plan on the settled frame, before any action

    class SeeingPolicy(FakePolicy):
        info = FakePolicy.info.__class__("seeing", "vla", needs_cameras=True, privileged=False, deterministic=False)

    env = _CameraEnv()
    play(env, SeeingPolicy(), max_steps=5)
    assert env.switches == []


def test_a_two_goal_task_reaching_one_goal_records_half_progress():
    from tests.fakes import ScriptedGoalEnv

    # the stand-in's goal: conjunct 0 holds from the 3rd policy step on (10 settle steps first), conjunct 1 never
    env = ScriptedGoalEnv(lambda t: (t >= 13, False))
    rec = play(env, FakePolicy(), max_steps=30)
    assert not rec.success and rec.steps == 30
    assert rec.progress == 0.5 and rec.progress_max == 0.5 and rec.goal_first_steps == [3, None]
    assert rec.goals_reached == (1, 2)


def test_progress_max_is_the_most_conjuncts_held_at_once_and_the_end_can_fall_below_it():
    from tests.fakes import ScriptedGoalEnv

    # conjunct 0 from policy step 3 on; conjunct 1 only at steps 5..7, then undone
    rec = play(ScriptedGoalEnv(lambda t: (t >= 13, 15 <= t < 18)), FakePolicy(), max_steps=30)
    assert rec.progress == 0.5 and rec.progress_max == 1.0 and rec.goal_first_steps == [3, 5]
    # a conjunct that holds once the scene has settled counts from step 0, before the policy acted
    rec = play(ScriptedGoalEnv(lambda t: (t >= 10, t >= 20)), FakePolicy(), max_steps=30)
    assert rec.goal_first_steps == [0, 10] and rec.progress == 1.0


def test_watching_the_goal_leaves_the_trajectory_hash_as_it_was():
    from tests.fakes import ScriptedGoalEnv

    plain = play(FakeEnv(succeed_at=15), FakePolicy(), max_steps=100)
    watched = play(ScriptedGoalEnv(lambda t: (t >= 12, t >= 15), succeed_at=15), FakePolicy(), max_steps=100)
    assert plain.trajectory_hash == watched.trajectory_hash and plain.steps == watched.steps == 5
    assert plain.progress is None and plain.goal_first_steps is None  # no goal (the plain stand-in): no credit
    assert watched.progress == watched.progress_max == 1.0 and watched.goal_first_steps == [2, 5]


def test_records_without_progress_still_load_and_new_ones_round_trip():
    import json

    from bridgelang.core.record import EpisodeRecord
    from tests.factories import record

    old = json.loads(record().to_json())
    for name in ("progress", "progress_max", "goal_first_steps"):
        del old[name]  # a record written before partial credit existed
    back = EpisodeRecord.from_dict(old)
    assert back.progress is None and back.progress_max is None and back.goal_first_steps is None
    assert back.goals_reached is None
    new = record(progress=0.5, progress_max=1.0, goal_first_steps=[3, None])
    again = EpisodeRecord.from_dict(json.loads(new.to_json()))
    assert again.goal_first_steps == [3, None] and again.progress == 0.5 and again.goals_reached == (1, 2)
