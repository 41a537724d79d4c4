"""01 - Demonstration data: the robomimic / MimicGen HDF5 layout, collection, batches.

The paper trains on MimicGen's "core" datasets (Sec. V-A): 1000 machine-generated,
suboptimal demonstrations per task, failures included. Those files and MimicGen's envs
cannot be had here, so this chapter makes data of the same kind: each task's scripted
expert (tasks/) is run with MimicGen-like noise and varied speed, and written in the
same layout (docs/data.md), so a real MimicGen file loads through the same code.

Sections
  1. Layout      the HDF5 schema, written atomically; the checks a reader runs
  2. Reading     demos into memory; what a real MimicGen core file lacks is derived
  3. Collection  expert episodes in worker processes -> one file (`collect`)
  4. Training    normalisation statistics; length-10 sequence batches (robomimic padding)
  5. Replay      reset an env to a stored state and get back the stored observation;  6. `info`;  7. figures

Run
  python 01_data.py collect --task coffee --n 20 --workers 2   # ~25 s on 2 cores -> data/coffee.hdf5
  python 01_data.py collect --task coffee --n 20 --images      # + 84x84 agentview / wrist frames, ~4 min
  python 01_data.py info data/coffee.hdf5                     # demos, lengths, keys, masks, checks

Imports tasks/ (its UserError, re-exported); imported by every later chapter as `data`.
"""
import glob
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass

import h5py
import numpy as np
from tqdm import tqdm

import artifacts
import cli
import tasks
from tasks import UserError

LOW_DIM_KEYS = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"]  # robomimic defaults
IMAGE_KEYS = ["agentview_image", "robot0_eye_in_hand_image"]
SUITE_VERSION = "pds-tasks-0.1 (robosuite 1.5 re-creation of MimicGen D0)"
STD_FLOOR = 0.1   # observation normaliser's smallest std (docs/environment.md: why a floor)


@dataclass
class Args:
    """`collect`: run a task's scripted expert and write the episodes in MimicGen's layout."""
    task: str = "coffee"
    """task name (docs/names.md)"""
    n: cli.Count = 200
    """successful demos to collect (MimicGen keeps generating until it has n)"""
    images: bool = False
    """also store 84x84 agentview and eye-in-hand frames"""
    workers: cli.Count = 1
    """worker processes for collection"""
    seed: cli.Natural = 0
    """episode i uses seed (seed, i): the same file whatever the worker count"""
    keep_failures: bool = False
    """also write failed episodes (attr success=0, listed in mask/failed)"""
    noise: cli.NonNegative = 0.05
    """Gaussian action noise on the arm dimensions (MimicGen's default action_noise)"""
    camera_size: cli.Count = 84
    """image side in pixels"""
    valid_frac: cli.NonNegative = 0.1
    """fraction of successful demos in mask/valid"""
    out: str = ""
    """output path; default data/<task>.hdf5 (data/<task>_image.hdf5 with --images)"""
    overwrite: bool = False
    """replace an existing file; what was built on the old one (subgoal labels, VIP weights) is moved aside"""


@dataclass
class Info:
    """`info`: summarise a dataset (DATASET: its path) and check its layout."""
    file: cli.DatasetPath


# ============================================================================ 1. Layout
def write_dataset(path, episodes, env_args, valid_frac=0.1, seed=0):
    """Write episodes in the robomimic / MimicGen layout, atomically.

    The file is built under `<path>.partial` and renamed only once complete, so a killed
    run never leaves a file at `path` that looks finished (and never touches an old one).
    `episodes` is an iterable of dicts (see `run_episode`); it may be a generator.
    """
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".partial"
    names, ok, total = [], [], 0
    try:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            for i, ep in enumerate(episodes):
                name = f"demo_{i}"
                g = data.create_group(name)
                T = len(ep["actions"])
                g.attrs["num_samples"] = T
                g.attrs["model_file"] = ep["model_file"]
                g.attrs["success"] = int(ep["success"])
                g.attrs["seed"] = json.dumps(ep.get("seed"))
                g.create_dataset("actions", data=np.asarray(ep["actions"], np.float32))  # (T, 7)
                g.create_dataset("states", data=np.asarray(ep["states"], np.float64))    # (T, S)
                g.create_dataset("rewards", data=np.asarray(ep["rewards"], np.float32))
                g.create_dataset("dones", data=np.asarray(ep["dones"], np.int64))
                for k, v in ep["obs"].items():
                    kw = {"compression": "lzf", "chunks": (1, *v.shape[1:])} if v.dtype == np.uint8 else {}
                    g.create_dataset(f"obs/{k}", data=v, **kw)
                # track_order keeps the plan's order (HDF5 would list the steps alphabetically)
                sg = g.create_group("datagen_info", track_order=True).create_group(
                    "subtask_term_signals", track_order=True)
                for k, v in ep["signals"].items():
                    sg.create_dataset(k, data=np.asarray(v, np.int64))
                if ep.get("plan"):
                    sg.attrs["plan"] = json.dumps(ep["plan"])  # [[step name, sentence], ...]
                names.append(name)
                ok.append(bool(ep["success"]))
                total += T
            data.attrs["total"] = total
            data.attrs["env_args"] = json.dumps({**env_args, "suite_version": SUITE_VERSION})
            good = [n for n, s in zip(names, ok) if s]
            rng = np.random.default_rng(seed)
            n_valid = int(round(valid_frac * len(good)))
            valid = set(rng.choice(good, n_valid, replace=False).tolist()) if n_valid else set()
            f.create_dataset("mask/train", data=np.array([n for n in good if n not in valid], dtype="S"))
            f.create_dataset("mask/valid", data=np.array([n for n in good if n in valid], dtype="S"))
            f.create_dataset("mask/failed", data=np.array([n for n, s in zip(names, ok) if not s], dtype="S"))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def demo_sort_key(name):
    return int(name.split("_")[-1]) if name.split("_")[-1].isdigit() else name


def check_layout(f, path="dataset"):
    """Raise UserError (one sentence, with what to do) unless `f` is a robomimic-layout file."""
    if "data" not in f:
        raise UserError(f"{path} has no 'data' group, so it is not a robomimic/MimicGen dataset; "
                        f"make one with `python 01_data.py collect --task coffee`.")
    demos = [k for k in f["data"].keys() if k.startswith("demo")]
    if not demos:
        raise UserError(f"{path} has no data/demo_* groups; re-run collection.")
    if "env_args" not in f["data"].attrs:
        raise UserError(f"{path}: data.attrs['env_args'] is missing; re-run collection "
                        f"(robomimic files carry the env description there).")
    for d in demos:
        g = f["data"][d]
        for need in ("actions", "states", "obs"):
            if need not in g:
                raise UserError(f"{path}: data/{d} has no '{need}'; the file is incomplete or not "
                                f"in robomimic layout, re-run collection.")
        T = g["actions"].shape[0]
        if g["actions"].ndim != 2 or g["actions"].shape[1] != 7:
            raise UserError(f"{path}: data/{d}/actions has shape {g['actions'].shape}, expected (T, 7) "
                            f"OSC_POSE deltas.")
        for k, v in g["obs"].items():
            if v.shape[0] != T:
                raise UserError(f"{path}: data/{d}/obs/{k} has {v.shape[0]} steps but actions has {T}; "
                                f"the file is corrupt, re-run collection.")
    return sorted(demos, key=demo_sort_key)


# ============================================================================ 2. Reading
def open_dataset(path):
    """Open and check a dataset; a clear error if the file is missing or malformed."""
    if not os.path.exists(path):
        hint = ""
        if os.path.exists(path + ".partial"):
            hint = " (a .partial file is there: that collection was interrupted)"
        raise UserError(f"no dataset at {path}{hint}; create it with "
                        f"`python 01_data.py collect --task <task>`.")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise UserError(f"{path} is not a readable HDF5 file ({e}); delete it and re-run collection.")
    try:
        check_layout(f, path)
    except UserError:
        f.close()
        raise
    return f


def masks(f):
    """{'train': [...], 'valid': [...]}: stored masks, or derived for files without them."""
    demos = check_layout(f)
    if "mask" in f and "train" in f["mask"]:
        out = {k: sorted([n.decode() if isinstance(n, bytes) else n for n in f["mask"][k][()]],
                         key=demo_sort_key) for k in f["mask"].keys()}
        out.setdefault("valid", [])
        return out
    # A MimicGen core file has no mask: every demo trains, the last 10% also validate.
    n_valid = max(1, len(demos) // 10) if len(demos) > 1 else 0
    return {"train": demos[:len(demos) - n_valid], "valid": demos[len(demos) - n_valid:]}


def env_args(f):
    return json.loads(f["data"].attrs["env_args"])


def load_demo(f, name, keys=None):
    """One demo as plain arrays: obs (only `keys` if given), actions, states, rewards, dones,
    signals, model_file, success. Rewards/dones missing from a real MimicGen file are derived
    (sparse reward 1 at the final step of a successful demo; done at the final step)."""
    g = f["data"][name]
    T = g["actions"].shape[0]
    obs_keys = list(g["obs"].keys()) if keys is None else keys
    missing = [k for k in obs_keys if k not in g["obs"]]
    if missing:
        raise UserError(f"data/{name}/obs lacks {missing}; the file has {list(g['obs'].keys())} "
                        f"(collect with --images for image keys).")
    success = int(g.attrs.get("success", 1))
    rewards = g["rewards"][()] if "rewards" in g else np.eye(1, T, T - 1)[0] * success
    dones = g["dones"][()] if "dones" in g else np.eye(1, T, T - 1, dtype=np.int64)[0]
    sig = g.get("datagen_info/subtask_term_signals")
    model_file = g.attrs.get("model_file", "")
    plan = json.loads(sig.attrs["plan"]) if sig is not None and "plan" in sig.attrs else None
    return {
        "obs": {k: g["obs"][k][()] for k in obs_keys},
        "actions": g["actions"][()].astype(np.float32),
        "states": g["states"][()],
        "rewards": np.asarray(rewards, np.float32),
        "dones": np.asarray(dones, np.int64),
        "signals": {k: sig[k][()] for k in sig.keys()} if sig is not None else {},  # plan order
        "plan": plan,  # [[step name, sentence], ...] where the file records it
        "model_file": model_file.decode() if isinstance(model_file, bytes) else model_file,
        "success": success,
    }


def load_demos(path, keys=None, split="train"):
    """{name: demo dict} for a split ('train', 'valid', 'all')."""
    with open_dataset(path) as f:
        names = check_layout(f, path) if split == "all" else masks(f)[split]
        return {n: load_demo(f, n, keys) for n in names}


# ============================================================================ 3. Collection
def run_episode(task, seed, images=False, camera_size=84, noise=0.05, env=None):
    """Run the task's scripted expert once from the initial state that `seed` (an int or a
    list of ints, as numpy's SeedSequence takes) draws. 06_eval.py makes its goals with it too.

    Returns the episode as arrays: obs_t, states_t and the subtask signals (the plan's
    predicates) are all recorded *before* action a_t, as robomimic and MimicGen record them.
    """
    Env, Expert = tasks.get(task)
    if env is None:
        env = Env(use_camera_obs=images, camera_size=camera_size)
    seed = [int(x) for x in np.atleast_1d(seed)]
    env.rng = np.random.default_rng([*seed, 0])     # the env's reset draws (objects, joints)
    obs = env.reset()
    expert = Expert(env, np.random.default_rng([*seed, 1]), noise=noise)
    keep = [k for k in obs if k.startswith("robot0_") and not k.endswith(("proprio-state", "joint_acc"))
            and not k.endswith("_image")] + ["object"] + (IMAGE_KEYS if images else [])
    rec = {k: [] for k in keep}
    actions, states, rewards, signals = [], [], [], {s.name: [] for s in env.plan()}
    success = False
    for t in range(env.horizon):
        a = expert.act()
        if a is None:
            break
        for k in keep:
            rec[k].append(np.array(obs[k]))
        states.append(env.sim.get_state().flatten())
        for k, v in env.plan_signals().items():    # before env.step, as MimicGen: signals[t] is about s_t
            signals[k].append(v)
        obs, r, done, info = env.step(a)
        actions.append(a)
        rewards.append(r)
        success = bool(info["success"])
        if done:
            break
    T = len(actions)
    return {
        "obs": {k: np.stack(v) for k, v in rec.items()},
        "actions": np.array(actions, np.float32).reshape(T, 7),
        "states": np.array(states),
        "rewards": np.array(rewards, np.float32),
        "dones": np.eye(1, T, T - 1, dtype=np.int64)[0],
        "signals": {k: np.array(v, np.int64) for k, v in signals.items()},
        "model_file": env.sim.model.get_xml(),
        "success": success,
        "plan": [[s.name, s.text] for s in env.plan()],
        "seed": [*seed, 0],
    }, env


_WORKER = {}


def _worker_episode(job):
    """Worker process entry: one episode; the env is built once per process."""
    task, seed, images, camera_size, noise = job
    ep, _WORKER["env"] = run_episode(task, seed, images, camera_size, noise, env=_WORKER.get("env"))
    return ep


def collect(args, exist_ok=False):
    """Run episodes (seed, 0), (seed, 1), ... until `n` succeed; write them to one file.
    exist_ok: a file that another process finished meanwhile is kept (05's `prepare`)."""
    Env, _ = tasks.get(args.task)  # unknown task -> clear error before anything starts
    out = args.out or os.path.join("data", f"{args.task}{'_image' if args.images else ''}.hdf5")
    env_args_ = Env.env_args_static(args.images, args.camera_size)
    max_attempts = 3 * args.n + 10

    def episodes():
        kept = attempts = finished = 0
        bar = tqdm(total=args.n, desc=f"collect {args.task}", unit="demo")
        pool = mp.get_context("spawn").Pool(args.workers) if args.workers > 1 else None
        try:
            while kept < args.n and attempts < max_attempts:
                batch = [(args.task, args.seed * 1_000_003 + attempts + i, args.images,
                          args.camera_size, args.noise)
                         for i in range(min(max(2 * args.workers, 1), max_attempts - attempts))]
                attempts += len(batch)
                results = pool.imap(_worker_episode, batch) if pool else map(_worker_episode, batch)
                for ep in results:
                    if kept >= args.n:
                        break
                    finished += 1
                    if ep["success"]:
                        kept += 1
                        bar.update(1)
                    bar.set_postfix(episodes=finished, success_rate=f"{kept / finished:.2f}")
                    if ep["success"] or args.keep_failures:
                        yield ep
        finally:
            bar.close()
            if pool:
                pool.terminate()
        if kept < args.n:
            print(f"warning: only {kept} of {args.n} demos succeeded in {finished} episodes", file=sys.stderr)

    t0 = time.time()
    with artifacts.locked(out):              # a second collect of the same file waits, then refuses
        if os.path.exists(out) and exist_ok:
            return out
        if os.path.exists(out) and not args.overwrite:
            raise UserError(f"{out} exists; pass --overwrite to replace it (the labels and VIP weights built on "
                            f"it are moved aside, runs and records built on it become stale), or another --out.")
        if os.path.exists(out):
            retire(out)
        write_dataset(out, episodes(), env_args_, args.valid_frac, args.seed)
    print(f"wrote {out} in {time.time() - t0:.0f} s")
    return out


def retire(path):
    """Before a dataset is replaced: move it, and what was built beside it (02's labels, VIP
    weights, plots: `<stem>.*`), aside, never deleted. Checkpoints and result records carry
    the old file's fingerprint, so they are stale now and get rebuilt."""
    for p in sorted(glob.glob(glob.escape(os.path.splitext(path)[0]) + ".*")):
        if not p.endswith(".lock") and ".retired-" not in p and ".corrupt-" not in p:
            print(f"moved {p} aside to {artifacts.set_aside(p, 'retired')}")


# ============================================================================ 4. Training data
def normalization_stats(demos, keys, std_floor=STD_FLOOR):
    """Per-dimension mean and std over all steps; std floored (docs/environment.md:
    near-constant dimensions, e.g. the quaternion of an object at rest, otherwise blow up
    the moment a rollout drifts)."""
    stats = {}
    for k in keys:
        x = np.concatenate([d["obs"][k].reshape(len(d["actions"]), -1) for d in demos.values()])
        stats[k] = {"mean": x.mean(0), "std": np.maximum(x.std(0), std_floor)}
    return stats


def state_features(demos, keys=("robot0_eef_pos", "object")):
    """Normalised eef position + object vector per demo (02's `state` embedder and variance space)."""
    st = normalization_stats(demos, keys)
    return {n: np.concatenate([(d["obs"][k] - st[k]["mean"]) / st[k]["std"] for k in keys], 1) for n, d in demos.items()}


def obs_vector(obs, stats, keys):
    """Normalised low-dim observation, keys concatenated: (..., D) float32. The state that
    the planner conditions on (s_t, g) and the policy reads, in training and at rollout."""
    parts = [(np.asarray(obs[k], np.float32) - stats[k]["mean"]) / stats[k]["std"] for k in keys]
    return np.concatenate(parts, -1).astype(np.float32)


class SequenceDataset:
    """Length-`seq_len` windows over all demos, padded at episode ends as robomimic pads.

    robomimic's SequenceDataset with pad_seq_length=True has one window per step t of a
    demo, covering t .. t+seq_len-1; steps past the end repeat the last frame and get
    pad_mask 0. Arrays live in one (N, D) block so a batch is a single fancy-index gather.
    """

    def __init__(self, demos, keys, seq_len, extra=None):
        self.keys, self.seq_len = keys, seq_len
        names = list(demos)
        lengths = np.array([len(demos[n]["actions"]) for n in names])
        self.demo_start = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self.demo_end = self.demo_start + lengths - 1                       # last valid row
        self.index_demo = np.repeat(np.arange(len(names)), lengths)         # (N,)
        self.arrays = {k: np.concatenate([demos[n]["obs"][k] for n in names]) for k in keys}
        self.arrays["actions"] = np.concatenate([demos[n]["actions"] for n in names])
        for k, per_demo in (extra or {}).items():                           # e.g. subgoal indices
            self.arrays[k] = np.concatenate([per_demo[n] for n in names])
        self.names = names

    def __len__(self):
        return len(self.index_demo)

    def rows(self, starts):
        """(B, seq_len) global row indices and the (B, seq_len) pad mask for window starts."""
        starts = np.asarray(starts)
        end = self.demo_end[self.index_demo[starts]]
        raw = starts[:, None] + np.arange(self.seq_len)[None]
        return np.minimum(raw, end[:, None]), (raw <= end[:, None])

    def batch(self, starts):
        """{key: (B, seq_len, ...)} plus 'pad_mask' (B, seq_len)."""
        rows, mask = self.rows(starts)
        out = {k: v[rows] for k, v in self.arrays.items()}
        out["pad_mask"] = mask
        return out

    def __getitem__(self, i):
        return {k: v[0] for k, v in self.batch([i]).items()}


# ============================================================================ 5. Replay
def reset_to(env, state, model_file=None):
    """Reset an env to a stored flattened MuJoCo state (rebuilding it from `model_file`
    first if given) and return the observation there."""
    if model_file:
        env.reset_from_xml_string(model_file)
    env.sim.set_state_from_flattened(np.asarray(state))
    env.sim.forward()
    return env._get_observations(force_update=True)


def env_from_file(f, images=None):
    """Build the task env a dataset was made with."""
    a = env_args(f)
    name = a.get("task") or a["env_name"]
    kw = a.get("env_kwargs", {})
    use_images = kw.get("use_camera_obs", False) if images is None else images
    return tasks.make(name, use_camera_obs=use_images, camera_size=kw.get("camera_heights", 84))


# ============================================================================ 6. Summary
def info(path):
    """Print a dataset summary; raise UserError on layout problems."""
    with open_dataset(path) as f:
        demos = check_layout(f, path)
        a = env_args(f)
        m = masks(f)
        g0 = f["data"][demos[0]]
        lengths = np.array([f["data"][d]["actions"].shape[0] for d in demos])
        succ = np.array([int(f["data"][d].attrs.get("success", 1)) for d in demos])
        acts = np.concatenate([f["data"][d]["actions"][()] for d in demos])
        print(f"{path}")
        print(f"  env           {a.get('env_name')}  ({a.get('suite_version', 'unknown suite')})")
        print(f"  demos         {len(demos)}   samples {int(f['data'].attrs.get('total', lengths.sum()))}")
        print(f"  length        mean {lengths.mean():.1f}  min {lengths.min()}  max {lengths.max()}")
        print(f"  success rate  {succ.mean():.3f}")
        print("  masks         " + "  ".join(f"{k}: {len(v)}" for k, v in m.items())
              + ("" if "mask" in f else "  (derived: file has no mask group)"))
        print(f"  actions       min {np.round(acts.min(0).astype(float), 2).tolist()}  max {np.round(acts.max(0).astype(float), 2).tolist()}")
        print(f"  states        {g0['states'].shape[1]} values per step")
        print("  obs")
        for k, v in g0["obs"].items():
            print(f"    {k:28s} {str(v.shape[1:]):14s} {v.dtype}")
        sig = g0.get("datagen_info/subtask_term_signals")
        if sig is not None:
            first = {k: int(np.argmax(sig[k][()])) if sig[k][()].any() else None for k in sig}
            print(f"  subtask signals (demo 0, first step set): {first}")
        if (np.abs(acts) > 1 + 1e-6).any():
            raise UserError(f"{path}: actions leave [-1, 1]; these are not normalised OSC deltas.")


# ============================================================================ 7. Figures
def pyplot():
    """matplotlib's pyplot on the Agg backend: figures go to files, no display needed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path, dpi=110, say=True):
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    if say:
        print(f"wrote {path}")
    return path


def main(args):
    return info(args.file) if isinstance(args, Info) else collect(args)


if __name__ == "__main__":
    cli.run(main, {"collect": Args, "info": Info}, default="collect")
