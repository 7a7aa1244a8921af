"""One LIBERO env for one task, reused across that task's episodes.

Every reset is seeded from the case (``reset(init_state, scene_seed)``): LIBERO samples the
fixtures' placement (stove, cabinet, microwave; ~1 cm) from the global random state at every
reset, and ``set_init_state`` restores only the simulator state, not those model positions. A
second carry-over is LIBERO's own: each hard reset appends another open/close/turn-on sampler to
``object_property_initializers`` without clearing the list, so every reset draws one random
number more than the one before (libero_10 t09's microwave moved 4 mm after three resets). The
list is cut back to its length at construction before every reset, which makes every reset draw
exactly what a freshly built env's first reset draws.

Cameras are built only when the policy or the planner needs images: without them an env steps
roughly 15x faster on a CPU. With cameras the protocol's agentview + wrist views are rendered at
256x256 and rotated 180 degrees (MuJoCo renders upside down). ``set_cameras(False)`` stops the
rendering until the next reset: a planner needs only the first frame.

``sim`` picks how a step is simulated (``envs.protocol.SIM_PATHS``): robosuite's own
``env.step`` (``stock``), or ``envs.fast_step``'s loop over the same physics (``fast``, the
default; ``exact``, bit-identical to stock). The fast loop is bound again after every reset,
since a hard reset rebuilds the model. ``reset`` picks how a reset starts the episode
(``envs.kept_reset.RESETS``): LIBERO's hard reset (``full``), or the task's compiled model kept
and restored (``kept``), which plays the same trajectories. ``shading`` picks how camera frames
are shaded (``envs.shading``): the protocol's frames, or the cheaper, labelled ``flat``.
"""

from __future__ import annotations

import hashlib
import random

import numpy as np

from bridgelang.core.observation import Observation
from bridgelang.envs import runtime
from bridgelang.envs.fast_step import READ_OBSERVABLES, FastStepper
from bridgelang.envs.kept_reset import DEFAULT_RESET, KeptModel, check_reset
from bridgelang.envs.shading import DEFAULT_SHADING, apply_shading, check_shading
from bridgelang.envs.protocol import DEFAULT_SIM, check_sim
from bridgelang.envs.scene import SceneView
from bridgelang.envs.suites import TaskSpec, goal_conjuncts, init_states

CAMERAS = ("agentview", "robot0_eye_in_hand")


def seed_global_random(seed: int) -> None:
    """LIBERO and robosuite draw from numpy's and Python's global generators."""
    np.random.seed(seed % 2**32)
    random.seed(seed)


class LiberoEnv:
    def __init__(self, task: TaskSpec, *, cameras: bool, camera_size: int = 256, env_seed: int = 0,
                 camera_names: tuple[str, ...] = CAMERAS, sim: str = DEFAULT_SIM, reset: str = DEFAULT_RESET,
                 shading: str = DEFAULT_SHADING):
        check_sim(sim)
        check_reset(reset)
        check_shading(shading)
        runtime.prepare()
        from libero.libero.envs.env_wrapper import ControlEnv

        self.task = task
        self.cameras = cameras
        self.camera_names = tuple(camera_names) if cameras else ()
        kwargs = dict(bddl_file_name=task.bddl_path, has_offscreen_renderer=cameras, use_camera_obs=cameras)
        if cameras:
            kwargs.update(camera_heights=camera_size, camera_widths=camera_size, camera_names=list(self.camera_names))
        self._env = ControlEnv(**kwargs)
        self._env.seed(env_seed)
        self._n_property_samplers = len(self._env.env.object_property_initializers)
        self._init_states = init_states(task.suite, task.task_id)
        self._scene: SceneView | None = None
        self._raw: dict = {}
        self._rendering = cameras
        self.sim = sim
        self._stepper = None
        self.reset_path = reset
        self.shading = shading
        self._kept = KeptModel.watch(self._env.env) if reset == "kept" else None

    @property
    def n_init_states(self) -> int:
        return len(self._init_states)

    def reset(self, init_state: int, scene_seed: int) -> None:
        if not 0 <= init_state < self.n_init_states:
            raise ValueError(
                f"init state {init_state} out of range for {self.task.key}: expected 0..{self.n_init_states - 1}"
            )
        self._raw = self._seeded_reset(scene_seed)
        self._raw = self._env.set_init_state(self._init_states[init_state])
        self._after_reset()

    def reset_sampled(self, scene_seed: int) -> np.ndarray:
        """A fresh scene from LIBERO's own placement sampler, seeded, with no init state set:
        for demonstrations, which must never start from an evaluation init state. Returns the
        sampled MuJoCo state (``sim.get_state().flatten()``, the init states' format)."""
        self._raw = self._seeded_reset(scene_seed)
        self._after_reset()
        return np.asarray(self._env.env.sim.get_state().flatten(), dtype=np.float64)

    def _seeded_reset(self, scene_seed: int) -> dict:
        self.set_cameras(True)  # robosuite keeps an observable's enabled flag across resets
        samplers = self._env.env.object_property_initializers
        if self._kept is not None and self._kept.ready:
            # the samplers a hard reset would sample: its _load_model appends one to the list cut back below
            del samplers[self._kept_samplers:]
            seed_global_random(scene_seed)
            return self._kept.reset(self._env.env)
        del samplers[self._n_property_samplers:]
        seed_global_random(scene_seed)
        raw = self._env.reset()
        self._kept_samplers = len(samplers)
        return raw

    def _after_reset(self) -> None:
        self._scene = SceneView(self._env)  # hard resets rebuild the model: ids may change
        if self.cameras and self.shading != DEFAULT_SHADING:
            # a hard reset makes a new render context, and the reset's frames were shaded in it
            apply_shading(self._env.env.sim._render_context_offscreen, self.shading)
            if self._rendering:
                self._render_into_observation()
        if self.sim != "stock":
            self._stepper = FastStepper(self._env.env, self.sim,
                                        read=READ_OBSERVABLES + tuple(f"{n}_image" for n in self.camera_names))
        self._stepped = False

    def set_cameras(self, on: bool) -> None:
        """Render the cameras at every step (on) or not at all (off) until the next reset."""
        if not self.cameras or on == self._rendering:
            return
        for name in self.camera_names:
            self._env.env.modify_observable(f"{name}_image", "enabled", on)
        self._rendering = on

    def render_now(self) -> None:
        """Render the cameras once into the current observation and keep rendering. Settling with
        the cameras off and then this is ten times faster and leaves the same simulator state
        (rendering never touches the physics); the frame is the current one, while a step's frame
        lags the last physics substep (~0.1% of pixels differ, at the moving gripper). Good for
        fresh training scenes; an episode's first frame, which plans are cached by, renders every step."""
        if not self.cameras:
            raise RuntimeError("this env was made without cameras: nothing to render")
        self.set_cameras(True)
        self._render_into_observation()

    def _render_into_observation(self) -> None:
        fresh = self._env.env._get_observations(force_update=True)
        self._raw = {**self._raw, **{f"{n}_image": fresh[f"{n}_image"] for n in self.camera_names}}

    def step(self, action) -> None:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 7 finite numbers, got {action!r}")
        action = np.clip(action, -1.0, 1.0)
        if self._stepper is None:
            self._raw, _reward, _done, _info = self._env.step(action)
        else:
            self._raw = {**self._raw, **self._stepper.step(action)}
        self._stepped = True

    def success(self) -> bool:
        if self._stepper is not None and self._stepped:
            return self._stepper.success
        return bool(self._env.check_success())

    def goal_holds(self, bddl_path: str) -> bool:
        """Whether another task's BDDL goal (every conjunct) holds in this scene: the evaluator's
        view, for the probe of whether a policy followed its instruction or replayed the scene's
        own task. Neither the policy nor the planner reads a goal."""
        domain = self._env.env
        missing = [name for conjunct in goal_conjuncts(bddl_path) for name in conjunct[1:]
                   if name not in domain.object_states_dict]
        if missing:
            raise ValueError(f"the goal of {bddl_path} names {sorted(set(missing))}, which this scene lacks")
        return all(bool(domain._eval_predicate(list(conjunct))) for conjunct in goal_conjuncts(bddl_path))

    def goal_conjuncts_hold(self) -> tuple[bool, ...]:
        """Each conjunct of this task's own BDDL goal, evaluated now the way LIBERO's
        ``_check_success`` does (its parsed goal, its ``_eval_predicate``): the evaluator's view,
        for partial credit. The predicates only read the simulator, so watching them leaves
        every trajectory as it was. Neither the policy nor the planner reads a goal."""
        domain = self._env.env
        return tuple(bool(domain._eval_predicate(state)) for state in domain.parsed_problem["goal_state"])

    def state_digest(self) -> bytes:
        """The full simulator state (time, qpos, qvel), for the trajectory hash."""
        return hashlib.sha256(np.asarray(self._env.env.sim.get_state().flatten(), dtype=np.float64).tobytes()).digest()

    @property
    def scene(self) -> SceneView:
        if self._scene is None:
            raise RuntimeError("reset the env before reading its scene")
        return self._scene

    def observation(self, instruction: str, *, privileged: bool) -> Observation:
        """Images and proprioception; the privileged scene only when asked for. robosuite's own
        observation dict (object poses under ``<name>_pos``) never leaves the env."""
        raw = self._raw
        images = {}
        if self.cameras and self._rendering:
            images = {name: raw[f"{name}_image"][::-1, ::-1].copy() for name in self.camera_names if f"{name}_image" in raw}
        return Observation(
            instruction=instruction,
            eef_pos=np.array(raw["robot0_eef_pos"], dtype=np.float64),
            eef_quat=np.array(raw["robot0_eef_quat"], dtype=np.float64),
            gripper_qpos=np.array(raw["robot0_gripper_qpos"], dtype=np.float64),
            images=images,
            scene=self._scene if privileged else None,
        )

    def close(self) -> None:
        env, self._env = getattr(self, "_env", None), None
        if env is not None:
            env.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
