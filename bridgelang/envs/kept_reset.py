"""A reset that keeps the compiled model: LIBERO's hard reset without the rebuild.

robosuite's hard reset (every LIBERO reset) assembles the MJCF model in Python and compiles it
from XML again (``_load_model``, ``_initialize_sim``): about 0.5-0.9 s an episode here. For one
task the model it compiles is the same every time; what differs per case is drawn afterwards,
in ``_reset_internal`` (the fixtures' seeded placement, written into the model's body poses;
the movable objects' poses and the robot's joints, into the simulator state), and the init
state then overwrites the simulator state.

``kept`` keeps the compiled model of the env's first hard reset and, at every later reset,
puts back every field the episode may have changed (``KeptModel``: a copy of the freshly
compiled model's arrays and options, restored in place; the compiled assets excepted, below),
and the one piece of Python state a rebuild renews that an episode changes (the gripper model's
running action, which robosuite's grippers integrate step by step), resets the simulator's data
as a fresh one is made (``mj_resetData``, then ``mj_forward`` as ``_initialize_sim`` does), and runs the
same ``_reset_internal`` and observation steps robosuite's reset runs after a rebuild. The
global random draws are the same, since ``_load_model`` draws none (a test checks the generators
after it), so the seeded placement is the same. Whether the episode is then identical to one
after LIBERO's full reset is measured, not assumed: the determinism tests compare the two on
every task.

The compiled assets (textures, mesh geometry and the meshes' bounding-volume trees:
``ASSET_ARRAYS``) are neither copied nor restored: they are ~220 MB of a LIBERO model, 96% of its
arrays, copying them was ~20 ms of every reset, and nothing in robosuite, LIBERO or this project
writes them after compiling (LIBERO's visual changes write colours and poses, which are restored).
``tests/test_determinism.py`` plays episodes and finds them as compiled.
"""

from __future__ import annotations

import copy

import numpy as np

RESETS = ("full", "kept")
DEFAULT_RESET = "kept"
# The reset paths that play LIBERO's own trajectories, bit for bit (the determinism tests, and the
# four-suite table replayed to the committed baseline's hashes): a run's config hash leaves the
# path out, so a baseline recorded with either gates the other. A path that changed trajectories
# would not be listed, and would be hashed.
SAME_TRAJECTORIES = ("full", "kept")
# model arrays (by name prefix) that only compiling writes: textures, meshes, their BVH trees
ASSET_ARRAYS = ("tex_data", "mesh_", "bvh_")


def check_reset(reset: str) -> str:
    if reset not in RESETS:
        raise ValueError(f"unknown reset path {reset!r}; expected one of {', '.join(RESETS)} "
                         "(full: LIBERO's hard reset, the model rebuilt; kept: the compiled model kept)")
    return reset


class KeptModel:
    """The freshly compiled model's values, captured at the env's hard reset and restored later."""

    def __init__(self):
        self._arrays: dict[str, np.ndarray] | None = None
        self._structs: dict[str, object] = {}
        self._model = None

    @classmethod
    def watch(cls, inner) -> "KeptModel":
        """Capture the model every time robosuite compiles one (``_initialize_sim``) on ``inner``."""
        kept = cls()
        compile_sim = inner._initialize_sim

        def initialize_and_capture(*args, **kwargs):
            compile_sim(*args, **kwargs)
            kept.capture(inner.sim.model._model)

        inner._initialize_sim = initialize_and_capture
        return kept

    @property
    def ready(self) -> bool:
        return self._arrays is not None

    def capture(self, model) -> None:
        self._model = model
        self._arrays = {name: np.array(value, copy=True) for name, value in _arrays(model)}
        self._structs = {name: copy.copy(getattr(model, name)) for name in ("opt", "vis", "stat")}

    def restore(self, model) -> None:
        if model is not self._model:
            raise RuntimeError("the kept model is not the env's model: it was rebuilt without being captured")
        for name, saved in self._arrays.items():
            getattr(model, name)[...] = saved
        for name, saved in self._structs.items():
            _copy_struct(saved, getattr(model, name))

    def reset(self, inner) -> dict:
        """robosuite's ``reset()`` for a kept model: what follows ``_load_model`` and
        ``_initialize_sim`` in a hard reset, with the model put back as compiled."""
        self.restore(inner.sim.model._model)
        for robot in inner.robots:  # a rebuild makes a new gripper model, whose action starts at zero
            if getattr(robot, "gripper", None) is not None:
                robot.gripper.current_action = np.zeros(robot.gripper.dof)
        inner.sim.reset()
        inner.sim.forward()  # a freshly compiled sim is forwarded once (_initialize_sim)
        inner.initialize_time(inner.control_freq)
        inner._reset_internal()
        inner.sim.forward()
        inner._obs_cache = {}
        inner.visualize(vis_settings={vis: False for vis in inner._visualizations})
        return inner._get_observations(force_update=True)


def _arrays(model):
    """The model's writable arrays, the compiled assets left out."""
    for name in dir(model):
        if name.startswith("_") or name.startswith(ASSET_ARRAYS):
            continue
        value = getattr(model, name, None)
        if isinstance(value, np.ndarray) and value.flags.writeable:
            yield name, value


def _copy_struct(source, target) -> None:
    for name in dir(source):
        if name.startswith("_"):
            continue
        value = getattr(source, name)
        if callable(value):
            continue
        current = getattr(target, name)
        if isinstance(current, np.ndarray):
            current[...] = value
        elif _is_struct(current):
            _copy_struct(value, current)
        else:
            try:
                setattr(target, name, value)
            except AttributeError:  # read-only
                pass


def _is_struct(value) -> bool:
    return type(value).__module__.startswith("mujoco") and not isinstance(value, (int, float, str, bytes))
