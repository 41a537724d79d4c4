"""robosuite 1.5's controller substep for our one configuration, without its bookkeeping.

robosuite steps the simulation 25 times per 20 Hz control step and runs the arm's
operational-space controller (OSC) at every one of those substeps: the torques follow the
arm's state at 500 Hz, the goal is set once per control step. On 2 cores the Python around
that computation (name lookups, action-dimension checks, eight Jacobian calls where two
give the same numbers, two reads of the base frame) took about two thirds of an env step
(cProfile of a Coffee rollout: 5.9 of 8.5 s in `robot.control`, 1.4 s in MuJoCo itself).

`substep(env)` does what `robot.control(action, policy_step=False)` does for the
configuration every task here uses (one Panda arm, OSC_POSE on deltas in the base frame,
fixed impedance, uncoupled position and orientation, no interpolators, SimpleGrip, "lite
physics"), with the same floating-point operations in the same order, robosuite's own
numba kernels for the OSC matrices, and the same controller state left behind. Nothing
about the control changes: tests/test_lean_control.py steps two envs side by side, one
through robosuite's path and one through this, and requires the simulation states to be
bitwise equal. The first substep of each control step (where the new goal is set) still
goes through robosuite's controllers (`policy_step`, on the compiled path without the robot's
proprioceptive history). Any other configuration falls back to robosuite
(`supported(env)` is False).

`substep` is the computation written out in numpy, to read. `control_step_compiled`, the one an
env runs, is the same arithmetic in one numba kernel, and it runs all 24 substeps of a control
step, MuJoCo's own C functions included, in one compiled call (the env's `lean="python"` runs the
numpy substep instead; bench/env_speed.py compares them).
"""
import inspect
import os

import llvmlite.binding
import mujoco
import numba
import numpy as np
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error


PATHS = {"compiled": True, "python": "python", "robosuite": False}   # PDS_LEAN's names -> the env's `lean`


def default():
    """The env's `lean` when none is given: the compiled path, or the one the PDS_LEAN environment variable
    names (bench/cell_timings.py's `--lean` sets it, so the worker processes a whole cell spawns run it too)."""
    name = os.environ.get("PDS_LEAN", "compiled")
    if name not in PATHS:
        raise ValueError(f"PDS_LEAN={name!r} names no substep path; unset it or use one of: {', '.join(PATHS)}.")
    return PATHS[name]


def supported(env):
    """True when `substep` reproduces robosuite's `robot.control` for this env's controllers."""
    if len(env.robots) != 1 or not env.lite_physics:
        return False
    robot = env.robots[0]
    parts = robot.composite_controller.part_controllers
    if list(parts) != ["right", "right_gripper"] or not all(robot._enabled_parts.get(p, False) for p in parts):
        return False
    arm, grip = parts["right"], parts["right_gripper"]
    return (type(arm) is OperationalSpaceController and type(grip) is SimpleGripController
            and arm.input_type == "delta" and arm.input_ref_frame == "base" and arm.impedance_mode == "fixed"
            and arm.uncoupling and arm.interpolator_pos is None and arm.interpolator_ori is None
            and isinstance(arm.ref_name, str) and arm.lite_physics
            and grip.interpolator is None and grip.use_action_scaling and grip.goal_qvel is not None)


def as_index(index):
    """A contiguous index list as a slice (the same elements, read without a copy), else an array."""
    index = list(index)
    if index == list(range(index[0], index[-1] + 1)):
        return slice(index[0], index[-1] + 1)
    return np.array(index)


class Ids:
    """The ids and index arrays one robot's substep needs, looked up once per loaded model."""

    def __init__(self, env):
        robot = env.robots[0]
        self.arm = robot.composite_controller.part_controllers["right"]
        self.grip = robot.composite_controller.part_controllers["right_gripper"]
        m = env.sim.model
        self.model = m._model
        self.ref = m.site_name2id(self.arm.ref_name)
        self.base = m.site_name2id(f"{self.arm.naming_prefix}{self.arm.part_name}_center")
        self.qvel, self.qpos = as_index(self.arm.qvel_index), as_index(self.arm.qpos_index)
        self.qvel_list = list(self.arm.qvel_index)
        nv = self.model.nv
        self.jacp, self.jacr, self.mass = np.zeros((3, nv)), np.zeros((3, nv)), np.zeros((nv, nv))   # overwritten whole
        self.grip_qpos, self.grip_qvel = as_index(self.grip.qpos_index), as_index(self.grip.qvel_index)
        ctrl_range = np.stack([self.grip.actuator_min, self.grip.actuator_max], axis=-1)   # SimpleGrip's scaling
        self.grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        self.act = {p: robot._ref_actuators_indexes_dict[p] for p in ("right", "right_gripper")}
        self.low = {p: m.actuator_ctrlrange[i, 0] for p, i in self.act.items()}
        self.high = {p: m.actuator_ctrlrange[i, 1] for p, i in self.act.items()}
        # the compiled substep's: index arrays, the base site's Jacobians apart from the reference site's
        as_ints = lambda index: np.ascontiguousarray(np.arange(nv)[index] if isinstance(index, slice) else index, np.int64)
        self.qvel_ids, self.qpos_ids = as_ints(self.qvel), as_ints(self.qpos)
        self.grip_qpos_ids, self.grip_qvel_ids = as_ints(self.grip_qpos), as_ints(self.grip_qvel)
        self.act_ids = {p: as_ints(i) for p, i in self.act.items()}
        self.jacp_base, self.jacr_base = np.zeros((3, nv)), np.zeros((3, nv))


def policy_step(env, ids, action):
    """The first substep of a control step, up to its torques: what robosuite's `robot.control(action,
    policy_step=True)` does (the new goal, the torques, the clipped controls), through robosuite's own
    controller calls.

    DEVIATION (the compiled path, `lean=True`, only): the robot's proprioceptive history (its recent_* buffers
    of qpos, actions, torques and the eef's pose, velocity, acceleration and force-torque) is not recorded.
    It feeds only robosuite's energy and force-torque integrals (`js_energy`, `ee_ft_integral`, read by its
    Wipe task), which no observation, reward or task here reads, and its ten-step averages cost about as much
    as the torques. The simulation is the same bit for bit (tests/test_lean_control.py)."""
    robot = env.robots[0]
    if len(action) != robot.action_dim:
        raise AssertionError(f"environment got invalid action dimension -- expected {robot.action_dim}, got {len(action)}")
    controllers = robot.composite_controller
    controllers.update_state()
    controllers.set_goal(action)
    ctrl = env.sim.data.ctrl
    for part, applied in controllers.run_controller(robot._enabled_parts).items():
        ctrl[ids.act[part]] = np.clip(applied, ids.low[part], ids.high[part])


def substep(env, ids):
    """robosuite's `robot.control(action, policy_step=False)`: OSC torques and gripper command
    from the arm's state now, clipped to the actuators' ranges and written to `ctrl`."""
    d = env.sim.data._data
    arm, grip = ids.arm, ids.grip
    # composite_controller.update_state(): the controller's origin is the arm's base site
    arm.origin_pos = np.array(d.site_xpos[ids.base])
    arm.origin_ori = np.array(d.site_xmat[ids.base].reshape([3, 3]))
    # OSC.update(): reference site pose, velocity and Jacobians; joints; mass matrix
    jacp, jacr = ids.jacp, ids.jacr
    mujoco.mj_jacSite(ids.model, d, jacp, jacr, ids.ref)       # one call: robosuite makes four, same numbers
    qvel = d.qvel
    arm.ref_pos[:] = d.site_xpos[ids.ref]
    arm.ref_ori_mat[:, :] = d.site_xmat[ids.ref].reshape([3, 3])
    arm.ref_pos_vel[:] = np.dot(jacp, qvel)
    arm.ref_ori_vel[:] = np.dot(jacr, qvel)
    arm.J_pos[:, :] = jacp[:, ids.qvel]
    arm.J_ori[:, :] = jacr[:, ids.qvel]
    arm.J_full[:3], arm.J_full[3:] = arm.J_pos, arm.J_ori
    arm.joint_pos = d.qpos[ids.qpos].copy()
    arm.joint_vel = qvel[ids.qvel].copy()
    mass = ids.mass
    mujoco.mj_fullM(ids.model, mass, d.qM)
    # robosuite's own indexing: its result's memory layout (not C order) decides which compiled
    # kernel opspace_matrices runs, and with it the last bits of the torques
    arm.mass_matrix = mass[ids.qvel_list, :][:, ids.qvel_list]
    # OSC.run_controller(): F = kp e + kd (v_base - v), decoupled by Lambda, J^T F + gravity + nullspace
    desired_pos = arm.origin_pos + np.dot(arm.origin_ori, arm.goal_pos)
    ori_error = orientation_error(np.dot(arm.origin_ori, arm.goal_ori), arm.ref_ori_mat)
    mujoco.mj_jacSite(ids.model, d, jacp, jacr, ids.base)     # the base site's (the arrays are reused)
    force = (desired_pos - arm.ref_pos) * arm.kp[0:3] + -(arm.ref_pos_vel - np.dot(jacp, qvel)) * arm.kd[0:3]
    torque = ori_error * arm.kp[3:6] + -(arm.ref_ori_vel - np.dot(jacr, qvel)) * arm.kd[3:6]
    _, lambda_pos, lambda_ori, nullspace = opspace_matrices(arm.mass_matrix, arm.J_full, arm.J_pos, arm.J_ori)
    wrench = np.concatenate([np.dot(lambda_pos, force), np.dot(lambda_ori, torque)])
    arm.torques = np.dot(arm.J_full.T, wrench) + d.qfrc_bias[ids.qvel]
    arm.torques += nullspace_torques(arm.mass_matrix, nullspace, arm.initial_joint, arm.joint_pos, arm.joint_vel)
    arm.new_update = True
    # SimpleGrip.run_controller(): the goal velocity mapped onto the actuators' range
    grip.joint_pos = d.qpos[ids.grip_qpos].copy()
    grip.joint_vel = qvel[ids.grip_qvel].copy()
    grip.vels = ids.grip_bias + ids.grip_weight * np.array(grip.goal_qvel)
    grip.new_update = True
    # robot.control(): clip to the actuators' ranges
    for part, applied in (("right", arm.torques), ("right_gripper", grip.vels)):
        d.ctrl[ids.act[part]] = np.minimum(np.maximum(applied, ids.low[part]), ids.high[part])   # np.clip's numbers


# ---------------------------------------------------------------------------- the same substep, compiled
# `substep` above spends most of its time in Python between about forty small numpy calls. `_osc_kernel` does
# everything after its three MuJoCo calls (two Jacobians, the mass matrix) in one numba kernel, with the same operations in
# the same order: the products through the same BLAS routines numpy calls (numba's np.dot calls BLAS too; for
# these shapes and layouts they agree bit for bit, tests/test_lean_control.py), robosuite's own numba kernels
# called with the argument layouts `substep` gives them (the mass matrix Fortran-ordered), and no FMA
# contraction (numba does not fuse without fastmath). The controller is left in the state `substep` leaves.
@numba.njit(cache=True)
def _osc_kernel(site_xpos, site_xmat, qpos, qvel, qfrc_bias, ctrl, mass_full, jacp, jacr, jacp_base, jacr_base,
                ref, base, qvel_ids, qpos_ids, goal_pos, goal_ori, kp, kd, initial_joint,
                ref_pos, ref_ori_mat, ref_pos_vel, ref_ori_vel, J_pos, J_ori, J_full,
                grip_qpos_ids, grip_qvel_ids, grip_bias, grip_weight, grip_goal_qvel,
                act_arm, low_arm, high_arm, act_grip, low_grip, high_grip):
    n = len(qvel_ids)
    origin_pos = site_xpos[base].copy()
    origin_ori = site_xmat[base].copy().reshape((3, 3))
    for i in range(3):
        ref_pos[i] = site_xpos[ref, i]
        for j in range(3):
            ref_ori_mat[i, j] = site_xmat[ref, 3 * i + j]
    ref_pos_vel[:] = np.dot(jacp, qvel)
    ref_ori_vel[:] = np.dot(jacr, qvel)
    for i in range(3):
        for j in range(n):
            J_pos[i, j] = jacp[i, qvel_ids[j]]
            J_ori[i, j] = jacr[i, qvel_ids[j]]
    J_full[:3] = J_pos
    J_full[3:] = J_ori
    joint_pos, joint_vel = np.empty(n), np.empty(n)
    for j in range(n):
        joint_pos[j] = qpos[qpos_ids[j]]
        joint_vel[j] = qvel[qvel_ids[j]]
    mass_matrix = np.empty((n, n)).T          # Fortran order, as robosuite's indexing leaves it
    for i in range(n):
        for j in range(n):
            mass_matrix[i, j] = mass_full[qvel_ids[i], qvel_ids[j]]
    desired_pos = origin_pos + np.dot(origin_ori, goal_pos)
    ori_error = orientation_error(np.dot(origin_ori, goal_ori), ref_ori_mat)
    force = (desired_pos - ref_pos) * kp[0:3] + -(ref_pos_vel - np.dot(jacp_base, qvel)) * kd[0:3]
    torque = ori_error * kp[3:6] + -(ref_ori_vel - np.dot(jacr_base, qvel)) * kd[3:6]
    _, lambda_pos, lambda_ori, nullspace = opspace_matrices(mass_matrix, J_full, J_pos, J_ori)
    wrench = np.concatenate((np.dot(lambda_pos, force), np.dot(lambda_ori, torque)))
    bias = np.empty(n)
    for j in range(n):
        bias[j] = qfrc_bias[qvel_ids[j]]
    torques = np.dot(J_full.T, wrench) + bias
    torques += nullspace_torques(mass_matrix, nullspace, initial_joint, joint_pos, joint_vel)
    grip_pos, grip_vel = np.empty(len(grip_qpos_ids)), np.empty(len(grip_qvel_ids))
    for j in range(len(grip_qpos_ids)):
        grip_pos[j] = qpos[grip_qpos_ids[j]]
    for j in range(len(grip_qvel_ids)):
        grip_vel[j] = qvel[grip_qvel_ids[j]]
    vels = grip_bias + grip_weight * grip_goal_qvel
    for j in range(len(act_arm)):
        ctrl[act_arm[j]] = min(max(torques[j], low_arm[j]), high_arm[j])
    for j in range(len(act_grip)):
        ctrl[act_grip[j]] = min(max(vels[j], low_grip[j]), high_grip[j])
    return origin_pos, origin_ori, joint_pos, joint_vel, mass_matrix, torques, grip_pos, grip_vel, vels


OSC_ARGS = tuple(inspect.signature(_osc_kernel.py_func).parameters)   # the kernel's arguments, by name


def bind(env, ids):
    """The compiled kernel's arguments, gathered once per control step (after robosuite has set the goal,
    which may give the controller new arrays): the env's MuJoCo buffers, the controller's gains, goal and
    state arrays it writes into, and the ids' index arrays, in `_osc_kernel`'s order (by name)."""
    d, arm, grip = env.sim.data._data, ids.arm, ids.grip
    named = dict(site_xpos=d.site_xpos, site_xmat=d.site_xmat, qpos=d.qpos, qvel=d.qvel, qfrc_bias=d.qfrc_bias,
                 ctrl=d.ctrl, mass_full=ids.mass, jacp=ids.jacp, jacr=ids.jacr, jacp_base=ids.jacp_base,
                 jacr_base=ids.jacr_base, ref=ids.ref, base=ids.base, qvel_ids=ids.qvel_ids, qpos_ids=ids.qpos_ids,
                 goal_pos=arm.goal_pos, goal_ori=arm.goal_ori, kp=arm.kp, kd=arm.kd, initial_joint=arm.initial_joint,
                 ref_pos=arm.ref_pos, ref_ori_mat=arm.ref_ori_mat, ref_pos_vel=arm.ref_pos_vel,
                 ref_ori_vel=arm.ref_ori_vel, J_pos=arm.J_pos, J_ori=arm.J_ori, J_full=arm.J_full,
                 grip_qpos_ids=ids.grip_qpos_ids, grip_qvel_ids=ids.grip_qvel_ids, grip_bias=ids.grip_bias,
                 grip_weight=ids.grip_weight, grip_goal_qvel=np.asarray(grip.goal_qvel, np.float64),
                 act_arm=ids.act_ids["right"], low_arm=ids.low["right"], high_arm=ids.high["right"],
                 act_grip=ids.act_ids["right_gripper"], low_grip=ids.low["right_gripper"],
                 high_grip=ids.high["right_gripper"])
    ids.args = tuple(named[k] for k in OSC_ARGS)
    ids.data = d


# ---------------------------------------------------------------------------- a whole control step, compiled
# The env step's remaining Python was the loop around the substeps: per substep, robosuite's step1 and step2
# wrappers, the env's _pre_action, three MuJoCo calls and the kernel's dispatch with its 38 arguments. The loop
# below makes the same calls in the same order from compiled code: MuJoCo's C functions by their symbols in
# the very library the Python bindings load (libmujoco), so the physics is the same code on the same data.
# DEVIATION (from the Python bindings): a MuJoCo fatal error (mju_error) inside this loop ends the process
# with MuJoCo's "ERROR: ..." line instead of raising mujoco.FatalError. Nothing catches that error anywhere
# in this project, so a run that hit one stopped either way (journals keep the finished attempts).
llvmlite.binding.load_library_permanently(
    os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}"))
_ADDRESS = numba.types.intp            # a C pointer (mjModel*, mjData*, mjtNum*), passed as its address
_mj_step1 = numba.types.ExternalFunction("mj_step1", numba.types.void(_ADDRESS, _ADDRESS))
_mj_step2 = numba.types.ExternalFunction("mj_step2", numba.types.void(_ADDRESS, _ADDRESS))
_mj_jacSite = numba.types.ExternalFunction(
    "mj_jacSite", numba.types.void(_ADDRESS, _ADDRESS, _ADDRESS, _ADDRESS, numba.types.intc))
_mj_fullM = numba.types.ExternalFunction("mj_fullM", numba.types.void(_ADDRESS, _ADDRESS, _ADDRESS))


# where the substep's MuJoCo outputs sit in `bind`'s tuple (compile-time constants for numba)
_MASS, _JACP, _JACR, _JACP_BASE, _JACR_BASE, _REF, _BASE = (
    OSC_ARGS.index(k) for k in ("mass_full", "jacp", "jacr", "jacp_base", "jacr_base", "ref", "base"))


@numba.njit(cache=True)
def _substep_kernel(model, data, qM, args):
    """One substep after its mj_step1: `substep`'s three MuJoCo calls, then the OSC kernel."""
    mass, jacp, jacr = args[_MASS], args[_JACP], args[_JACR]
    jacp_base, jacr_base, ref, base = args[_JACP_BASE], args[_JACR_BASE], args[_REF], args[_BASE]
    _mj_jacSite(model, data, jacp.ctypes.data, jacr.ctypes.data, ref)
    _mj_jacSite(model, data, jacp_base.ctypes.data, jacr_base.ctypes.data, base)
    _mj_fullM(model, mass.ctypes.data, qM.ctypes.data)
    return _osc_kernel(*args)


@numba.njit(cache=True)
def _control_kernel(model, data, substeps, qM, args):
    """The rest of a control step whose first substep robosuite has run up to its torques: that substep's
    mj_step2, then `substeps - 1` times mj_step1, the lean substep, mj_step2. The last substep's controller
    state is returned."""
    _mj_step2(model, data)
    for _ in range(substeps - 1):
        _mj_step1(model, data)
        out = _substep_kernel(model, data, qM, args)
        _mj_step2(model, data)
    return out


def control_step_compiled(env, ids, substeps):
    """What the env's substep loop does after robosuite's first substep has set the goal and its torques:
    that substep's mj_step2 and the other `substeps - 1` substeps through `substep`'s arithmetic, all in one
    compiled call (the same numbers, bit for bit). `bind` has gathered the kernel's arguments."""
    arm, grip, d = ids.arm, ids.grip, ids.data
    (arm.origin_pos, arm.origin_ori, arm.joint_pos, arm.joint_vel, arm.mass_matrix, arm.torques,
     grip.joint_pos, grip.joint_vel, grip.vels) = _control_kernel(ids.model._address, d._address, substeps,
                                                                  d.qM, ids.args)
    arm.new_update = grip.new_update = True
