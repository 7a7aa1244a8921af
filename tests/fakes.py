"""Stand-ins for unit tests: a fake scene, env and policy. Named as such; no MuJoCo inside."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from bridgelang.envs.scene import Box
from bridgelang.policies import PolicyInfo


class FakeScene:
    """A stand-in SceneView: named boxes on a table, no simulator."""

    def __init__(self, bodies: dict[str, tuple[str, tuple, tuple]], fixtures=(), regions=None, eef=(-0.2, 0, 1.2)):
        # bodies: name -> (category, centre, size)
        self._bodies = {n: (c, np.array(p, float), np.array(s, float)) for n, (c, p, s) in bodies.items()}
        self.objects = {n: c for n, (c, _, _) in self._bodies.items() if n not in fixtures}
        self.fixtures = {n: c for n, (c, _, _) in self._bodies.items() if n in fixtures}
        self._regions = dict(regions or {})
        self.regions = tuple(self._regions)
        self._eef = np.array(eef, float)

    def has_body(self, name):
        return name in self._bodies

    def category(self, name):
        return self._bodies[name][0]

    def pos(self, name):
        return self._bodies[name][1].copy()

    def box(self, name):
        _, p, s = self._bodies[name]
        return Box(p - s / 2, p + s / 2)

    def has_site(self, site):
        return site in self._regions

    def site_pos(self, site):
        return np.array(self._regions[site], float)

    def eef_pos(self):
        return self._eef.copy()


class FakeEnv:
    """A stand-in env: success after ``succeed_at`` steps, or an exception at ``fail_at``."""

    def __init__(self, succeed_at=None, fail_at=None):
        self.succeed_at, self.fail_at = succeed_at, fail_at
        self.t = 0
        self.resets = []
        self.actions = []

    def reset(self, init_state, scene_seed):
        self.resets.append(init_state)
        self.seeds = getattr(self, "seeds", []) + [scene_seed]
        self.t = 0

    def step(self, action):
        self.actions.append(np.asarray(action))
        self.t += 1
        if self.fail_at is not None and self.t >= self.fail_at:
            raise RuntimeError("simulator exploded (stand-in)")

    def success(self):
        return self.succeed_at is not None and self.t >= self.succeed_at

    def goal_conjuncts_hold(self):  # the stand-in has no BDDL goal: no partial credit
        return ()

    def state_digest(self):  # the stand-in's whole state is its step counter
        return self.t.to_bytes(8, "little")

    def set_cameras(self, on):  # the stand-in has no cameras
        pass

    def observation(self, instruction, *, privileged):
        # the fields the rollout reads; the hand drifts 1 mm a step along x
        return SimpleNamespace(instruction=instruction, t=self.t, eef_pos=np.array([0.001 * self.t, 0.0, 1.0]))


class FakePolicy:
    """A stand-in policy that always sends the same action and remembers its instruction."""

    info = PolicyInfo("fake", "reference", needs_cameras=False, privileged=False, deterministic=True)

    def __init__(self):
        self.instructions = []

    def health(self):
        pass

    def close(self):
        pass

    def reset(self, instruction, seed, *, suite=""):
        self.instructions.append((instruction, seed))

    def act(self, obs):
        return np.zeros(7)


class ScriptedGoalEnv(FakeEnv):
    """A stand-in env with a scripted two-or-more-conjunct goal: ``held(t)`` says which conjuncts
    hold after ``t`` env steps (the settle's included), in place of LIBERO's predicates."""

    def __init__(self, held, **kw):
        super().__init__(**kw)
        self.held = held

    def goal_conjuncts_hold(self):
        return tuple(bool(h) for h in self.held(self.t))


class FakeCameraEnv(FakeEnv):
    """A stand-in env with cameras: a real ``Observation`` whose two 256x256 frames are seeded
    noise that changes every step (no renderer), for the VLA clients' unit tests."""

    cameras = ("agentview", "robot0_eye_in_hand")

    def observation(self, instruction, *, privileged):
        from bridgelang.core.observation import Observation

        rng = np.random.default_rng(self.t)
        images = {c: rng.integers(0, 256, (256, 256, 3), dtype=np.uint8) for c in self.cameras}
        return Observation(instruction, eef_pos=np.array([0.001 * self.t, 0.0, 1.0]), eef_quat=np.array([0, 0, 0, 1.0]),
                           gripper_qpos=np.array([0.02, -0.02]), images=images)
