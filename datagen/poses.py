"""MimicGen's pieces that need neither the simulator's episodes nor a dataset file: its pose
arithmetic, the segmentation of a source demo, what it records at every step (`datagen_info`) and
the task specs (Mandlekar et al., CoRL 2023; docs/mimicgen.md).

MimicGen carries each source segment into a new scene by the object-centric transform

    T_W_C' = T_W_O' . (T_W_O)^-1 . T_W_C        (C: eef, O: object in the source, O': now)

Sections 1-3 are pure functions, each tested against an independent computation
(tests/test_mimicgen.py); 4 reads an env's poses. datagen/mimicgen.py generates with them, and
01_data.py's Recorder records `datagen_info` through them.

Sections
  1. Poses: 4x4 homogeneous transforms from positions and xyzw quaternions
  2. The object-centric transform of a segment, interpolation between poses, and target
     poses <-> OSC_POSE delta actions
  3. Segmentation of a source demo at its subtask termination signals
  4. datagen_info: what MimicGen records at every step, and the task specs (subtasks and
     their reference objects, from MimicGen's task configs)

Imports numpy and scipy only.
"""
from dataclasses import dataclass
from typing import Optional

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
    subtask_term_offset_range: one (lo, hi) for every end, or one per end), kept inside
    (start, T]; the last end is always T."""
    ends = subtask_ends(signals, order, T)
    ranges = [offset_range] * (len(ends) - 1) if np.ndim(offset_range) == 1 else list(offset_range)
    if any(tuple(r) != (0, 0) for r in ranges):
        rng = rng or np.random.default_rng(0)
        ends = [int(e + rng.integers(lo, hi + 1)) for e, (lo, hi) in zip(ends[:-1], ranges)] + [T]
    out, start = [], 0
    for e in ends:
        e = min(max(e, start + 1), T)
        out.append((start, e))
        start = e
    if out[-1][1] != T or any(b <= a for a, b in out):
        raise ValueError(f"subtask boundaries {ends} do not split a demo of {T} frames into non-empty segments")
    return out


# ============================================================================ 4. datagen_info and task specs
@dataclass(frozen=True)
class Subtask:
    """One object-centric subtask of MimicGen's task spec."""
    object: str                 # object_ref: its poses carry the segment into a new scene
    signal: Optional[str]       # subtask_term_signal: the plan step whose 0 -> 1 ends it (None: the last)
    offset: tuple = (0, 0)      # subtask_term_offset_range


def spec(*rows):
    return [Subtask(o, s, tuple(r)) for o, s, r in rows]


# MimicGen's task configs (its configs/robosuite.py), with our plan's step names for the signals;
# `OBJECTS` names each reference object's body in our scenes. push1/push2 (07) are not MimicGen
# tasks: their specs are our choice (behind and against the box, then relative to the goal mark).
OBJECTS = {
    "coffee": {"coffee_pod": "coffee_pod_main", "coffee_machine": "coffee_machine_main"},
    "threading": {"needle": "needle_main", "tripod": "tripod_main"},
    "three_piece_assembly": {"piece_1": "piece_1_main", "piece_2": "piece_2_main", "base": "base_main"},
    "mug_cleanup": {"drawer": "cabinet_drawer", "object": "mug_main"},
    "hammer_cleanup": {"drawer": "cabinet_drawer", "hammer": "hammer_main"},
    "kitchen": {"button": "button_main", "pot": "pot_main", "stove": "stove_main", "bread": "bread_main",
                "serving_region": "serving_main"},
    "coffee_preparation": {"mug": "mug_main", "coffee_machine": "coffee_machine_main", "drawer": "cabinet_drawer",
                           "coffee_pod": "coffee_pod_main"},
    "square": {"square_nut": "square_nut_main", "square_peg": "peg1"},
    "push1": {"box": "box_main", "goal": "goal_main"},
    "push2": {"box": "box_main", "obstacle": "obstacle_main", "goal": "goal_main"},
}
SUBTASKS = {
    "coffee": spec(("coffee_pod", "grasp", (5, 10)), ("coffee_machine", None, (0, 0))),
    "threading": spec(("needle", "grasp", (5, 10)), ("tripod", None, (0, 0))),
    "three_piece_assembly": spec(("piece_1", "grasp_1", (5, 10)), ("base", "insert_1", (5, 10)),
                                 ("piece_2", "grasp_2", (5, 10)), ("piece_1", None, (0, 0))),
    "mug_cleanup": spec(("drawer", "open", (10, 20)), ("object", "grasp", (10, 20)), ("drawer", None, (0, 0))),
    "hammer_cleanup": spec(("drawer", "open", (10, 20)), ("hammer", "grasp", (10, 20)), ("drawer", None, (0, 0))),
    "kitchen": spec(("button", "stove_on", (10, 20)), ("pot", "grasp_pot", (10, 20)),
                    ("stove", "pot_on_stove", (10, 20)), ("bread", "grasp_bread", (10, 20)),
                    ("pot", "bread_in_pot", (10, 20)), ("serving_region", "serve", (10, 20)),
                    ("button", None, (0, 0))),
    "coffee_preparation": spec(("mug", "grasp_mug", (5, 10)), ("coffee_machine", "place_mug", (5, 10)),
                               ("drawer", "open_drawer", (5, 10)), ("coffee_pod", "grasp_pod", (5, 10)),
                               ("coffee_machine", None, (0, 0))),
    "square": spec(("square_nut", "grasp", (10, 20)), ("square_peg", None, (0, 0))),
    "push1": spec(("box", "contact", (0, 0)), ("goal", None, (0, 0))),
    "push2": spec(("box", "contact", (0, 0)), ("obstacle", "around", (0, 0)), ("goal", None, (0, 0))),
}
# Source selection per task: MimicGen's configs choose at random for the seven Table I tasks, and
# among the 3 nearest for Square (its config, kept here). The pushing tasks pick among the 3
# sources whose box started nearest (MimicGen's choice for Square and Stack, where the object's
# pose matters): 5 of 20 attempts succeeded on push1 that way, 3 at random, and 1-3 with the push
# carried in the box's frame (docs/mimicgen.md).
SELECTION = {"square": "nearest", "push1": "nearest", "push2": "nearest"}
# Default source demos: 10 of datagen/teleop.py's operator model at the pace calibrated on Square. A file
# generated from calibrated sources names them (`source_operator` in its record). Files generated
# before the calibration name none: their sources were the fixed operator's, except on the two long
# tasks, where it finished none of its attempts within the 800-step horizon and 10 of the scripted
# expert's demos stood in (docs/mimicgen.md, "Where the long tasks' sources fail"). Table I marks
# those older rows "(scripted sources)" by this tuple; no default file is made that way any more.
SCRIPTED_SOURCES = ("kitchen", "coffee_preparation")


def body_pose(env, body):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = env.body_mat(body), env.body_pos(body)
    return T


def eef_pose(env):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = env.eef_mat, env.eef_pos
    return T


def datagen_info(env, action):
    """MimicGen's datagen_info before env.step(action): the eef pose, each reference object's
    pose, the pose the OSC controller is asked for, and the gripper action."""
    T = eef_pose(env)
    return {"eef_pose": T, "object_poses": {k: body_pose(env, b) for k, b in OBJECTS.get(env.key, {}).items()},
            "target_pose": target_pose(T, action), "gripper_action": np.asarray(action[6:7], np.float64)}


def stack(rows):
    """Per-step datagen_info dicts -> one dict of (T, ...) arrays, nested as the rows are."""
    return {k: stack([r[k] for r in rows]) if isinstance(rows[0][k], dict) else np.stack([r[k] for r in rows])
            for k in rows[0]}
