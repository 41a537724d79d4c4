"""MimicGen's data generation (Mandlekar et al., CoRL 2023), the pieces it is built from.

MimicGen makes its 1000-demo datasets (the paper's, Sec. V-A) from about 10 source demos.
Each source demo is split into object-centric subtask segments at its subtask termination
signals; for a new scene, each subtask replays a source segment whose end-effector target
poses are carried into the new pose of the subtask's reference object,

    T_W_C' = T_W_O' . (T_W_O)^-1 . T_W_C        (C: eef, O: object in the source, O': now)

with a linear interpolation from where the robot is to the segment's first pose, action
noise, and the source's gripper actions; an episode that fails is discarded.

This file holds the geometry and the segmentation, each a pure function tested against an
independent computation (tests/test_mimicgen.py). The generator that runs them in the
simulator, `python 01_data.py generate`, is the MimicGen-generation issue's next step.

Sections
  1. Poses: 4x4 homogeneous transforms from positions and xyzw quaternions
  2. The object-centric transform of a segment, interpolation between poses, and target
     poses <-> OSC_POSE delta actions
  3. Segmentation of a source demo at its subtask termination signals

Imports numpy and scipy only; imported by nothing yet.
"""
import numpy as np
from scipy.spatial.transform import Rotation, Slerp


# ============================================================================ 1. Poses
def pose(pos, quat_xyzw):
    """(..., 3) positions and (..., 4) xyzw quaternions (robosuite's order) -> (..., 4, 4) poses."""
    pos, quat = np.asarray(pos, float), np.asarray(quat_xyzw, float)
    T = np.zeros(pos.shape[:-1] + (4, 4))
    T[..., :3, :3] = Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(pos.shape[:-1] + (3, 3))
    T[..., :3, 3] = pos
    T[..., 3, 3] = 1.0
    return T


def inverse(T):
    """The inverse of rigid transforms (..., 4, 4): [R^T, -R^T p]."""
    T = np.asarray(T, float)
    out = np.zeros_like(T)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -(R_t @ T[..., :3, 3:])[..., 0]
    out[..., 3, 3] = 1.0
    return out


# ============================================================================ 2. Transform and interpolation
def transform_segment(eef_poses, object_src, object_new):
    # MimicGen: T_W_C' = T_W_O' (T_W_O)^-1 T_W_C for every target pose C of the source segment
    return object_new @ inverse(object_src) @ np.asarray(eef_poses, float)          # (N, 4, 4)


def interpolate(T_from, T_to, steps):
    """`steps` poses from T_from (excluded) to T_to (included): positions linear, rotations by
    slerp, as MimicGen's linear interpolation between segments (its default: 5 steps)."""
    s = np.arange(1, steps + 1) / steps                                             # (steps,)
    pos = (1 - s)[:, None] * T_from[:3, 3] + s[:, None] * T_to[:3, 3]
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_from[:3, :3], T_to[:3, :3]])))(s)
    out = np.tile(np.eye(4), (steps, 1, 1))
    out[:, :3, :3], out[:, :3, 3] = rot.as_matrix(), pos
    return out


OSC_MAX_DPOS, OSC_MAX_DROT = 0.05, 0.5    # robosuite's OSC_POSE output_max: 1 action unit = 5 cm, 0.5 rad


def target_pose(T_eef, action):
    """The pose an OSC_POSE delta action asks for: position + a[:3] 5 cm, and the rotation
    by the axis-angle a[3:6] 0.5 rad applied in the world frame (robosuite's OSC)."""
    out = np.eye(4)
    out[:3, 3] = T_eef[:3, 3] + np.asarray(action[:3]) * OSC_MAX_DPOS
    out[:3, :3] = Rotation.from_rotvec(np.asarray(action[3:6]) * OSC_MAX_DROT).as_matrix() @ T_eef[:3, :3]
    return out


def delta_action(T_eef, T_target):
    """The OSC_POSE delta (6,) that moves from T_eef towards T_target, clipped to [-1, 1]
    (MimicGen's conversion of a target pose to an action)."""
    dpos = (T_target[:3, 3] - T_eef[:3, 3]) / OSC_MAX_DPOS
    drot = Rotation.from_matrix(T_target[:3, :3] @ T_eef[:3, :3].T).as_rotvec() / OSC_MAX_DROT
    return np.clip(np.concatenate([dpos, drot]), -1, 1)


# ============================================================================ 3. Segmentation
def subtask_ends(signals, order, T):
    """MimicGen's subtask boundaries: a subtask ends at the first frame at which its
    termination signal turns on (the index after its first 0 -> 1 step); the last subtask
    ends with the demo. `order`: the plan's steps, the last one's signal not needed."""
    ends = []
    for step in order[:-1]:
        s = np.asarray(signals[step]).astype(int)
        on = np.flatnonzero(np.diff(s) == 1) + 1                                       # 0 -> 1 transitions
        if s[0] == 1 or not len(on):
            raise ValueError(f"signal {step!r} never turns on after frame 0; the demo cannot be split at it")
        ends.append(int(on[0]))
    return ends + [T]


def segments(signals, order, T, offset_range=(0, 0), rng=None):
    """[(start, end)] per subtask, ends moved by an offset drawn from `offset_range` (MimicGen's
    subtask_term_offset_range), kept inside (start, T]; the last end is always T."""
    ends = subtask_ends(signals, order, T)
    lo, hi = offset_range
    if (lo, hi) != (0, 0):
        rng = rng or np.random.default_rng(0)
        ends = [int(e + rng.integers(lo, hi + 1)) for e in ends[:-1]] + [T]
    out, start = [], 0
    for e in ends:
        e = min(max(e, start + 1), T)
        out.append((start, e))
        start = e
    if out[-1][1] != T or any(b <= a for a, b in out):
        raise ValueError(f"subtask boundaries {ends} do not split a demo of {T} frames into non-empty segments")
    return out
