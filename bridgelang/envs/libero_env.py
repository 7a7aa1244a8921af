"""One LIBERO env for one task, reused across that task's episodes.

Cameras are built only when the policy or the planner needs images: without them an env steps
roughly 15x faster on a CPU. With cameras the protocol's agentview + wrist views are rendered at
256x256 and rotated 180 degrees (MuJoCo renders upside down). ``set_cameras(False)`` stops the
rendering until the next reset: a planner needs only the first frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridgelang.envs import runtime
from bridgelang.envs.scene import SceneView
from bridgelang.envs.suites import TaskSpec, init_states

CAMERAS = ("agentview", "robot0_eye_in_hand")


@dataclass
class Observation:
    """What a policy sees at one step. ``scene`` is set only for privileged policies."""

    instruction: str
    eef_pos: np.ndarray
    eef_quat: np.ndarray
    gripper_qpos: np.ndarray
    images: dict[str, np.ndarray]
    scene: SceneView | None = None
    raw: dict | None = None


class LiberoEnv:
    def __init__(self, task: TaskSpec, *, cameras: bool, camera_size: int = 256, env_seed: int = 0):
        runtime.prepare()
        from libero.libero.envs.env_wrapper import ControlEnv

        self.task = task
        self.cameras = cameras
        kwargs = dict(bddl_file_name=task.bddl_path, has_offscreen_renderer=cameras, use_camera_obs=cameras)
        if cameras:
            kwargs.update(camera_heights=camera_size, camera_widths=camera_size, camera_names=list(CAMERAS))
        self._env = ControlEnv(**kwargs)
        self._env.seed(env_seed)
        self._init_states = init_states(task.suite, task.task_id)
        self._scene: SceneView | None = None
        self._raw: dict = {}
        self._rendering = cameras

    @property
    def n_init_states(self) -> int:
        return len(self._init_states)

    def reset(self, init_state: int) -> dict:
        if not 0 <= init_state < self.n_init_states:
            raise ValueError(
                f"init state {init_state} out of range for {self.task.key}: expected 0..{self.n_init_states - 1}"
            )
        self.set_cameras(True)  # robosuite keeps an observable's enabled flag across resets
        self._env.reset()
        self._raw = self._env.set_init_state(self._init_states[init_state])
        self._scene = SceneView(self._env)  # hard resets rebuild the model: ids may change
        return self._raw

    def set_cameras(self, on: bool) -> None:
        """Render the cameras at every step (on) or not at all (off) until the next reset."""
        if not self.cameras or on == self._rendering:
            return
        for name in CAMERAS:
            self._env.env.modify_observable(f"{name}_image", "enabled", on)
        self._rendering = on

    def step(self, action) -> dict:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 7 finite numbers, got {action!r}")
        self._raw, _reward, _done, _info = self._env.step(np.clip(action, -1.0, 1.0))
        return self._raw

    def success(self) -> bool:
        return bool(self._env.check_success())

    @property
    def scene(self) -> SceneView:
        if self._scene is None:
            raise RuntimeError("reset the env before reading its scene")
        return self._scene

    def observation(self, instruction: str, *, privileged: bool) -> Observation:
        raw = self._raw
        images = {}
        if self.cameras and self._rendering:
            images = {name: raw[f"{name}_image"][::-1, ::-1].copy() for name in CAMERAS if f"{name}_image" in raw}
        return Observation(
            instruction=instruction,
            eef_pos=np.asarray(raw["robot0_eef_pos"]),
            eef_quat=np.asarray(raw["robot0_eef_quat"]),
            gripper_qpos=np.asarray(raw["robot0_gripper_qpos"]),
            images=images,
            scene=self._scene if privileged else None,
            raw=raw,
        )

    def close(self) -> None:
        env, self._env = getattr(self, "_env", None), None
        if env is not None:
            env.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
