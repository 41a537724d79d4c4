"""MimicGen's data generation (Mandlekar et al., CoRL 2023): many demos from about 10 sources.

MimicGen makes its 1000-demo datasets (the paper's, Sec. V-A) from about 10 source demos.
Each source demo is split into object-centric subtask segments at its subtask termination
signals; for a new scene, each subtask replays a source segment whose end-effector target
poses are carried into the new pose of the subtask's reference object (datagen/poses.py), with
a linear interpolation from where the robot is to the segment's first pose, action noise, and
the source's gripper actions; an episode that fails is discarded (docs/mimicgen.md).

Sections
  1. Source demos: read (their datagen_info, recomputed by replay where a file lacks it)
  2. Generation of one episode
  3. `generate`: many episodes in worker processes -> one file; the default sources and files

Run
  python -m datagen.mimicgen --task coffee --n 100 --workers 2     # -> data/coffee_generated.hdf5
  python -m datagen.mimicgen --task coffee --source my_demos.hdf5 --n 100

Imports 01_data.py (the layout it reads and writes), datagen/poses.py, datagen/teleop.py (the default
sources) and encoders/vip.py (frames for an image file); imported by 05_train.py and later chapters.
"""
import importlib
import json
import os
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

import tasks
from common import artifacts, cli
from datagen import teleop
from datagen.poses import (  # noqa: F401 (the pieces generation is built from, named here as MimicGen names them)
    OBJECTS, OSC_MAX_DPOS, OSC_MAX_DROT, SCRIPTED_SOURCES, SELECTION, SUBTASKS, Subtask, body_pose, datagen_info,
    delta_action, eef_pose, interpolate, inverse, pose, segments, stack, subtask_ends, target_pose, transform_segment)
from encoders import vip

data = importlib.import_module("01_data")


# ============================================================================ 1. Source demos


def datagen_by_replay(env, demo):
    """datagen_info for a stored demo that lacks it (a user's own teleoperated file): reset to
    each stored state and read the poses there; the term signals too if the file has none."""
    data.reset_to(env, demo["states"][0], demo["model_file"] or None)
    rows, sig = [], []
    for s, a in zip(demo["states"], demo["actions"]):
        data.reset_to(env, s)
        rows.append(datagen_info(env, a))
        sig.append(env.plan_signals())
    return {**stack(rows), "subtask_term_signals": demo["signals"] or stack(sig)}


def kind(path):
    """How a dataset was made: generated (here), scripted (01's collect), or external (another's file)."""
    with data.open_dataset(path) as f:
        if "mimicgen" in f["data"].attrs:
            return "generated"
        return "scripted" if data.env_args(f).get("suite_version") == data.SUITE_VERSION else "external"


def read_tree(group):
    return {k: read_tree(v) if hasattr(v, "keys") else v[()] for k, v in group.items()}


def load_sources(path, task, env=None):
    """The successful demos of a robomimic-layout file as MimicGen's sources: [{name, T, info}],
    `info` the demo's datagen_info (read, or recomputed by replay where the file lacks it)."""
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


# ============================================================================ 2. One generated episode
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
    spec = SUBTASKS[task]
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


# ============================================================================ 3. generate: many episodes -> one file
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

    def record():   # the source by name and content, not by path: the file's bytes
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
    with data.open_dataset(path) as f:
        made = f["data"].attrs.get("mimicgen")
    return None if made is None else json.loads(made).get("source_operator", {}).get("name", "unrecorded")


def make(demos_from, frames_from=None, **fields):
    """A missing dataset, made as --demos-from says: generated here, or by 01's scripted `collect`; or, for
    an image file, its episodes' frames rendered at the stored states of the state file `frames_from`, made
    the same way (vip.add_frames: the same episodes, at about half the cost)."""
    out = fields["out"]
    if frames_from:
        print(f"{out} is missing: rendering both cameras at the stored states of {frames_from} (its episodes)")
        return vip.add_frames(frames_from, out, workers=fields.get("workers", 2))
    print(f"{out} is missing: {'generating' if demos_from == 'generated' else 'collecting'} {fields['n']} demos")
    run, Make = (generate, Args) if demos_from == "generated" else (data.collect, data.Args)
    return run(Make(**fields), exist_ok=True)


if __name__ == "__main__":   # run as datagen.mimicgen, not __main__: its workers' and journals' names are the same
    me = importlib.import_module("datagen.mimicgen")   # from every entry point (05's prepare calls it too)
    cli.run(me.generate, me.Args)
