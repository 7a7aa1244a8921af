"""robosuite's OSC_POSE law and Panda gripper mapping for one substep, compiled with numba.

robosuite already compiles ``opspace_matrices``, ``orientation_error`` and ``nullspace_torques``
with numba (its macro ``ENABLE_NUMBA``); this kernel calls those same compiled functions and does
the remaining few vector operations of ``OSC.run_controller``, ``Controller.update`` and
``Manipulator.grip_action`` in the same order, so the torques are the same bits as robosuite's
given the same state (``tests/test_sim_paths.py`` checks that on whole trajectories). What it
saves is the Python: a substep's controller costs about as much as MuJoCo's position stage
when it runs as robosuite's object graph.

``begin`` and ``substeps`` run a control step's substeps in one compiled loop: MuJoCo's own
``mj_step1``, ``mj_forwardSkip``, ``mj_jacSite``, ``mj_fullM`` and ``mj_step2`` from the
library the Python bindings load, called by symbol on the bindings' model and data, with the
law above between the two halves. The same C functions run on the same memory in the same
order as ``fast_step``'s Python loop, so the bits are the same; what goes is ~12 us of Python
and binding calls a substep. One difference the caller must handle: a MuJoCo error (an
exhausted arena) inside the loop ends the process instead of raising ``mujoco.FatalError``
(the bindings install their error handler only around their own calls).
"""

from __future__ import annotations

import glob
import os

import llvmlite.binding as llvm
import mujoco
import numba
import numpy as np
from numba import types
from robosuite.utils.control_utils import (
    nullspace_torques,
    opspace_matrices,
    orientation_error,
)

# Compiled once per machine into __pycache__ (numba's cache=True), then loaded in ~0.1 s; this
# module is imported only when a fast stepper is bound.

@numba.njit(cache=True)
def read_state(site_xpos, site_xmat, qpos, qvel, jacp, jacr, full_mass, qpos_index, qvel_index,
               ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass):
    """Controller.update after its forward pass, into preallocated buffers. The Jacobians and
    the mass matrix are Fortran-ordered, as robosuite's column indexing leaves them: the
    layout picks which BLAS and LAPACK paths ``opspace_matrices`` takes, and so its bits."""
    ee_pos[:] = site_xpos
    ee_ori_mat[:, :] = site_xmat.reshape((3, 3))
    ee_vel[0:3] = np.dot(jacp, qvel)
    ee_vel[3:6] = np.dot(jacr, qvel)
    for k in range(qpos_index.shape[0]):
        joint_pos[k] = qpos[qpos_index[k]]
    for k in range(qvel_index.shape[0]):
        joint_vel[k] = qvel[qvel_index[k]]
        j_pos[:, k] = jacp[:, qvel_index[k]]
        j_ori[:, k] = jacr[:, qvel_index[k]]
        j_full[0:3, k] = jacp[:, qvel_index[k]]
        j_full[3:6, k] = jacr[:, qvel_index[k]]
        for r in range(qvel_index.shape[0]):
            mass[r, k] = full_mass[qvel_index[r], qvel_index[k]]

@numba.njit(cache=True)
def torques(ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass, qfrc_bias, qvel_index,
            goal_pos, goal_ori, kp, kd, initial_joint, low, high, ctrl, arm_actuators,
            grip_current, grip_delta, grip_bias, grip_weight, grip_actuators):
    """OSC.run_controller (fixed impedance, uncoupled, no interpolator), the torque clip and
    the Panda gripper's step toward open or closed, written into ``ctrl``; returns the torques."""
    ori_error = orientation_error(goal_ori.copy(), ee_ori_mat)
    position_error = goal_pos.copy() - ee_pos
    desired_force = np.multiply(position_error, kp[0:3]) + np.multiply(-ee_vel[0:3], kd[0:3])
    desired_torque = np.multiply(ori_error, kp[3:6]) + np.multiply(-ee_vel[3:6], kd[3:6])
    _lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(mass, j_full, j_pos, j_ori)
    wrench = np.concatenate((np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)))
    bias = np.empty(qvel_index.shape[0])
    for k in range(qvel_index.shape[0]):
        bias[k] = qfrc_bias[qvel_index[k]]
    out = np.dot(j_full.T, wrench) + bias
    out += nullspace_torques(mass, nullspace_matrix, initial_joint, joint_pos, joint_vel)
    out = np.minimum(np.maximum(out, low), high)
    grip = np.minimum(np.maximum(grip_current + grip_delta, -1.0), 1.0)
    grip_current[:] = grip
    applied = grip_bias + grip_weight * grip
    for k in range(grip_actuators.shape[0]):
        ctrl[grip_actuators[k]] = applied[k]
    for k in range(arm_actuators.shape[0]):
        ctrl[arm_actuators[k]] = out[k]
    return out


def _mujoco_library() -> str | None:
    found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    return found[0] if found else None


MUJOCO_LIBRARY = _mujoco_library()
if MUJOCO_LIBRARY is not None:  # the symbols the compiled loop links to, by name (so numba can cache it)
    llvm.load_library_permanently(MUJOCO_LIBRARY)
# pointers travel as integers (mjModel*, mjData*, mjtNum*): the same registers on x86-64 and arm64
_mj_step1 = types.ExternalFunction("mj_step1", types.void(types.intp, types.intp))
_mj_step2 = types.ExternalFunction("mj_step2", types.void(types.intp, types.intp))
_mj_forward_skip = types.ExternalFunction("mj_forwardSkip",
                                          types.void(types.intp, types.intp, types.int32, types.int32))
_mj_jac_site = types.ExternalFunction("mj_jacSite",
                                      types.void(types.intp, types.intp, types.intp, types.intp, types.int32))
_mj_full_m = types.ExternalFunction("mj_fullM", types.void(types.intp, types.intp, types.intp))
_VEL_STAGE = int(mujoco.mjtStage.mjSTAGE_VEL)


@numba.njit(cache=True)
def begin(m, d, update, extra, site, jacp, jacr, full_mass, qM, site_xpos, site_xmat, qpos, qvel, qpos_index,
          qvel_index, ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass):
    """A substep's first half: the position and velocity stages, robosuite's extra forward
    passes (``extra`` of them, path ``exact``; one fewer when the controller does not update),
    and the controller's reading when it updates."""
    _mj_step1(m, d)
    for _ in range(min(extra, 1 + update)):
        _mj_forward_skip(m, d, _VEL_STAGE, 1)  # sensors: step2 recomputes them
    if update:
        _mj_jac_site(m, d, jacp.ctypes.data, jacr.ctypes.data, site)
        _mj_full_m(m, full_mass.ctypes.data, qM.ctypes.data)
        read_state(site_xpos, site_xmat, qpos, qvel, jacp, jacr, full_mass, qpos_index, qvel_index,
                   ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass)


@numba.njit(cache=True)
def substeps(m, d, first, stop, begun, extra, site, jacp, jacr, full_mass, qM, site_xpos, site_xmat, qpos, qvel,
             qpos_index, qvel_index, ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass,
             qfrc_bias, goal_pos, goal_ori, kp, kd, initial_joint, low, high, ctrl, arm_actuators,
             grip, grip_delta, grip_bias, grip_weight, grip_actuators, applied):
    """Substeps ``first`` to ``stop - 1`` (``first``'s first half already run when ``begun``):
    every later substep updates the controller, as robosuite's do; the last torques go to
    ``applied``."""
    for i in range(first, stop):
        if i > first or not begun:
            begin(m, d, True, extra, site, jacp, jacr, full_mass, qM, site_xpos, site_xmat, qpos, qvel, qpos_index,
                  qvel_index, ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass)
        applied[:] = torques(ee_pos, ee_ori_mat, ee_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass, qfrc_bias,
                             qvel_index, goal_pos, goal_ori, kp, kd, initial_joint, low, high, ctrl, arm_actuators,
                             grip, grip_delta, grip_bias, grip_weight, grip_actuators)
        _mj_step2(m, d)
