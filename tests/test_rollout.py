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
