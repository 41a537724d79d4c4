"""08 - One policy for all seven tasks (paper Sec. V-E).

"The multi-task policy is trained using the same network architecture and parameters as those
used for single-task policies. We restrict the evaluation to the image-based space due to the
variable observation dimensions in state-based spaces [...] the number of training episodes for
the multi-task policy is set to be ten times that of the single-task policy, and the embedding
space is expanded by the same factor. Each policy is evaluated in each environment over 300 rounds."

    paper, average success over the seven tasks (image observations):
    goal 0.23 +- 0.03   time-I 0.29 +- 0.03   PDS-v1 0.38 +- 0.03   PDS-l1 0.30 +- 0.02
    PDS-t2, PDS-v2 0.28 (+- 0.02 / 0.03)      the other single ones "similar to the baseline"

Here one policy per definition trains on a mixture of the tasks' own datasets, each made and
labelled as its single-task cell's (05's `prepare`), and the one checkpoint is evaluated on
every task with 06's seeded rollouts. What the paper leaves open, and our choices
(docs/multitask.md):

- **Episodes and embedding.** F x the single-task episodes in all, split evenly over the tasks,
  and a latent l_t F times as wide. The paper's F is 10 (10 x 1000 demos: 1429 per task).
  DEVIATION (course): F is the number of tasks, so the mixture is the seven course datasets
  themselves (7 x 100 demos) and nothing new is generated; l_t is 7 x 64 wide.
- **Balanced sampling.** Each window of a batch draws a task uniformly, then one of that
  task's windows uniformly, so a long task (Kitchen) weighs no more than a short one.
- **One encoder, one normalisation.** The frames go through one frozen VIP encoder trained on
  the mixture's agentview frames (`--image-encoder bc`: one pretrained by behaviour cloning on
  an equal share of every task's training frames, encoders/bc_encoder.py). The tasks' own encoders would
  tell the policy the task. The statistics are the mixture's, each task weighted equally, as it
  is sampled. Per-task statistics would need the task at test time, and the policy knows the
  task only through its observation and goal, as in the paper.
- DEVIATION (both scales): the frozen-features mode of 05 (docs/models.md). Seven tasks'
  frames, with the encoders trained jointly, do not fit in this machine's memory.
- **Beyond the paper:** `--obs state` trains the same mixture on state vectors. Each task's
  object vector is zero-padded at its end to the widest task's.

Sections
  1. The configuration: 06's, and the mixture's own fields
  2. The mixture: member datasets, manifest, shared encoder, balanced statistics and sampling
  3. The multi-task agent: the checkpoint acting in one task
  4. Evaluation on every task, and the table beside the paper's

Run
  python 08_multitask.py --policy pds-l1      # the multi-task entry (06_eval.py knows single tasks only)
  -> a row per policy: success on each task (3 seeds x 10 rollouts), the average, the paper's beside.
     Measured on one core beside a second lane: 9 min (goal) to 42 min (PDS-v1) of training,
     ~80 min for the 210 rollouts, after the seven image datasets (~40 min each on one core)
  python 08_multitask.py --obs state --tasks coffee,threading --policy time-1
  python 08_multitask.py sweep --policies all   # the ten cells, the paper's four first; resumes
  python 08_multitask.py table                # results/multitask/table.md from the records

Imports 01_data.py, 02_subgoals.py, 04_policy.py, 05_train.py, 06_eval.py, encoders/vip.py, encoders/bc_encoder.py.
"""
import csv
import dataclasses
import importlib
import math
import os
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

import tasks
from common import artifacts, cli, scales
from datagen import mimicgen
from encoders import bc_encoder, vip
from paper import claims, table1

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
gmm_rnn = importlib.import_module("04_policy")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")
UserError = data.UserError


# ============================================================================ 1. Configuration
@dataclass
class Args(evaluation.Args):
    """`eval` (the default): train one policy on the mixture of the tasks (if needed), then run its
    seeded rollouts on each task; prints the per-task table and the average, the paper's beside."""
    scale_rows: ClassVar[dict] = scales.MULTITASK    # the multi-task cell's rows of the scale table
    task: str = "multi"
    """the multi-task cell (its tasks: --tasks)"""
    obs: str = "image"
    """image (the paper's: both cameras through the mixture's frozen encoder) | state (beyond the paper: padded)"""
    tasks: str = "all"
    """comma-separated tasks of the mixture, or all (the seven of Table I)"""
    seeds: cli.Count = scales.MULTITASK_COURSE["seeds"]
    """evaluation seeds per task (Sec. V-E: 300 rounds, here 3 seeds)"""
    rollouts: cli.Count = scales.MULTITASK_COURSE["rollouts"]
    """rollouts per seed and task (Sec. V-E: 100)"""
    image_encoder: str = scales.MULTITASK_COURSE["image_encoder"]
    """frozen (the mixture's VIP encoder) | bc (one pretrained by behaviour cloning on the mixture); DEVIATION above"""
    factor: cli.Natural = 0
    """episodes in all, and l_t's width, as a multiple of a single task's (0: the scale's: the number of tasks, or 10)"""
    data_dir: str = "data"
    """folder of the member datasets (05's names) and of the mixture's manifest and encoder"""


@dataclass
class Sweep(Args):
    """`sweep`: one multi-task cell per policy, one after another; a cell with all its records is
    skipped, so a rerun resumes the queue (run a second sweep on other policies to use a second core)."""
    policies: str = "all"
    """comma-separated policies, or all: the paper's four first (goal, time-I, PDS-v1, PDS-l1), then the rest"""


@dataclass
class Table:
    """`table`: the multi-task table from the records in <results>/multitask/cells."""
    results: str = "results"
    """results folder"""
    where: str = ""
    """only the records whose settings match (paper/table1.py's --where: k=v, alternatives joined by |, k!=v;
    dataset=<the mixture's fingerprint, first digits>, key=<the cell's key>); it picks where one policy's
    records of a mixture hold more than one key, which the table refuses to pool"""
    readme: str = ""
    """also put the table into this Markdown file, between `<!-- multitask -->` and `<!-- /multitask -->`"""


MIMICGEN_TASKS = tuple(sorted(("coffee", "coffee_preparation", "hammer_cleanup", "kitchen", "mug_cleanup",
                               "three_piece_assembly", "threading")))     # Table I's rows, in a mixture's order
# factor 0: the number of tasks (course, DEVIATION above) or PAPER_FACTOR (paper); the other sizes: common/scales.py
BC_FRAMES = 8000    # each task's share of the shared BC encoder's training frames (equal, and bounded in memory)
PAPER_FACTOR = 10
PAPER_FIRST = ("goal", "time-1", "pds-v1", "pds-l1")   # the four Sec. V-E gives numbers for, run first
PAPER = {"goal": "0.23 ± 0.03", "time-1": "0.29 ± 0.03", "pds-v1": "0.38 ± 0.03", "pds-l1": "0.30 ± 0.02",
         "pds-t2": "0.28", "pds-v2": "0.28"}   # Sec. V-E's averages; the other single ones: "similar to the baseline"


def at_scale(scale, cls=Args, **changes):
    return scales.at_scale(scale, cls, **changes)


def resolve(args):
    """Names made canonical and checked, the factor and the counts resolved, once."""
    if args.obs not in ("state", "image"):
        raise UserError(f"unknown --obs {args.obs!r}; choose image or state.")
    if args.obs == "image" and args.image_encoder not in ("bc", "frozen"):
        raise UserError("a multi-task image run trains on frozen features only (--image-encoder bc or frozen): "
                        "seven tasks' frames, with their encoders trained, do not fit in memory here.")
    names = MIMICGEN_TASKS if args.tasks == "all" else sorted({tasks.resolve(t) for t in args.tasks.split(",")})
    if len(names) < 2 or any(t not in mimicgen.SUBTASKS or t.startswith("push") for t in names):
        raise UserError(f"--tasks must name at least two of {', '.join(MIMICGEN_TASKS)} (got {args.tasks!r}); "
                        f"one task is 06_eval.py's single-task cell.")
    factor = args.factor or (PAPER_FACTOR if args.scale == "paper" else len(names))
    args = dataclasses.replace(args, tasks=",".join(names), factor=factor, policy=subgoals.canonical(args.policy),
                               workers=args.workers or os.cpu_count() or 1,
                               threads=args.threads or torch.get_num_threads())
    training.resolve(cli.narrow(training.Args, args, task=names[0]))      # 05's own checks of the other names
    return args


def task_list(args):
    return args.tasks.split(",")


def per_task(args):
    """Demos per member: F x the single-task episodes (05's --demos at this scale) over the tasks."""
    return math.ceil(args.factor * args.demos / len(task_list(args)))


def member_args(args, task):
    """05's configuration of one task's member dataset: the single-task cell's, with the mixture's demo count
    (another count than the single task's: a file of its own, `_n<count>`)."""
    m = training.with_paths(cli.narrow(training.Args, args, task=task, demos=per_task(args), dataset="", run=""))
    stem = os.path.splitext(os.path.basename(m.dataset))[0] + ("" if m.demos == args.demos else f"_n{m.demos}")
    return dataclasses.replace(m, dataset=os.path.join(args.data_dir, stem + ".hdf5"))


def manifest_path(args):
    """The mixture's manifest (its members and their content hashes): the run's `dataset`."""
    tag = "" if args.tasks == ",".join(MIMICGEN_TASKS) else "_" + cli.digest({"tasks": args.tasks}, 6)
    return os.path.join(args.data_dir, f"multi{'_image' if args.obs == 'image' else ''}"
                                       f"{'' if args.scale == 'course' else '_' + args.scale}"
                                       f"{'' if args.demos_from == 'generated' else '_scripted'}{tag}.json")


def train_args(args, run=None):
    """05's configuration of the mixture's run: the single-task one with l_t F times as wide."""
    planner = dataclasses.replace(args.planner, latent=args.planner.latent * args.factor)
    targs = cli.narrow(training.Args, args, task="multi", dataset=manifest_path(args), resume=True, planner=planner,
                       run=run or "")
    if run is None:   # runs/<manifest's name>/<policy>[-<hash of a configuration other than the scale's>]
        base = train_args(resolve(at_scale(args.scale, obs=args.obs, policy=args.policy, tasks=args.tasks,
                                           threads=args.threads, data_dir=args.data_dir)), run="")
        mine = cli.outcome(targs)                       # as 05's: another --steps is another run
        variant = "" if mine == cli.outcome(base) else "-" + cli.digest(mine)
        stem = os.path.splitext(os.path.basename(targs.dataset))[0]     # the mixture: its obs, scale, data, tasks
        targs = dataclasses.replace(targs, run=os.path.join("runs", stem, args.policy + variant))
    return targs


# ============================================================================ 2. The mixture
def make_mixture(args):
    """Each member dataset made and labelled as its single-task cell's (05's `prepare`), the manifest
    written when it changed, and (image) the shared encoder trained; returns the checkpoint's env_args."""
    members, env_args = {}, {}
    for task in task_list(args):
        m = member_args(args, task)
        env_args[task] = training.prepare(m)
        members[task] = {"dataset": m.dataset, "fingerprint": artifacts.fingerprint(m.dataset)}
    manifest = {"tasks": task_list(args), "obs": args.obs, "factor": args.factor, "per_task": per_task(args),
                "members": members}
    path = manifest_path(args)
    if artifacts.read(path, artifacts.read_json, "mixture manifest") != manifest:
        artifacts.write_json(path, manifest)
    if args.obs == "image":
        shared_weights(path, manifest, args)
    return {"members": members, "env_args": env_args}


def shared_weights(path, manifest, args):
    """The shared frozen encoder's FrameEncoder weights, trained once beside the manifest `path`: BC-pretrained
    (encoders/bc_encoder.py) on BC_FRAMES random training frames of each task, or VIP (encoders/vip.py) on every agentview frame."""
    def frames():   # read only when the VIP encoder has to be trained
        out = {}
        for task, m in manifest["members"].items():
            with data.open_dataset(m["dataset"]) as f:
                names = data.masks(f)["train"]
            out.update({f"{task}/{n}": x for n, x in vip.frames(m["dataset"], names).items()})
        return out

    def shares():   # the same for BC: one pseudo-demo per task, its frames drawn from all its training steps
        rng, out = np.random.default_rng(args.seed), {}
        for task, m in manifest["members"].items():
            demos = bc_encoder.dataset_demos(m["dataset"])
            pool = {k: np.concatenate([d["obs"][k] for d in demos.values()]) for k in next(iter(demos.values()))["obs"]}
            actions = np.concatenate([d["actions"] for d in demos.values()])
            pick = np.sort(rng.choice(len(actions), min(BC_FRAMES, len(actions)), replace=False))
            out[task] = {"obs": {k: v[pick] for k, v in pool.items()}, "actions": actions[pick]}
        return out
    if args.image_encoder == "bc":
        return bc_encoder.encoder_weights(path, shares, args.subgoals.vip_dim, args.bc, args.seed, args.device)
    return vip.encoder(path, frames, args.subgoals, args.device).state_dict()


def features_cache(member, manifest, kind):
    """Where a member's features through the shared encoder (of `kind`, 05's --image-encoder) are kept."""
    return (f"{os.path.splitext(member)[0]}.{os.path.splitext(os.path.basename(manifest))[0]}"
            f"{'.bc' if kind == 'bc' else ''}.features.hdf5")


def object_width(manifest):
    """The widest task's object vector: the state mixture pads every task's to it."""
    def width(path):
        with data.open_dataset(path) as f:
            return int(f["data"][data.check_layout(f)[0]]["obs"]["object"].shape[-1])
    return max(width(m["dataset"]) for m in manifest["members"].values())


def pad_object(obs, width):
    """Beyond the paper: a task's object vector zero-padded at its end to `width` (any leading axes)."""
    x = np.asarray(obs["object"])
    return {**obs, "object": np.concatenate([x, np.zeros((*x.shape[:-1], width - x.shape[-1]), x.dtype)], -1)}


def balanced_stats(groups, keys, std_floor=data.STD_FLOOR):
    """The mixture's normaliser with each task weighted equally: groups, one {demo: demo} per task.
        mean = (1/K) sum_k mean_k,   var = (1/K) sum_k [var_k + (mean_k - mean)^2]"""
    stats = {}
    for k in keys:
        rows = [np.concatenate([d["obs"][k].reshape(len(d["actions"]), -1) for d in g.values()]) for g in groups]
        # BEGIN SOLUTION (assignment 7)
        means, vars_ = np.stack([r.mean(0) for r in rows]), np.stack([r.var(0) for r in rows])   # (K, D) each
        mean = means.mean(0)                                                                     # (D,)
        stats[k] = {"mean": mean, "std": np.maximum(np.sqrt((vars_ + (means - mean) ** 2).mean(0)), std_floor)}
        # END SOLUTION
    return stats


def load_mixture(args, targs):
    """05's (train set, validation set, stats, encoder weights) over the members: one demo dict with
    names `<task>/<demo>`, the tasks in order, and each task's window rows for the balanced draw."""
    manifest = artifacts.read(targs.dataset, artifacts.read_json, "mixture manifest")
    features = training.mode(targs) == "features"
    weights = shared_weights(targs.dataset, manifest, targs) if features else None
    width = None if features else object_width(manifest)
    feats = {t: vip.features(m["dataset"], weights, targs.device,
                                 features_cache(m["dataset"], targs.dataset, targs.image_encoder))
             for t, m in manifest["members"].items()} if features else {}
    split_sets, stats = {}, None
    for split in ("train", "valid"):
        groups = {}
        for task, m in manifest["members"].items():
            demos, labels = training.load_split(targs, split, feats.get(task), m["dataset"])
            if demos:
                groups[task] = ({f"{task}/{n}": d if features else {**d, "obs": pad_object(d["obs"], width)}
                                 for n, d in demos.items()}, {f"{task}/{n}": v for n, v in labels.items()})
        if split == "train":   # what the networks read: features (or the padded state) and proprio
            keys = gmm_rnn.PROPRIO_KEYS + [vip.FEATURES] if features else data.LOW_DIM_KEYS
            stats = balanced_stats([g[0] for g in groups.values()], keys)
        loaded = ({n: d for g in groups.values() for n, d in g[0].items()},
                  {n: v for g in groups.values() for n, v in g[1].items()})
        split_sets[split], _ = training.load_arrays(targs, split, stats, loaded=loaded) if groups else (None, None)
        if split_sets[split] is not None:
            counts = [sum(len(d["actions"]) for d in g[0].values()) for g in groups.values()]
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
            split_sets[split]["task_rows"] = np.stack([starts, counts], 1)          # (K, 2): first row, rows
    return split_sets["train"], split_sets["valid"], stats, weights


def balanced_windows(train_set, rng, n):
    """n window starts: a task k ~ U{1..K}, then one of its windows ~ U (each task 1/K of a batch)."""
    first, count = train_set["task_rows"].T                                 # (K,), (K,)
    # BEGIN SOLUTION (assignment 7)
    k = rng.integers(len(count), size=n)                                    # (n,) tasks
    return first[k] + rng.integers(0, count[k])                             # (n,) window starts
    # END SOLUTION


def mixture(args, made=None):
    """05's `source` of a multi-task run: make the mixture (or take `made`, make_mixture's return, when the
    caller made it already), load it, draw balanced batches."""
    return (lambda targs: made or make_mixture(args), lambda targs: load_mixture(args, targs), balanced_windows)


# ============================================================================ 3. The multi-task agent
class MultiAgent(evaluation.Agent):
    """06's Agent of a multi-task checkpoint, acting in `task`: the state mixture pads the task's object
    vector as in training; subgoal progress (fluctuations) is measured against that task's demos."""

    def __init__(self, ckpt_path, device="cpu", sample=False, decode=True, task=None, dataset=None):
        super().__init__(ckpt_path, device, sample, decode, dataset=dataset)
        members = self.env_args["members"]
        if task not in members:
            raise UserError(f"{ckpt_path} was trained on {', '.join(members)}, not {task}.")
        self.task, self.member = task, members[task]["dataset"]
        self.width = None if self.mode == "features" else len(self.stats["object"]["mean"])

    def inputs(self, obs):
        return super().inputs(obs if self.width is None else pad_object(obs, self.width))

    def demo_vectors(self, split="train"):
        demos = data.load_demos(self.member, data.LOW_DIM_KEYS, split)
        if self.mode != "features":
            return {n: data.obs_vector(pad_object(d["obs"], self.width), self.stats, data.LOW_DIM_KEYS)
                    for n, d in demos.items()}
        feats = vip.features(self.member, self.models["frames"].frame.state_dict(),
                             path=features_cache(self.member, self.args.dataset, self.args.image_encoder))
        return {n: data.obs_vector({vip.FEATURES: feats[n]}, self.stats, [vip.FEATURES]) for n in demos}


# ============================================================================ 4. Evaluation and table
def evaluate(args):
    """Train the mixture's policy if a record is missing, then every task's missing seeds; returns
    {task: records}. Records: <results>/multitask/cells, one per task and seed."""
    args = resolve(args)
    targs = train_args(args)
    made = make_mixture(args)                           # the records key on the manifest's hash
    outcome, key = evaluation.record_key(args, targs.dataset)
    cells = os.path.join(args.results, "multitask")
    paths = {t: [evaluation.cell_path(cells, t, args.obs, args.policy, args.scale, key, s) for s in range(args.seeds)]
             for t in task_list(args)}
    if not all(os.path.exists(p) for ps in paths.values() for p in ps):
        training.train(targs, mixture(args, made))      # a no-op when the checkpoint is complete
    ckpt = os.path.join(targs.run, "checkpoint.pt")
    with open(os.path.join(targs.run, "losses.csv")) as f:   # the training's wall time, whoever trained it
        train_s = float(list(csv.DictReader(f))[-1]["time_s"])
    manifest = artifacts.read(targs.dataset, artifacts.read_json, "mixture manifest")
    records = {t: evaluation.run_seeds(args, ckpt, t, paths[t], {
        "key": key, "outcome": outcome, "scale": args.scale, "data": mimicgen.kind(manifest["members"][t]["dataset"]),
        "multitask": manifest, "train_wall_s": train_s}, MultiAgent) for t in task_list(args)}
    print(rows({args.policy: records}, task_list(args))[0])
    return records


def rows(by_policy, task_names, seeds=None):
    """Markdown: one row per policy, mean +- std over seeds per task, the average over tasks (per seed,
    then mean +- std over seeds), the paper's average beside; and {policy: {task: mean, "average": mean}}
    (nan where records are missing), which the heat-map draws. With `seeds`
    (the count asked for) every policy gets a row, and one that lacks records says how many of
    tasks x seeds it has (0: queued)."""
    short = {t: t.replace("_", " ") for t in task_names}
    lines = ["| policy | " + " | ".join(short[t] for t in task_names) + " | average | paper (average) |",
             "|---|" + "---|" * (len(task_names) + 2)]
    means = {}
    for policy in [p for p in subgoals.POLICIES if p in by_policy or seeds is not None]:
        recs = by_policy.get(policy, {})
        cells, means[policy] = [], {}
        for t in task_names:
            rates = [r["success_rate"] for r in sorted(recs.get(t, []), key=lambda r: r["seed"])]
            cells.append(f"{np.mean(rates):.2f} ± {np.std(rates):.2f}" if rates else "-")
            means[policy][t] = float(np.mean(rates)) if rates else float("nan")
        seeds_all = sorted(set.intersection(*[{r["seed"] for r in recs.get(t, [])} for t in task_names]))
        per_seed = [np.mean([next(r["success_rate"] for r in recs[t] if r["seed"] == s) for t in task_names])
                    for s in seeds_all]     # the average over tasks, only on seeds every task has
        avg = f"{np.mean(per_seed):.2f} ± {np.std(per_seed):.2f}" if per_seed else "-"
        means[policy]["average"] = float(np.mean(per_seed)) if per_seed else float("nan")
        have = sum(len(recs.get(t, [])) for t in task_names)
        name = policy if seeds is None or have >= seeds * len(task_names) else \
            f"{policy} ({have} of {seeds * len(task_names)} records)"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {avg} | {PAPER.get(policy, '-')} |")
    return "\n".join(lines) + "\n", means


def multitask_claims(by_policy, task_names, seeds, label):
    """The paper's claims on the policies with every record (tasks x seeds): C1 and C2 as Table I's
    (paper/claims.py), and Sec. V-E's own finding, "PDS-v1 achieves the highest success rate". Markdown lines."""
    done = {p: [recs[t] for t in task_names] for p, recs in by_policy.items()
            if all(len(recs.get(t, [])) >= seeds for t in task_names)}
    lines = claims.success_claims(label, done)
    stats = {p: claims.average(per_task) for p, per_task in done.items()}
    lines.append(claims.best_claim(stats, "pds-v1", f"MT ({label})", "PDS-v1 has the best multi-task average (Sec. V-E)"))
    return lines


def figure(means, task_names, path, what):
    """The table as a heat-map, from rows()'s means: a policy per row (all ten), a task per column,
    then our average and the paper's (blank where it gives none, or where records are missing)."""
    grid = np.full((len(subgoals.POLICIES), len(task_names) + 2), np.nan)
    for i, policy in enumerate(subgoals.POLICIES):
        mine = means.get(policy, {})
        grid[i, :-1] = [mine.get(t, np.nan) for t in task_names] + [mine.get("average", np.nan)]
        grid[i, -1] = float(PAPER[policy].split()[0]) if policy in PAPER else np.nan
    artifacts.heatmap(grid, [t.replace("_", " ") for t in task_names] + ["average", "paper (average)"],
                      list(subgoals.POLICIES), path, f"multi-task success ({what})")
    return grid


def table(args):
    """The multi-task table (every policy, every task) from the records, with the cells' wall time;
    results/multitask/table.md, and a heat-map per mixture (table_<obs>_<scale>.png)."""
    recs = evaluation.load_cells(os.path.join(args.results, "multitask"))
    if not recs:
        raise UserError(f"no multi-task results in {args.results}/multitask/cells; run "
                        f"`python 08_multitask.py --policy pds-l1` first.")
    wanted = table1.parse_where(args.where)
    recs = [r for r in recs if table1.matches(where_fields(r), wanted)]
    if not recs:
        raise UserError(f"no multi-task record in {args.results}/multitask/cells matches --where {args.where}.")
    out = []
    for (obs, scale, tasks_) in sorted({(r["obs"], r["scale"], ",".join(r["multitask"]["tasks"])) for r in recs}):
        mine = [r for r in recs if (r["obs"], r["scale"], ",".join(r["multitask"]["tasks"])) == (obs, scale, tasks_)]
        one_key(mine, args)
        by_policy = {}
        for r in mine:
            by_policy.setdefault(r["policy"], {}).setdefault(r["task"], []).append(r)
        wall = {p: max(r["train_wall_s"] for rs in v.values() for r in rs) + sum(r["wall_s"] for rs in v.values()
                                                                                for r in rs) for p, v in by_policy.items()}
        seeds = max(r["args"]["seeds"] for r in mine)    # the count asked for, as the records say
        names = tasks_.split(",")
        text, means = rows(by_policy, names, seeds)
        figure(means, names, os.path.join(args.results, "multitask", f"table_{obs}_{scale}" + (
            "" if tuple(names) == MIMICGEN_TASKS else "_" + cli.digest(names, 6)) + ".png"), f"{obs}, {scale}")
        out.append(f"Multi-task ({obs}, {scale}; {mine[0]['multitask']['per_task']} demos per task, "
                   f"factor {mine[0]['multitask']['factor']}; wall time per policy, training + the recorded "
                   f"seeds' rollouts: " + ", ".join(f"{p} {wall[p] / 60:.0f} min" for p in sorted(wall, key=subgoals.POLICIES.index)) + ")\n\n" + text
                   + "\nClaims, on the policies with all their records:\n"
                   + "\n".join(multitask_claims(by_policy, names, seeds, f"multi-task, {obs}, {len(names)} tasks")) + "\n")
    text = "\n".join(out)
    artifacts.write_text(os.path.join(args.results, "multitask", "table.md"), text)
    if args.readme:
        table1.into_markdown(args.readme, "<!-- multitask -->", text,
                                                        end="<!-- /multitask -->")
    print(text)
    return text


def where_fields(rec):
    """What --where matches a record on: its settings (outcome), `dataset` (the mixture's fingerprint) and `key`."""
    outcome = rec.get("outcome", {})
    return {**outcome, "dataset": outcome.get("dataset_fingerprint", ""), "key": rec.get("key", "")}


def one_key(recs, args):
    """A table never pools: one mixture's records of a policy under more than one key (other settings, or
    member files remade with other content) are refused, naming the keys and how to pick one."""
    keys = {}
    for r in recs:
        keys.setdefault(r["policy"], {}).setdefault(r.get("key", ""), []).append(r)
    clashes = [f"{p}: " + ", ".join(f"key {k} on data {where_fields(rs[0])['dataset'][:6]} "
                                    f"({len(rs)} records)" for k, rs in sorted(ks.items()))
               for p, ks in sorted(keys.items()) if len(ks) > 1]
    if clashes:
        raise UserError(f"{args.results}/multitask/cells holds one mixture's records of a policy under more than one "
                        f"key ({'; '.join(clashes)}), and a table never pools them: pick with --where "
                        f"dataset=<fingerprint> or key=<key> (or a setting, e.g. steps=5000).")


def sweep_order(policies):
    """--policies of `sweep` -> canonical names; all: the four the paper reports first, then Table I's order."""
    if policies == "all":
        return [p for p in PAPER_FIRST] + [p for p in subgoals.POLICIES if p not in PAPER_FIRST]
    return list(dict.fromkeys(subgoals.canonical(p) for p in policies.split(",")))


def sweep(args):
    """Every policy's cell in turn (each trains if needed, evaluates its missing seeds); {policy: records}."""
    return {p: evaluate(cli.narrow(Args, args, policy=p)) for p in sweep_order(args.policies)}   # eval's own keys


def scaled(cls, argv):   # `table` has no scale
    return scales.from_argv(cls, argv) if cls in (Args, Sweep) else None


def main(args):
    if isinstance(args, Table):
        return table(args)
    return sweep(args) if isinstance(args, Sweep) else evaluate(args)


if __name__ == "__main__":
    cli.run(main, {"eval": Args, "sweep": Sweep, "table": Table}, default="eval", defaults=scaled)
