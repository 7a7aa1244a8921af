"""robosuite's control step without the Python around the physics.

robosuite's ``env.step`` runs, per 2 ms substep: ``mj_forward``, the controller (whose
``update`` runs ``mj_forward`` again), then ``mj_step`` (a third forward pass and the Euler
integration), then 25 observables. About 85% of an env step is that Python and those repeated
position stages; the physics itself is 2-4 ms of a 15-25 ms step.

This stepper keeps the physics and the controller law and removes the repetition:

- MuJoCo's ``mj_step1`` (position and velocity stages) / ``mj_step2`` (acceleration stage and
  integration) split is exactly ``mj_step`` for the Euler integrator LIBERO's model uses. The
  controller runs between the two halves, on the kinematics, Jacobian, mass matrix and bias
  forces that ``mj_step1`` computed: the quantities it read after robosuite's forward passes.
- The path ``fast`` solves the contact constraints once per substep, in ``mj_step2``. robosuite
  solves them three times (each forward pass re-solves, warm-started from the one before), and
  the last solve's answer depends on the earlier ones at the solver's tolerance: so ``fast``
  differs from robosuite at about 1e-16 after a step, growing through contacts (measured by
  ``benchmarks/sim_speed.py`` and bounded by ``tests/test_sim_paths.py``).
- The path ``exact`` replays the acceleration stage of robosuite's two extra forward passes
  (``mj_forwardSkip`` from the velocity stage; sensors skipped, ``mj_step2`` computes them):
  the trajectory is then bit-identical to robosuite's.
- The OSC_POSE law is robosuite's, operation for operation (its numba-compiled
  ``opspace_matrices``, the same numpy calls in the same order), so the torques are the same
  bits given the same state. The goal is set by robosuite's own ``set_goal``.
- Observables: robosuite samples each one at the first substep of a sampling period (with its
  float timer that is substep 24 of 25, not the last). The timer is advanced the same way here,
  and only the values this project reads (eef pose, fingers, camera images) are computed, at the
  substep robosuite would have computed them.
- The success check runs once per step instead of three times; it reads the simulator, never
  an observable. The contact test its predicates ask robosuite is ``envs.contacts``'s, the same
  answers over the contact arrays at once.
- A step's substeps run in one compiled loop (``osc_kernel.begin``/``substeps``: MuJoCo's C
  functions and the law, no Python between substeps) and stop only where an observable is
  sampled. ``compiled=False``, or an arena past half full, runs the same calls through the
  Python bindings, with the same bits.
"""

from __future__ import annotations

import numpy as np

from bridgelang.envs.contacts import contact_check

# robosuite's two forward passes before the controller, replayed from the velocity stage
EXTRA_SOLVES = {"fast": 0, "exact": 2}
READ_OBSERVABLES = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")


class UnsupportedEnv(ValueError):
    pass


class FastStepper:
    """Steps one robosuite single-arm OSC_POSE env; re-bind after every hard reset (the model,
    and with it every id, is rebuilt)."""

    def __init__(self, env, path: str, *, read: tuple[str, ...] = READ_OBSERVABLES, compiled: bool = True):
        if path not in EXTRA_SOLVES:
            raise ValueError(f"unknown simulator path {path!r} for the fast stepper: expected one of "
                             f"{', '.join(EXTRA_SOLVES)}")
        self.env = env
        self.path = path
        self.read = tuple(read)
        self.compiled = compiled  # False: every substep through the Python bindings (same bits, slower)
        self.success = False
        self.bind()

    def bind(self) -> None:
        import mujoco
        from robosuite.controllers.osc import OperationalSpaceController

        from bridgelang.envs import osc_kernel

        self._mj = mujoco
        self._read_state, self._torques = osc_kernel.read_state, osc_kernel.torques
        env = self.env
        if len(env.robots) != 1:
            raise UnsupportedEnv(f"the fast stepper drives one robot, this env has {len(env.robots)}")
        robot = env.robots[0]
        ctrl = robot.controller
        if not isinstance(ctrl, OperationalSpaceController) or ctrl.interpolator_pos or ctrl.interpolator_ori:
            raise UnsupportedEnv(f"the fast stepper implements OSC without interpolators, got {ctrl.name}")
        if ctrl.impedance_mode != "fixed" or not ctrl.uncoupling or not ctrl.use_ori:
            raise UnsupportedEnv("the fast stepper implements OSC_POSE with fixed impedance and uncoupling")
        m = env.sim.model._model
        if m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
            raise UnsupportedEnv(f"mj_step1/mj_step2 equal mj_step only for Euler here, model uses {m.opt.integrator}")
        self.robot, self.ctrl, self.gripper = robot, ctrl, robot.gripper
        env.check_contact = contact_check(env)  # what LIBERO's goal predicates ask, vectorised (envs.contacts)
        self.m, self.d = m, env.sim.data._data
        d = self.d
        self.n_substeps = int(env.control_timestep / env.model_timestep)
        self.site = env.sim.model.site_name2id(ctrl.eef_name)
        self.qpos_index = np.asarray(ctrl.qpos_index, dtype=np.int64)
        self.qvel_index = np.asarray(ctrl.qvel_index, dtype=np.int64)
        self.arm_actuators = np.asarray(robot._ref_joint_actuator_indexes, dtype=np.int64)
        low, high = robot.torque_limits
        self.torque_low, self.torque_high = np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)
        self.grip_actuators = np.array([env.sim.model.actuator_name2id(a) for a in self.gripper.actuators], dtype=np.int64)
        ctrl_range = env.sim.model.actuator_ctrlrange[self.grip_actuators]
        self.grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        self.grip_step = np.array([-1.0, 1.0]) * self.gripper.speed
        self.control_dim = ctrl.control_dim
        # MjData's arrays, viewed once: a hard reset builds a new MjData, and bind runs again
        self._site_xpos, self._site_xmat = d.site_xpos[self.site], d.site_xmat[self.site]
        self._qpos, self._qvel, self._qfrc_bias, self._ctrl = d.qpos, d.qvel, d.qfrc_bias, d.ctrl
        self._jacp, self._jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self._full_mass = np.zeros((m.nv, m.nv))
        self._vel_stage = mujoco.mjtStage.mjSTAGE_VEL
        self._extra = EXTRA_SOLVES[self.path]
        self._kernel, self._kernel_linked = osc_kernel, osc_kernel.MUJOCO_LIBRARY is not None
        self._m_address, self._d_address = m._address, d._address
        # what the controller read at its last update (a reset leaves it from before the init state)
        n = len(self.qvel_index)
        self._ee_pos = np.array(ctrl.ee_pos, dtype=np.float64)
        self._ee_ori_mat = np.array(ctrl.ee_ori_mat, dtype=np.float64).reshape(3, 3).copy()
        self._ee_vel = np.concatenate([ctrl.ee_pos_vel, ctrl.ee_ori_vel]).astype(np.float64)
        self._joint_pos = np.array(ctrl.joint_pos, dtype=np.float64)
        self._joint_vel = np.array(ctrl.joint_vel, dtype=np.float64)
        self._j_pos = np.array(np.reshape(ctrl.J_pos, (3, n)), dtype=np.float64, order="F")
        self._j_ori = np.array(np.reshape(ctrl.J_ori, (3, n)), dtype=np.float64, order="F")
        self._j_full = np.array(np.vstack([self._j_pos, self._j_ori]), order="F")
        self._mass = np.array(np.reshape(ctrl.mass_matrix, (n, n)), dtype=np.float64, order="F")
        self._kp, self._kd = np.asarray(ctrl.kp, dtype=np.float64), np.asarray(ctrl.kd, dtype=np.float64)
        self._initial_joint = np.asarray(ctrl.initial_joint, dtype=np.float64)
        # what the compiled loop reads and writes, in its argument order (bound to this MjData)
        self._reading = (self.site, self._jacp, self._jacr, self._full_mass, d.qM, self._site_xpos, self._site_xmat,
                         self._qpos, self._qvel, self.qpos_index, self.qvel_index, self._ee_pos, self._ee_ori_mat,
                         self._ee_vel, self._joint_pos, self._joint_vel, self._j_pos, self._j_ori, self._j_full,
                         self._mass)

    # --- one env step -------------------------------------------------------------------------

    def step(self, action: np.ndarray) -> dict:
        env = self.env
        if env.done:
            raise ValueError("executing action in terminated episode")
        env.timestep += 1
        arm_action, grip_action = action[: self.control_dim], action[self.control_dim :]
        grip_delta = self.grip_step * np.sign(grip_action)
        # updated in place per substep; robosuite's first step broadcasts its 1-element start
        grip = np.empty(self.grip_step.shape)
        grip[...] = self.gripper.current_action
        sample_at = advance_timers(env._observables, self.n_substeps, env.model_timestep, self.read)
        # robosuite's controller skips its update at a step's first substep when its flag says the
        # last update is current: then it keeps what it read last (after a reset, from before the
        # init state was set), and so does this one; every later substep updates
        update = bool(self.ctrl.new_update)
        substeps = self._compiled_substeps if self.compiled_loop_allowed() else self._python_substeps
        obs, torques = substeps(arm_action, grip, grip_delta, sample_at, update)
        self.robot.torques = torques
        self.gripper.current_action = grip
        self._sync_controller()
        env.cur_time += env.control_timestep
        env._post_process()
        self.success = bool(env._check_success())
        env.done = (env.timestep >= env.horizon) and not env.ignore_done
        return obs

    def compiled_loop_allowed(self) -> bool:
        """Whether this step's substeps run compiled: asked for, linked, and room in the arena. A
        MuJoCo error in the compiled loop would end the process instead of raising, and the one a
        step can hit is an exhausted arena (LIBERO's scenes peak below 1% of theirs); past half
        full, the Python loop, whose errors raise and are recorded with the episode, takes over."""
        return (self.compiled and self._kernel_linked
                and 2 * (self.d.maxuse_arena + self.d.maxuse_stack) < self.m.narena)

    def _compiled_substeps(self, arm_action, grip, grip_delta, sample_at, update) -> tuple[dict, np.ndarray]:
        kernel, m, d, extra, reading = self._kernel, self._m_address, self._d_address, self._extra, self._reading
        kernel.begin(m, d, update, extra, *reading)
        self._set_goal(arm_action)
        applied = np.empty(len(self.arm_actuators))
        law = (self._qfrc_bias, self._goal_pos, self._goal_ori, self._kp, self._kd, self._initial_joint,
               self.torque_low, self.torque_high, self._ctrl, self.arm_actuators, grip, grip_delta,
               self.grip_bias, self.grip_weight, self.grip_actuators, applied)
        obs, first, begun = {}, 0, True
        for sample_substep, names in sample_at:
            kernel.substeps(m, d, first, sample_substep + 1, begun, extra, *reading, *law)
            obs.update(self._sample(names))
            first, begun = sample_substep + 1, False
        kernel.substeps(m, d, first, self.n_substeps, begun, extra, *reading, *law)
        return obs, applied

    def _python_substeps(self, arm_action, grip, grip_delta, sample_at, update) -> tuple[dict, np.ndarray]:
        """The compiled loop's substeps through the Python bindings: the same calls, in order."""
        mj, m, d = self._mj, self.m, self.d
        sample_at, obs = dict(sample_at), {}
        for i in range(self.n_substeps):
            mj.mj_step1(m, d)
            update_now = i > 0 or update
            for _ in range(min(self._extra, 1 + update_now)):
                mj.mj_forwardSkip(m, d, self._vel_stage, 1)  # sensors: step2 recomputes them
            if update_now:
                mj.mj_jacSite(m, d, self._jacp, self._jacr, self.site)
                mj.mj_fullM(m, self._full_mass, d.qM)
                self._read_state(self._site_xpos, self._site_xmat, self._qpos, self._qvel, self._jacp, self._jacr,
                                 self._full_mass, self.qpos_index, self.qvel_index, self._ee_pos, self._ee_ori_mat,
                                 self._ee_vel, self._joint_pos, self._joint_vel, self._j_pos, self._j_ori, self._j_full,
                                 self._mass)
            if i == 0:
                self._set_goal(arm_action)
            torques = self._torques(self._ee_pos, self._ee_ori_mat, self._ee_vel, self._joint_pos, self._joint_vel,
                                    self._j_pos, self._j_ori, self._j_full, self._mass, self._qfrc_bias, self.qvel_index,
                                    self._goal_pos, self._goal_ori, self._kp, self._kd, self._initial_joint,
                                    self.torque_low, self.torque_high, self._ctrl, self.arm_actuators,
                                    grip, grip_delta, self.grip_bias, self.grip_weight, self.grip_actuators)
            mj.mj_step2(m, d)
            if i in sample_at:
                obs.update(self._sample(sample_at[i]))
        return obs, torques

    def _set_goal(self, arm_action) -> None:
        """robosuite's own ``set_goal``, on the kinematics its update would have left."""
        ctrl = self.ctrl
        ctrl.ee_pos, ctrl.ee_ori_mat = self._ee_pos.copy(), self._ee_ori_mat.copy()
        ctrl.new_update = False
        ctrl.set_goal(arm_action)
        self._goal_pos = np.asarray(ctrl.goal_pos, dtype=np.float64)
        self._goal_ori = np.ascontiguousarray(ctrl.goal_ori, dtype=np.float64)

    def _sync_controller(self) -> None:
        """Leave the controller object as robosuite's loop would: its last reading, flag set."""
        c = self.ctrl
        c.ee_pos, c.ee_ori_mat = self._ee_pos.copy(), self._ee_ori_mat.copy()
        c.ee_pos_vel, c.ee_ori_vel = self._ee_vel[:3].copy(), self._ee_vel[3:].copy()
        c.joint_pos, c.joint_vel = self._joint_pos.copy(), self._joint_vel.copy()
        c.J_pos, c.J_ori = self._j_pos.copy(order="F"), self._j_ori.copy(order="F")
        c.J_full = self._j_full.copy(order="F")
        c.mass_matrix = self._mass.copy(order="F")
        c.new_update = True

    # --- observables ----------------------------------------------------------------------------

    def _sample(self, names: list[str]) -> dict:
        cache = self.env._obs_cache
        out = {}
        for name in names:
            ob = self.env._observables[name]
            value = np.array(ob._filter(ob._corrupter(ob._sensor(cache))))
            value = value[0] if len(value.shape) == 1 and value.shape[0] == 1 else value
            ob._current_observed_value = value
            cache[name] = np.array(value)
            out[name] = value
        return out


def advance_timers(observables: dict, n_substeps: int, dt: float, read: tuple[str, ...]) -> list[tuple[int, list[str]]]:
    """Run robosuite's per-substep ``Observable.update`` timers over one env step without
    computing any value; return, for the observables in ``read``, the substep at which robosuite
    would have sampled each (its last sample, if several). Observables reset and stepped
    together share one timer state, so each state is run once."""
    groups: dict[tuple, list] = {}
    for name, ob in observables.items():
        if ob._enabled:
            key = (ob._time_since_last_sample, ob._sampled, ob._sampling_timestep, ob._current_delay)
            groups.setdefault(key, []).append((name, ob))
    at: dict[int, list[str]] = {}
    for (t, sampled, period, delay), members in groups.items():
        samples = []
        for i in range(n_substeps):
            t += dt
            if not sampled and period - delay >= t:
                sampled = True
                samples.append(i)
            if t >= period:
                if not sampled:  # robosuite samples late here, with a warning
                    samples.append(i)
                t %= period
                sampled = False
        for name, ob in members:
            ob._time_since_last_sample, ob._sampled = t, sampled
            if name in read and samples:
                at.setdefault(samples[-1], []).append(name)
    return sorted(at.items())
