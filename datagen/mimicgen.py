"""MimicGen's data generation (Mandlekar et al., CoRL 2023), the pieces it is built from.

MimicGen makes its 1000-demo datasets (the paper's, Sec. V-A) from about 10 source demos.
Each source demo is split into object-centric subtask segments at its subtask termination
signals; for a new scene, each subtask replays a source segment whose end-effector target
poses are carried into the new pose of the subtask's reference object,

    T_W_C' = T_W_O' . (T_W_O)^-1 . T_W_C        (C: eef, O: object in the source, O': now)

with a linear interpolation from where the robot is to the segment's first pose, action
noise, and the source's gripper actions; an episode that fails is discarded.

Sections 1-3 are pure functions, each tested against an independent computation
(tests/test_mimicgen.py); 4-6 run them in the simulator (docs/mimicgen.md).

Sections
  1. Poses: 4x4 homogeneous transforms from positions and xyzw quaternions
  2. The object-centric transform of a segment, interpolation between poses, and target
     poses <-> OSC_POSE delta actions
  3. Segmentation of a source demo at its subtask termination signals
  4. datagen_info: what MimicGen records at every step, and the task specs (subtasks and
     their reference objects, from MimicGen's task configs)
  5. Generation of one episode
  6. `python 01_data.py generate`: many episodes in worker processes -> one file

Run
  python 01_data.py generate --task coffee --source data/coffee_source.hdf5 --n 100 --workers 2

Imports numpy, scipy, tasks/ and datagen/teleop.py at the top, 01_data.py when it runs; 01_data.py
imports it (it records datagen_info and runs `generate`).
"""
import importlib
import json
import os
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from common import artifacts
from common import cli
import tasks
from datagen import teleop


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


def _data():
    return importlib.import_module("01_data")


def datagen_by_replay(env, demo):
    """datagen_info for a stored demo that lacks it (a user's own teleoperated file): reset to
    each stored state and read the poses there; the term signals too if the file has none."""
    data = _data()
    data.reset_to(env, demo["states"][0], demo["model_file"] or None)
    rows, sig = [], []
    for s, a in zip(demo["states"], demo["actions"]):
        data.reset_to(env, s)
        rows.append(datagen_info(env, a))
        sig.append(env.plan_signals())
    return {**stack(rows), "subtask_term_signals": demo["signals"] or stack(sig)}


def kind(path):
    """How a dataset was made: generated (here), scripted (01's collect), or external (another's file)."""
    data = _data()
    with data.open_dataset(path) as f:
        if "mimicgen" in f["data"].attrs:
            return "generated"
        return "scripted" if data.env_args(f).get("suite_version") == data.SUITE_VERSION else "external"


def read_tree(group):
    return {k: read_tree(v) if hasattr(v, "keys") else v[()] for k, v in group.items()}


def load_sources(path, task, env=None):
    """The successful demos of a robomimic-layout file as MimicGen's sources: [{name, T, info}],
    `info` the demo's datagen_info (read, or recomputed by replay where the file lacks it)."""
    data = _data()
    need = {"eef_pose", "target_pose", "gripper_action", "object_poses", "subtask_term_signals"}
    out = []
    with data.open_dataset(path) as f:
        a = data.env_args(f)
        if tasks.resolve(a.get("task") or a["env_name"]) != task:
            raise data.UserError(f"{path} holds {a.get('task') or a['env_name']} demos, not {task}; pass the source "
                                 f"file of {task} (or --task to match).")
        for name in data.check_layout(f, path):
            g = f["data"][name]
            if not int(g.attrs.get("success", 1)):
                continue
            info = read_tree(g["datagen_info"]) if "datagen_info" in g else {}
            if not need <= set(info) or set(OBJECTS[task]) - set(info["object_poses"]):
                env = env or tasks.make(task)
                info = datagen_by_replay(env, data.load_demo(f, name, []))
            out.append({"name": name, "T": len(g["actions"]), "info": info})
    if not out:
        raise data.UserError(f"{path} has no successful demos to generate from; collect source demos with "
                             f"`python 01_data.py collect --task {task} --n 10 --out {path}`.")
    return out


# ============================================================================ 5. One generated episode
GEN_TAG = 1017          # keeps generated scenes apart from collection's and evaluation's draws


def select_source(sources, bounds, i, subtask, cur_object, rng, strategy="random", nn_k=3):
    """MimicGen's source selection for subtask i: a random source demo, or ("nearest") one of
    the nn_k whose reference object, at the segment's start, is posed nearest to it now
    (distance: position in m + rotation angle in rad, MimicGen's unit weights)."""
    if strategy == "random":
        return int(rng.integers(len(sources)))
    dist = []
    for src, b in zip(sources, bounds):
        T = src["info"]["object_poses"][subtask.object][b[i][0]]
        angle = np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ cur_object[:3, :3]).as_rotvec())
        dist.append(np.linalg.norm(T[:3, 3] - cur_object[:3, 3]) + angle)
    return int(rng.choice(np.argsort(dist)[:nn_k]))


def generate_episode(env, task, sources, seed, noise=0.05, interpolation_steps=5, selection="random",
                     per_subtask=False, images=False):
    """One MimicGen attempt in a new scene (datagen/mimicgen.py's docstring; docs/mimicgen.md).

    For each subtask: draw the segment ends (term signal + offset) of every source, pick a
    source, carry its segment's target poses into the reference object's pose now, bridge to it
    from the last target (from the robot's pose for the first subtask) with noise-free linear
    interpolation, and execute every pose as an OSC delta from where the eef is, with Gaussian
    action noise and the source's gripper actions. Recorded as collection records (01's Recorder).
    """
    data, spec = _data(), SUBTASKS[task]
    seed = [int(x) for x in np.atleast_1d(seed)]
    env.rng = np.random.default_rng([*seed, 0])                     # the new scene
    rng = np.random.default_rng([*seed, 2])                         # offsets, selection, noise
    rec = data.Recorder(env, env.reset(), images)
    order = [s.signal for s in spec[:-1]] + ["(end)"]
    bounds = [segments(s["info"]["subtask_term_signals"], order, s["T"], [t.offset for t in spec[:-1]], rng)
              for s in sources]
    src, last, chosen, labels = None, None, [], []
    for i, sub in enumerate(spec):
        cur = datagen_info(env, np.zeros(7))
        if src is None or per_subtask:
            src = select_source(sources, bounds, i, sub, cur["object_poses"][sub.object], rng, selection)
        a, b = bounds[src][i]
        S = sources[src]["info"]
        poses, grip = S["target_pose"][a:b], S["gripper_action"][a:b]
        if i == 0:      # MimicGen: the first segment starts at the source's eef pose, then its targets
            poses, grip = np.concatenate([S["eef_pose"][a:a + 1], poses]), np.concatenate([grip[:1], grip])
        # T_W_C' = T_W_O' (T_W_O)^-1 T_W_C, O at the segment's start in the source, O' now
        poses = transform_segment(poses, S["object_poses"][sub.object][a], cur["object_poses"][sub.object])
        start = cur["eef_pose"] if last is None else last
        bridge = interpolate(start, poses[0], interpolation_steps + 1)[:-1]     # strictly between
        plan = [(p, grip[0], 0.0) for p in bridge] + [(p, g, noise) for p, g in zip(poses, grip)]
        chosen.append((src, a, b))
        for T_target, g, eps in plan:
            arm = delta_action(eef_pose(env), T_target)
            if eps:
                arm = np.clip(arm + eps * rng.standard_normal(6), -1, 1)
            labels.append(src)
            # DEVIATION: the episode ends at success, as collected ones do (MimicGen runs the whole
            # plan and checks success at any step): the same thing for a demo's last frame.
            if rec.step(np.concatenate([arm, g])):
                break
        last = poses[-1]
        if rec.done:
            break
    prov = {"src_demo_inds": np.array([c[0] for c in chosen]), "src_demo_labels": np.array(labels)[:, None],
            "src_segments": np.array([c[1:] for c in chosen])}
    return rec.episode(seed=seed, provenance=prov)


# ============================================================================ 6. generate: many episodes -> one file
@dataclass
class Args:
    """`generate`: MimicGen's generation from source demos, written in MimicGen's layout."""
    task: str = "coffee"
    """task name (docs/names.md)"""
    source: str = ""
    """robomimic-layout file of source demos (default <task>_source.hdf5 beside --out, made by datagen/teleop.py if missing)"""
    n: cli.Count = 100
    """successful demos to generate"""
    workers: cli.Count = 1
    """worker processes"""
    seed: cli.Natural = 0
    """attempt i uses seed (seed, i, GEN_TAG): the same file whatever the worker count"""
    noise: cli.NonNegative = 0.05
    """action noise on the arm dimensions (MimicGen's action_noise)"""
    interpolation_steps: cli.Natural = 5
    """poses bridging one segment to the next (MimicGen's num_interpolation_steps)"""
    selection: Literal["task", "random", "nearest"] = "task"
    """source selection: the task's (SELECTION; random for MimicGen's seven, as its configs), random, or
    among the 3 nearest reference-object poses"""
    per_subtask: bool = False
    """select a source per subtask (MimicGen's select_src_per_subtask; default: one per episode)"""
    images: bool = False
    """also store 84x84 agentview and eye-in-hand frames"""
    camera_size: cli.Count = 84
    """image side in pixels"""
    max_attempts: cli.Natural = 0
    """give up after this many attempts (0: 10 n + 20)"""
    valid_frac: cli.NonNegative = 0.1
    """fraction of successful demos in mask/valid"""
    out: str = ""
    """output path; default data/<task>_generated.hdf5 (_generated_image with --images)"""
    overwrite: bool = False
    """replace an existing file (what was built on it is moved aside)"""


_WORKER = {}


def _worker(job):
    """Worker process entry: one attempt; the env and the sources are loaded once per process."""
    task, source, seed, opts = job
    key = (task, opts["images"], opts["camera_size"], source)
    if _WORKER.get("key") != key:
        env = tasks.make(task, use_camera_obs=opts["images"], camera_size=opts["camera_size"])
        _WORKER.update(key=key, env=env, sources=load_sources(source, task, env))
    kw = {k: opts[k] for k in ("noise", "interpolation_steps", "selection", "per_subtask", "images")}
    return generate_episode(_WORKER["env"], task, _WORKER["sources"], seed, **kw)


def generate(args, exist_ok=False):
    """Generate until `n` attempts succeed; failures are kept under mask/failed (MimicGen keeps
    them in a separate file), and data.attrs['mimicgen'] records the success rate and settings."""
    data = _data()
    task = tasks.resolve(args.task)
    Env, _ = tasks.get(task)
    if task not in SUBTASKS:
        raise data.UserError(f"task {task!r} has no MimicGen task spec; choose one of: {', '.join(SUBTASKS)}.")
    out = args.out or os.path.join("data", f"{task}_generated{'_image' if args.images else ''}.hdf5")
    source = args.source or os.path.join(os.path.dirname(out), f"{task}_source.hdf5")    # beside the output
    if not args.source and not os.path.exists(source):      # the default source: 10 demos of datagen/teleop.py's operator
        make_sources(task, source, args.workers)
    names = [s["name"] for s in load_sources(source, task)]        # a bad source fails here, not in a worker
    opts = {k: getattr(args, k) for k in ("noise", "interpolation_steps", "selection", "per_subtask", "images",
                                          "camera_size")}
    opts["selection"] = SELECTION.get(task, "random") if args.selection == "task" else args.selection
    tally = {"attempts": 0, "successes": 0}
    eps = data.attempts(_worker, lambda i: (task, source, [args.seed, i, GEN_TAG], opts), args.n, args.workers,
                        args.max_attempts or 10 * args.n + 20, keep_failures=True, desc=f"generate {task}", tally=tally,
                        journal=(out + ".attempts", artifacts.fingerprint(source)))    # a killed run resumes

    def record():   # the source by name and content, not by path: the file's bytes (which records key on)
        rate = tally["successes"] / max(tally["attempts"], 1)           # must not depend on the folder it was made in
        print(f"generation success rate {tally['successes']}/{tally['attempts']} = {rate:.3f}")
        made_by = teleop.source_operator(source)     # recorded only where the source file records it
        return {"mimicgen": json.dumps({**tally, "success_rate": rate, "source": os.path.basename(source),
                                        "source_fingerprint": artifacts.fingerprint(source),
                                        "source_demos": names, "seed": args.seed, **opts,
                                        **({"source_operator": made_by} if made_by else {})})}

    return data.write_new(out, eps, Env.env_args_static(args.images, args.camera_size), args, exist_ok, record)


def make_sources(task, out, workers=1, n=10):
    """A task's default source demos: the calibrated teleoperator model's (teleop.OPERATOR)."""
    return teleop.collect_sources(teleop.Args(task=task, n=n, workers=workers, out=out), exist_ok=True)


def sources(path):
    """Whose demos a dataset was generated from: the operator its generation record names, "unrecorded"
    for a generated file that names none (the fixed operator's, the scripted expert's or a user's sources),
    None for a file that was not generated here."""
    with _data().open_dataset(path) as f:
        made = f["data"].attrs.get("mimicgen")
    return None if made is None else json.loads(made).get("source_operator", {}).get("name", "unrecorded")


def make(demos_from, frames_from=None, **fields):
    """A missing dataset, made as --demos-from says: generated here, or by 01's scripted `collect`; or, for
    an image file, its episodes' frames rendered at the stored states of the state file `frames_from`, made
    the same way (vip.add_frames: the same episodes, at about half the cost)."""
    out = fields["out"]
    if frames_from:
        print(f"{out} is missing: rendering both cameras at the stored states of {frames_from} (its episodes)")
        return importlib.import_module("encoders.vip").add_frames(frames_from, out, workers=fields.get("workers", 2))
    print(f"{out} is missing: {'generating' if demos_from == 'generated' else 'collecting'} {fields['n']} demos")
    run, Make = (generate, Args) if demos_from == "generated" else (_data().collect, _data().Args)
    return run(Make(**fields), exist_ok=True)
