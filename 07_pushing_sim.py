"""07 - The paper's real-world pushing study, in simulation (paper Sec. V-F, Fig. 5, Table II).

"Each policy was trained on 20 demonstrations. Each of the ten policies were then tested
for the two tasks for 20 trials": Task 1 pushes a box to a blue goal point, Task 2 pushes
it around an obstacle box on the way (tasks/push.py: `push1`, `push2`; the robot starts
away from the box, makes contact and pushes, with non-prehensile contact throughout).
Here the robot, camera and boxes are robosuite's, the demonstrations are MimicGen-generated
from the teleoperator model's 10 sources (datagen/; `--demos-from scripted`: the scripted
expert's), and every policy is trained (05_train.py) and tested (06_eval.py's seeded rollouts:
trial i starts from rng([seed, i, draw, 2026]), the expert's final frame is the goal, a failed
expert run is redrawn) exactly as in the simulated study; only the data budget is the paper's real one.

    Table II (paper, real robot, successes of 20):
    policy   goal time-I time-II visual-I visual-II language-I PDS-t2 PDS-v1 PDS-v2 PDS-l1
    Task 1    1     3      3       3        5          8         6      7      8     13
    Task 2    0     0      1       2        3          4         4      4      6      8

Sections
  1. The study's budget (20 demos, 20 trials) and the paper's Table II
  2. Data, training and trials, each cached (a rerun does only what is missing)
  3. Table II (Markdown + bar plot)
  4. Fig. 5(d, e): decoded subgoal images of an image-based planner beside the real frames

Run
  python 07_pushing_sim.py                 # the whole state-based study: ~1.5-2 h on 2 cores
  -> Table II (k/20 per policy and task, the paper's beside), results/pushing/table2_state.{md,png}
  python 07_pushing_sim.py --obs image     # the same with camera observations (hours on a CPU)
  python 07_pushing_sim.py figure          # results/pushing/fig5_push1_visual-1.png (trains the image run, ~15 min)

Imports 01_data.py, 02_subgoals.py, 05_train.py, 06_eval.py; the last chapter.
"""
import dataclasses
import importlib
import os
import time
from dataclasses import dataclass, field

import numpy as np

import tasks
from common import artifacts, cli
from datagen import mimicgen

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")
UserError = data.UserError
COURSE = training.at_scale("course")      # the study's networks: 05's course scale


@dataclass
class Args:
    """`study` (the default): Table II in simulation, every missing cell trained and tried.
    `table` rebuilds it from the records; `figure` draws Fig. 5(d, e)."""
    obs: str = "state"
    """state | image"""
    image_encoder: str = "joint"
    """image runs: joint (encoders trained with the networks; Fig. 5(d, e) shows the planner's own decoded
    frames) | frozen (05's course image mode: cached VIP features, minutes instead of hours; no figure)"""
    tasks: str = "push1,push2"
    """comma-separated pushing tasks (Task 1, Task 2)"""
    policies: str = "all"
    """comma-separated policies, or all (the ten of Table II)"""
    demos: cli.Count = 20
    """demonstrations per task (Sec. V-F: 20)"""
    demos_from: str = "generated"
    """how they are made: generated (MimicGen from datagen/teleop.py's 10 source demos) | scripted"""
    trials: cli.Count = 20
    """test trials per policy and task (Sec. V-F: 20)"""
    steps: cli.Natural = 0
    """gradient steps per policy (0: the study's default for --obs, see STEPS)"""
    seed: cli.Natural = 0
    """seed of the demos, the training runs and the trials"""
    workers: cli.Natural = 0
    """rollout and collection worker processes (0: all cores); results do not depend on it"""
    figure_policy: str = "visual-1"
    """figure: the image-based policy whose planner is shown (Fig. 5(d, e) shows visual-I)"""
    figure_task: str = "push1"
    """figure: the task (Fig. 5 shows Task 1)"""
    data: str = "data/pushing"
    """folder of the study's datasets (<task>.hdf5, <task>_image.hdf5)"""
    runs: str = "runs/pushing"
    """folder of the study's training runs (<task>/<obs>/<policy>/)"""
    results: str = "results/pushing"
    """folder of the trial records, Table II and the figure"""
    device: str = "cpu"
    """cpu | cuda (training; rollouts run on the CPU workers)"""
    subgoals: training.SubgoalArgs = field(default_factory=lambda: COURSE.subgoals)
    """02_subgoals.Args"""
    planner: training.PlannerArgs = field(default_factory=lambda: COURSE.planner)
    """03_cvae.Args (05's course scale)"""
    policy_net: training.PolicyArgs = field(default_factory=lambda: COURSE.policy_net)
    """04_policy.Args (05's course scale)"""


# ============================================================================ 1. Budget and the paper's table
# DEVIATION: the paper does not give its real-robot training budget. With 20 demos (~5k
# steps of data) the course network is trained for fewer steps than 05's course default
# (5000), so that the twenty runs fit a laptop: 1.5-3.5 min each on 2 cores (state).
STEPS = {"state": 2000, "image": 500}
PAPER = {  # Table II, successes of 20: (Task 1, Task 2)
    "goal": (1, 0), "time-1": (3, 0), "time-2": (3, 1), "visual-1": (3, 2), "visual-2": (5, 3),
    "language-1": (8, 4), "pds-t2": (6, 4), "pds-v1": (7, 4), "pds-v2": (8, 6), "pds-l1": (13, 8)}
TASKS = {"push1": ("Task 1", "push to the goal"), "push2": ("Task 2", "around the obstacle")}  # PAPER's columns
NAMES = {"goal": "Goal-Cond.", "time-1": "Time-I", "time-2": "Time-II", "visual-1": "Visual-I",
         "visual-2": "Visual-II", "language-1": "Language-I", "pds-t2": "PDS-t2", "pds-v1": "PDS-v1",
         "pds-v2": "PDS-v2", "pds-l1": "PDS-l1"}


def resolve(args):
    """Names made canonical and checked, once, where they come in from a user."""
    if args.obs not in ("state", "image"):
        raise UserError(f"unknown observation modality {args.obs!r}; choose state or image.")
    if args.image_encoder not in ("joint", "frozen"):
        raise UserError(f"unknown --image-encoder {args.image_encoder!r}; choose joint or frozen.")
    task_list = [tasks.resolve(t) for t in args.tasks.split(",")]
    for t in task_list + [tasks.resolve(args.figure_task)]:
        if t not in TASKS:
            raise UserError(f"{t} is not a pushing task; the study runs {' and '.join(TASKS)} (06_eval.py runs the others).")
    policies = subgoals.POLICIES if args.policies == "all" else [subgoals.canonical(p) for p in args.policies.split(",")]
    if args.demos_from not in ("generated", "scripted"):
        raise UserError(f"unknown --demos-from {args.demos_from!r}; choose generated or scripted.")
    if args.demos < 2 or args.trials < 1:
        raise UserError(f"--demos must be >= 2 and --trials >= 1 (got {args.demos}, {args.trials}).")
    return dataclasses.replace(args, tasks=",".join(task_list), policies=",".join(policies),
                               figure_task=tasks.resolve(args.figure_task),
                               figure_policy=subgoals.canonical(args.figure_policy),
                               workers=args.workers or os.cpu_count() or 1)


def steps(args, obs):
    """--steps, or the study's default for the modality (the figure's run is always image)."""
    return args.steps or STEPS[obs]


# ============================================================================ 2. Data, training, trials
def dataset(args, task, obs):
    """The study's 20 demos of a task, collected once. Every demo trains (the paper's 20):
    no validation split."""
    path = os.path.join(args.data, f"{task}{'_image' if obs == 'image' else ''}.hdf5")
    if not os.path.exists(path):
        mimicgen.make(args.demos_from, task=task, n=args.demos, images=obs == "image", workers=args.workers,
                      seed=args.seed, valid_frac=0.0, out=path)
    with data.open_dataset(path) as f:
        n = len(data.masks(f)["train"])
    if n != args.demos:
        raise UserError(f"{path} holds {n} training demos, not --demos {args.demos}; "
                          f"move it away (or pass --demos {n}) and rerun.")
    return path


def train_config(args, task, obs, policy):
    """05's configuration of one policy's run in the study (its dataset collected if missing)."""
    return training.at_scale("course", task=task, obs=obs, policy=policy, steps=steps(args, obs), demos=args.demos,
                             image_encoder=args.image_encoder,
                             dataset=dataset(args, task, obs), run=os.path.join(args.runs, task, obs + (
                                 "-frozen" if obs == "image" and args.image_encoder == "frozen" else ""), policy),
                             resume=True, workers=args.workers, seed=args.seed, device=args.device,
                             subgoals=args.subgoals, planner=args.planner, policy_net=args.policy_net)


def train_one(args, task, obs, policy):
    """Train (or finish, or reuse) one policy's run; returns its checkpoint path."""
    return training.train(train_config(args, task, obs, policy))


def trials(args, task, obs, policy):
    """The policy's 20 seeded trials on a task: trained first if needed, cached as one
    06_eval-style record (results/pushing/cells/...) keyed by every setting of the run."""
    targs = train_config(args, task, obs, policy)
    outcome, key = evaluation.record_key(targs, targs.dataset, trials=args.trials)
    path = evaluation.cell_path(args.results, task, obs, policy, "pushing", key, args.seed)
    with artifacts.locked(path):       # one writer per record; a second waits, then reuses it
        rec = evaluation.read_record(path)
        if rec is not None and rec.get("outcome") == outcome:
            return rec
        ckpt = train_one(args, task, obs, policy)      # 05 refuses a run of another length (its --steps)
        t0 = time.time()
        outs = list(evaluation.run_rollouts(ckpt, task, [(args.seed, i) for i in range(args.trials)], args.workers, 0.1,
                                            f"trials {policy} {task}", dataset=targs.dataset))
        rec = {"task": task, "obs": obs, "policy": policy, "seed": args.seed, "scale": "pushing", "key": key,
               "outcome": outcome, "train_steps": steps(args, obs), "demos": args.demos, "commit": artifacts.commit(),
               "machine": artifacts.machine(),
               "args": dataclasses.asdict(args), "checkpoint": ckpt, "success_rate": float(np.mean([o["success"] for o in outs])),
               "successes": int(sum(o["success"] for o in outs)), "wall_s": round(time.time() - t0, 1),
               "plan": outs[0]["plan"], "rollouts": evaluation.compact(outs)}
        rec = artifacts.write_json(path, rec)
        print(f"{policy:>10}  {task}  {obs}  {rec['successes']}/{args.trials}")
        return rec


def study(args):
    t0 = time.time()
    for task in args.tasks.split(","):
        for policy in args.policies.split(","):
            trials(args, task, args.obs, policy)
    text = table(args)          # every cached cell of this budget: a rerun of one task keeps the other
    print(f"study done in {(time.time() - t0) / 60:.1f} min")
    return text


# ============================================================================ 3. Table II
def table(args):
    """Table II's layout from the cached records of this budget: one row per policy, `k/20`
    per task, the paper's real-robot numbers beside."""
    records = [r for r in evaluation.load_cells(args.results) if r["obs"] == args.obs and r.get("scale") == "pushing"
               and r["train_steps"] == steps(args, args.obs)]
    if not records:
        raise UserError(f"no pushing results in {args.results}/cells for --obs {args.obs} at "
                          f"{steps(args, args.obs)} training steps; "
                          f"run `python 07_pushing_sim.py --obs {args.obs}` first.")
    task_list = sorted({r["task"] for r in records})
    got = {}
    for r in records:   # one record per policy and task: two (another seed, data or settings) are never merged
        got.setdefault((r["policy"], r["task"]), []).append(r)
    clash = [f"{p} {t}: {', '.join(sorted(str(r.get('key')) for r in rs))}" for (p, t), rs in sorted(got.items()) if len(rs) > 1]
    if clash:
        raise UserError(f"{args.results}/cells holds more than one record of a policy and task at this budget "
                        f"({'; '.join(clash)}); move the ones this table should not show out of the folder and rerun.")
    got = {k: rs[0] for k, rs in got.items()}
    head = " | ".join(f"{TASKS[t][0]} (ours)" for t in task_list)
    lines = [f"Table II in simulation ({args.obs} observations, {records[0]['demos']} demos, "
             f"{records[0]['train_steps']} training steps per policy)", "",
             f"| Policy | {head} | " + " | ".join(f"{TASKS[t][0]} (paper, real)" for t in task_list) + " |",
             "|---|" + "---|" * (2 * len(task_list))]
    for p in subgoals.POLICIES:
        if not any((p, t) in got for t in task_list):
            continue
        ours = [f"{got[p, t]['successes']}/{len(got[p, t]['rollouts'])}" if (p, t) in got else "-" for t in task_list]
        paper = [f"{PAPER[p][list(TASKS).index(t)]}/20" for t in task_list]
        lines.append(f"| {NAMES[p]} | " + " | ".join(ours + paper) + " |")
    # the trials' goals come from the scripted expert (a failed run is redrawn): how often it succeeded
    expert = [next((f"{len(r['rollouts'])}/{len(r['rollouts']) + sum(o['draw'] for o in r['rollouts'])}"
                    for (_, t2), r in got.items() if t2 == t), "-") for t in task_list]
    lines.append("| *scripted expert (gives the goals; its runs)* | " + " | ".join(expert + ["-"] * len(task_list)) + " |")
    text = "\n".join(lines) + "\n"
    os.makedirs(args.results, exist_ok=True)
    with open(os.path.join(args.results, f"table2_{args.obs}.md"), "w") as f:
        f.write(text)
    bars(got, task_list, os.path.join(args.results, f"table2_{args.obs}.png"), args.obs)
    print(text)
    return text


def bars(got, task_list, path, obs):
    plt = artifacts.pyplot()
    pols = [p for p in subgoals.POLICIES if any((p, t) in got for t in task_list)]
    fig, axes = plt.subplots(1, len(task_list), figsize=(5.5 * len(task_list), 3.4), squeeze=False)
    x = np.arange(len(pols))
    for ax, t in zip(axes[0], task_list):
        ours = [got[p, t]["success_rate"] * 20 if (p, t) in got else np.nan for p in pols]
        ax.bar(x - 0.2, ours, 0.4, label=f"ours (sim, {obs})")
        ax.bar(x + 0.2, [PAPER[p][list(TASKS).index(t)] for p in pols], 0.4, label="paper (real robot)")
        ax.set_xticks(x, [NAMES[p] for p in pols], rotation=45, ha="right")
        ax.set_ylim(0, 20)
        ax.set_ylabel("successes of 20")
        ax.set_title(": ".join(TASKS[t]))
        ax.legend(fontsize=8)
    fig.tight_layout()
    artifacts.save_figure(fig, path, 120, say=False)


# ============================================================================ 4. Fig. 5(d, e)
def figure(args, columns=4):
    """From trial 0's initial state, follow the expert's run; at `columns` states along it
    show the real frame (top), the planner's decoded subgoal image(s) there (middle), and the
    expert's real frame nearest to the (first) decoded subgoal, with its time (bottom)."""
    plt = artifacts.pyplot()
    task, policy = args.figure_task, args.figure_policy
    if not subgoals.parts(policy):
        raise UserError("the goal-conditioned policy has no planner to show; pick another --figure-policy.")
    if args.image_encoder != "joint":
        raise UserError("Fig. 5(d, e) shows the planner's own decoded frames, which only --image-encoder joint has.")
    ckpt = train_one(args, task, "image", policy)
    env = tasks.make(task, use_camera_obs=True)
    ep, _ = data.run_episode(task, evaluation.trial_seed(args.seed, 0), images=True, env=env)   # trial 0's expert run
    run = [{k: v[t] for k, v in ep["obs"].items()} for t in range(len(ep["actions"]))]
    agent = evaluation.Agent(ckpt)
    agent.reset(run[-1])
    real = np.stack([o["agentview_image"] for o in run]).astype(np.float32) / 255   # (N, 84, 84, 3)
    at = np.linspace(0, len(run) - 1, columns + 1)[:-1].astype(int)
    n_sub = len(agent.parts)
    fig, axes = plt.subplots(2 + n_sub, columns, figsize=(2.2 * columns, 2.3 * (2 + n_sub)), squeeze=False)
    show = lambda ax, im, title: (ax.imshow(np.clip(im[::-1], 0, 1)), ax.set_title(title, fontsize=8), ax.axis("off"))
    for c, t in enumerate(at):
        agent.act(run[t])                                         # plans l_t, decodes g(s_t)
        sub = agent.subgoal[0, :, 0].cpu().numpy()                # agentview, (n_sub, 84, 84, 3) in [0, 1]
        show(axes[0, c], real[t], f"real frame, t={t}")
        for k in range(n_sub):
            show(axes[1 + k, c], sub[k], f"predicted {agent.parts[k]} subgoal")
        near = int(((real - sub[0]) ** 2).mean((1, 2, 3)).argmin())
        show(axes[1 + n_sub, c], real[near], f"nearest real frame, t={near}")
    fig.suptitle(f"{task}, {policy} (image): decoded subgoals from trial 0's run (Fig. 5(d, e))", fontsize=10)
    fig.tight_layout()
    os.makedirs(args.results, exist_ok=True)
    path = os.path.join(args.results, f"fig5_{task}_{policy}.png")
    artifacts.save_figure(fig, path, 120)
    return path


@dataclass
class Table(Args):
    """`table`: Table II from the cached records of this budget (nothing is trained or tried)."""


@dataclass
class Figure(Args):
    """`figure`: Fig. 5(d, e), the decoded subgoal images of an image-based planner (trains its run if needed)."""


def main(args):
    args = resolve(args)
    if isinstance(args, Table):
        return table(args)
    if isinstance(args, Figure):
        return figure(args)
    return study(args)


if __name__ == "__main__":
    cli.run(main, {"study": Args, "table": Table, "figure": Figure}, default="study")
