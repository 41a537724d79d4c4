"""A teleoperator model: the scripted expert driven the way a person drives a SpaceMouse.

MimicGen's source demos (about 10 per task) come from one person teleoperating with a
SpaceMouse (Mandlekar et al. 2023). Our source demos come from this model of such a person,
wrapped around each task's scripted expert (tasks/): the expert decides *where* to go, the
model decides *how* a person gets there. Its parameters are in one place: `FIXED`, set from
what is known about human teleoperation (docs/mimicgen.md, "The teleoperator model") before
any measurement was made with its data, and one pace, `SQUARE_PACE`, fitted once to people's
published Square demos (docs/mimicgen.md, "Calibrating the operator on Square"); `OPERATORS`
holds both operators, and no downstream result tunes either:

- a reaction delay: a person acts on what they saw about 0.2 s ago (a simple visual
  reaction time), so commands lag the scene by 4 steps at 20 Hz; approaching a target they
  overshoot and come back (the corrections);
- a speed per segment: how far the puck is pushed is not the same from one motion to the
  next (a fraction of full deflection, drawn per segment);
- pauses: at a change of motion (reach -> descend, close the gripper, ...) a person often
  stops for a moment to look, 0.2-1 s;
- hand drift: the hand's error is slow and smooth, not white noise: an Ornstein-Uhlenbeck
  drift with a 0.5 s time constant on the six arm dimensions, which the feedback corrects.

Run
  python -m datagen.teleop --task coffee --n 10                       # -> data/coffee_source.hdf5, MimicGen's sources
  python -m datagen.teleop --task coffee --n 10 --operator fixed      # the same person at the pace first fixed
  python -m datagen.teleop calibrate                                  # the fit: ~10 min on 2 cores

Imports 01_data.py and tasks/; imported by datagen/mimicgen.py (`generate` makes its default source
file with it).
"""
import dataclasses
import importlib
import json
import os
from dataclasses import dataclass

import numpy as np

import tasks
from common import artifacts, cli
from tasks import UserError

data = importlib.import_module("01_data")

SOURCE_TAG = 3571        # keeps source-demo draws apart from collection's, generation's and evaluation's
CALIBRATION_TAG = 2718   # ... and the calibration's episodes apart from the source demos'


@dataclass(frozen=True)
class Operator:
    """A person at a SpaceMouse, in control steps of 50 ms (20 Hz)."""
    reaction_steps: int = 4             # 0.2 s: a stop comes up to this late ...
    late_prob: float = 0.5              # ... at this share of the changes of motion
    lag_steps: float = 2.0              # the hand smooths commands over ~0.1 s (first-order lag)
    speed: tuple = (0.7, 1.0)           # fraction of full deflection, drawn per segment
    pause_prob: float = 0.25            # a pause at a change of motion ...
    pause_steps: tuple = (4, 12)        # ... of 0.2 to 0.6 s
    drift_std: float = 0.2              # hand drift, std relative to the command's size ...
    drift_tau_steps: float = 10.0       # ... correlated over 0.5 s


    def at_pace(self, pace):
        """The same person `pace` times quicker: every duration (pauses, late stops, the hand's lag) is
        `pace` times shorter and the puck is pushed `pace` times harder (the clip at full deflection
        still holds). How often they pause or stop late, and how their hand drifts, stay."""
        steps = lambda n: max(1, int(round(n / pace)))
        return dataclasses.replace(self, speed=tuple(v * pace for v in self.speed), reaction_steps=steps(self.reaction_steps),
                                   pause_steps=tuple(steps(n) for n in self.pause_steps), lag_steps=self.lag_steps / pace)


FIXED = Operator()     # as first fixed, from what is known of people, before any measurement
# The pace fitted once, on Square alone, to robomimic's proficient-human Square demos (30,154 frames over
# 200 demos: 150.8 steps); `python -m datagen.teleop calibrate` measures it (docs/mimicgen.md, "Calibrating").
SQUARE_PACE = 2.359   # results/calibration/square_pace.json: 2.3591, rounded
OPERATORS = {"fixed": FIXED, "calibrated": FIXED.at_pace(SQUARE_PACE)}
OPERATOR = OPERATORS["calibrated"]   # the default source demos' operator (every default file since its fit)


class Teleoperator:
    """Wraps a task's scripted expert (made with noise 0): the expert's action is what the
    person means to do given the scene now; the robot gets it smoothed by the hand's lag,
    scaled by the segment's speed, with drift; at a change of motion the person may stop late
    (the last motion goes on for a reaction time) and then pause."""

    def __init__(self, expert, rng, op=OPERATOR):
        self.expert, self.rng, self.op = expert, rng, op
        self.out = np.concatenate([np.zeros(6), [-1.0]])       # at rest, gripper open
        self.drift = np.zeros(6)
        self.segment, self.scale, self.late, self.pause = None, 1.0, 0, 0
        self.held = None

    def act(self):
        if self.late > 0:                                       # stopping late: the last motion goes on
            self.late -= 1
            return self.out.copy()
        if self.pause > 0:                                      # a pause: the arm is held still
            self.pause -= 1
            self.out[:6] = 0
            return self.out.copy()
        a = self.held if self.held is not None else self.expert.act()
        self.held = None
        if a is None:
            return None
        a = np.array(a, float)
        segment = (self.expert.phase, np.sign(a[6]))           # a new motion, or the gripper changes
        if segment != self.segment:
            first = self.segment is None
            self.segment, self.scale = segment, self.rng.uniform(*self.op.speed)
            if not first and self.rng.random() < self.op.late_prob:
                self.late = int(self.rng.integers(1, self.op.reaction_steps + 1))
            if not first and self.rng.random() < self.op.pause_prob:
                self.pause = int(self.rng.integers(self.op.pause_steps[0], self.op.pause_steps[1] + 1))
            if self.late or self.pause:
                self.held = a                                   # the new motion starts after them
                return self.act()
        k = 1.0 / self.op.drift_tau_steps                       # Ornstein-Uhlenbeck: x += -k x + sqrt(2k) std N(0, 1)
        self.drift += -k * self.drift + np.sqrt(2 * k) * self.op.drift_std * self.rng.standard_normal(6)
        a[:3] *= self.scale
        # signal-dependent: the error grows with how hard the puck is pushed, and fades near a target
        a[:6] += self.drift * np.repeat([np.linalg.norm(a[:3]), np.linalg.norm(a[3:6])], 3)
        alpha = 1 - np.exp(-1.0 / self.op.lag_steps) if self.op.lag_steps else 1.0
        self.out[:6] += alpha * (np.clip(a[:6], -1, 1) - self.out[:6])   # first-order lag
        self.out[6] = a[6]
        return self.out.copy()


def driven_by(op):
    """01's run_episode hook: the expert, driven by the operator `op`."""
    return lambda expert, rng: Teleoperator(expert, rng, op)


def _worker(job):
    task, seed, images, camera_size, op = job
    return data._worker_episode((task, seed, images, camera_size, 0.0), driven_by(op))


@dataclass
class Args:
    """Source demos from the teleoperator model, in MimicGen's layout (with datagen_info)."""
    task: str = "coffee"
    """task name (docs/names.md)"""
    n: cli.Count = 10
    """successful demos (MimicGen's source datasets hold about 10)"""
    workers: cli.Count = 1
    """worker processes"""
    seed: cli.Natural = 0
    """episode i uses seed (seed, i, SOURCE_TAG)"""
    images: bool = False
    """also store 84x84 agentview and eye-in-hand frames"""
    camera_size: cli.Count = 84
    """image side in pixels"""
    max_attempts: cli.Natural = 0
    """stop after this many attempts (0: 10 n + 20); the calibrated operator finishes about 1 in 3 on Kitchen"""
    operator: str = "calibrated"
    """the operator's parameters: calibrated (its pace fitted on Square) or fixed (as first set)"""
    valid_frac: cli.NonNegative = 0.0
    """fraction in mask/valid (none: every source demo is a source)"""
    out: str = ""
    """output path; default data/<task>_source.hdf5"""
    overwrite: bool = False
    """replace an existing file"""


def collect_sources(args, exist_ok=False):
    task = tasks.resolve(args.task)
    Env, _ = tasks.get(task)
    out = args.out or os.path.join("data", f"{task}_source.hdf5")
    op = operator(args.operator)
    eps = data.attempts(_worker, lambda i: (task, [args.seed, i, SOURCE_TAG], args.images, args.camera_size, op), args.n,
                        args.workers, args.max_attempts or 10 * args.n + 20, desc=f"teleoperate {task}",
                        journal=(out + ".attempts", None))

    def some(eps):      # no file at all rather than an empty one
        count = 0
        for ep in eps:
            count += 1
            yield ep
        if 0 < count < args.n:
            print(f"note: the teleoperator model finished {count} of the {args.n} {task} sources asked for within its "
                  f"attempt limit; {out} holds {count} (pass --max-attempts for more).")
        if not count:
            raise data.UserError(f"the teleoperator model finished none of its {task} attempts within the task's "
                                 f"{Env.horizon_default}-step horizon; give source demos with --source FILE "
                                 f"(e.g. `python 01_data.py collect --task {task} --n 10 --out FILE`).")

    # provenance: the operator's parameters, in the file. DEVIATION (kept for the files already measured):
    # the fixed operator's files carry none, as they did before there was a second operator, so that they
    # stay the same bytes; a source file without `operator` was made by the fixed one.
    attrs = None if op == FIXED else (lambda: {"operator": json.dumps({"name": args.operator, **dataclasses.asdict(op)})})
    return data.write_new(out, some(eps), Env.env_args_static(args.images, args.camera_size), args, exist_ok, attrs)


def operator(name):
    if name not in OPERATORS:
        raise UserError(f"unknown --operator {name!r}; choose one of: {', '.join(OPERATORS)}.")
    return OPERATORS[name]


def source_operator(path):
    """The operator recorded in a source file (name and parameters), or None where none is (the fixed
    operator's files, collect_sources' DEVIATION, and files it did not make)."""
    with data.open_dataset(path) as f:
        a = f["data"].attrs
        return json.loads(a["operator"]) if "operator" in a else None


# ============================================================================ Calibration on Square
@dataclass
class Calibrate:
    """Fit the operator's pace (Operator.at_pace) on one task to a published human mean length: each
    grid pace drives `episodes` seeded attempts; the pace where the successful attempts' mean length
    crosses the target is interpolated between grid points and measured again."""
    task: str = "square"
    """the anchor task (robosuite's NutAssemblySquare, published human demos)"""
    target: float = 150.8
    """the human mean length in steps (robomimic's proficient-human Square: 30,154 frames / 200 demos)"""
    paces: tuple[float, ...] = (1.0, 1.5, 2.0, 2.5, 3.0)
    """the grid of paces tried"""
    episodes: cli.Count = 30
    """attempts per pace (seeds (seed, i, CALIBRATION_TAG))"""
    seed: cli.Natural = 0
    """the attempts' seed"""
    out: str = "results/calibration/square_pace.json"
    """where the fit's inputs and results are written"""


def finished_lengths(task, seeds, drive=None, noise=0.0, env=None):
    """(successes, the successful attempts' lengths, env) of one attempt per seed, the expert driven by
    `drive` (a run_episode hook such as driven_by(op); None: the expert alone, with action noise `noise`)."""
    ok, good = 0, []
    for seed in seeds:
        ep, env = data.run_episode(task, seed, noise=noise, env=env, operator=drive)
        if ep["success"]:
            ok, good = ok + 1, good + [len(ep["actions"])]
    return ok, good, env


def pace_lengths(task, op, episodes, seed, env=None):
    """(success rate, mean and std length of the successes, env) of `episodes` attempts driven by `op`."""
    ok, good, env = finished_lengths(task, [[seed, i, CALIBRATION_TAG] for i in range(episodes)], driven_by(op), env=env)
    return ok / episodes, float(np.mean(good)) if good else float("nan"), float(np.std(good)) if good else 0.0, env


def calibrate(args):
    task = tasks.resolve(args.task)
    rows, env = [], None
    for pace in sorted(args.paces):
        rate, mean, std, env = pace_lengths(task, FIXED.at_pace(pace), args.episodes, args.seed, env)
        rows.append({"pace": pace, "success": rate, "length": mean, "std": std})
        print(f"pace {pace:.2f}: success {rate:.2f}, length {mean:.1f} +- {std:.1f}", flush=True)
    fit = None
    for a, b in zip(rows, rows[1:]):          # the mean length falls as the pace rises
        if (a["length"] - args.target) * (b["length"] - args.target) <= 0:
            fit = a["pace"] + (a["length"] - args.target) / (a["length"] - b["length"]) * (b["pace"] - a["pace"])
            break
    if fit is None:
        raise UserError(
            f"no pace in {args.paces} brackets {args.target} steps on {task}; widen --paces.")
    rate, mean, std, env = pace_lengths(task, FIXED.at_pace(fit), args.episodes, args.seed, env)
    print(f"fit: pace {fit:.3f} -> success {rate:.2f}, length {mean:.1f} +- {std:.1f} (target {args.target})")
    result = {"task": task, "target": args.target, "episodes": args.episodes, "seed": args.seed, "grid": rows,
              "pace": fit, "at_fit": {"success": rate, "length": mean, "std": std},
              "operator": dataclasses.asdict(FIXED.at_pace(fit))}
    artifacts.write_json(args.out, result)
    return result


def main(args):
    return calibrate(args) if isinstance(args, Calibrate) else collect_sources(args)


if __name__ == "__main__":   # run as datagen.teleop, not __main__: its workers' and journals' names are the same
    me = importlib.import_module("datagen.teleop")   # from every entry point (generate makes sources with it)
    cli.run(me.main, {"teleop": me.Args, "calibrate": me.Calibrate}, default="teleop")
