"""One cell, second by second: where a course cell's wall time goes, part by part, and inside a rollout.

    MUJOCO_GL=egl python bench/cell_timings.py [--task coffee] [--policy pds-l1] [--markdown docs/timings.md]
    MUJOCO_GL=egl python bench/cell_timings.py --tiny      # a few demos, steps and rollouts: a smoke run
    MUJOCO_GL=egl python bench/cell_timings.py --lean python [--markdown docs/timings.md]   # today's substep

The cell runs as the main command runs it (06's `evaluate`: make the data if missing, label, train,
evaluate), in a fresh folder unless --data names one, with its parts timed where 06 calls them: the
source demos (datagen/mimicgen.make_sources), the generation (mimicgen.generate), the labels
(02's label), the training (05's train) and the rollouts (06's run_rollouts, in worker processes,
the trial goals included). Inside a rollout, which the workers do not report, a few rollouts of the
cell's checkpoint then run in this process, timing the trial goal, the env's steps, the agent's
acts and the rest (the plan's signals, the subgoal progress map). Prints the tables; with --markdown
writes them into the file between `<!-- cell_<task> -->` markers (`<!-- cell_<task>_python -->` with
`--lean python`: the same cell on the numpy substep, to run right after or before it). Asserts nothing.
"""
import argparse
import collections
import contextlib
import functools
import importlib
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("MUJOCO_GL", "egl")
import tasks  # noqa: E402
from common import artifacts  # noqa: E402
from datagen import mimicgen  # noqa: E402
from paper import table1  # noqa: E402 (into_markdown)

subgoals = importlib.import_module("02_subgoals")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")

class Clock:
    """Wall time by part, nested calls counted once: time a timed call spends inside another timed one is
    its own part's, not the outer's (the sources made inside `generate`, the expert's env steps inside a
    trial goal)."""

    def __init__(self):
        self.spent, self.stack = collections.OrderedDict(), []

    def wrap(self, part, fn, generator=False):
        def enter():
            self.stack.append(part)
            return time.perf_counter()

        def leave(t0):
            dt = time.perf_counter() - t0
            self.stack.pop()
            self.spent[part] = self.spent.get(part, 0.0) + dt
            if self.stack:                       # the enclosing part did not spend this
                self.spent[self.stack[-1]] = self.spent.get(self.stack[-1], 0.0) - dt

        @functools.wraps(fn)
        def run(*a, **k):
            t0 = enter()
            try:
                return fn(*a, **k)
            finally:
                leave(t0)

        @functools.wraps(fn)
        def run_gen(*a, **k):                    # a generator: timed while it runs, not while its consumer does
            it = fn(*a, **k)
            while True:
                t0 = enter()
                try:
                    item = next(it)
                except StopIteration:
                    return
                finally:
                    leave(t0)
                yield item
        return run_gen if generator else run


GOAL = "trial goal (the expert's run, its env steps included)"


def inside_rollouts(ckpt, task, n):
    """({part: seconds}, env steps) over n rollouts of `ckpt` in this process."""
    Env, _ = tasks.get(task)
    agent, env = evaluation.Agent(ckpt), Env(use_camera_obs=False)
    pm = evaluation.ProgressMap(agent) if agent.models["planner"] else None
    clock, goal, raw_step = Clock(), evaluation.trial_goal, env.step
    timed_step = clock.wrap("env steps (the agent's)", raw_step)
    env.step = lambda a: raw_step(a) if clock.stack[-1:] == [GOAL] else timed_step(a)   # the expert's: the goal's
    agent.act = clock.wrap("agent (planner + policy)", agent.act)
    evaluation.trial_goal = clock.wrap(GOAL, goal)
    rollout, steps = clock.wrap("the rest (plan signals, progress map)", evaluation.rollout), 0
    try:
        for i in range(n):
            steps += rollout(env, task, agent, 0, i, pm)["steps"]
    finally:
        evaluation.trial_goal = goal
    return clock.spent, steps


def markdown(task, policy, parts, inner, steps, n, machine, lean):
    total = sum(parts.values())
    path = "the compiled control step" if lean == "compiled" else "the numpy substep (today)"
    lines = [f"`{task}` state cell, policy {policy}, {path}, on {machine}: {total / 60:.1f} min in the timed parts.", "",
             "| part | wall time | share |", "|---|---|---|"]
    lines += [f"| {k} | {v:.0f} s | {v / total:.0%} |" for k, v in parts.items()]
    whole = sum(inner.values())
    lines += ["", f"Inside {n} rollouts run in one process ({steps} agent steps):", "", "| part | seconds | share |",
              "|---|---|---|"]
    lines += [f"| {k} | {v:.1f} | {v / whole:.0%} |" for k, v in inner.items()]
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="coffee")
    p.add_argument("--policy", default="pds-l1")
    p.add_argument("--data", default="", help="a folder that holds the cell's data already (default: a fresh one)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--inner", type=int, default=3, help="rollouts timed inside, in this process")
    p.add_argument("--tiny", action="store_true", help="4 demos, 20 steps, 2 rollouts: a smoke run")
    p.add_argument("--markdown", default="")
    p.add_argument("--lean", choices=("compiled", "python"), default="compiled",
                   help="the env's substep path, in this process and its workers: the compiled control step (the "
                        "default) or the numpy substep (\"today\"); the same numbers either way")
    a = p.parse_args()
    os.environ["PDS_LEAN"] = a.lean              # read by every env this cell makes, the workers' included
    clock = Clock()
    for owner, name, part in ((mimicgen, "make_sources", "source demos (the operator model)"),
                              (mimicgen, "generate", "generation (MimicGen)"),
                              (subgoals, "label", "labels (frames, VIP, definitions)"),
                              (training, "train", "training steps")):
        setattr(owner, name, clock.wrap(part, getattr(owner, name)))
    evaluation.run_rollouts = clock.wrap("rollouts (workers; trial goals included)", evaluation.run_rollouts, True)
    tiny = dict(demos=4, steps=20, seeds=1, rollouts=2, horizon=60) if a.tiny else {}
    with contextlib.ExitStack() as stack:
        root = a.data or stack.enter_context(tempfile.TemporaryDirectory())
        dataset = os.path.join(root, f"{a.task}.hdf5")
        args = evaluation.at_scale("course", task=a.task, policy=a.policy, workers=a.workers, dataset=dataset,
                                   run=os.path.join(root, "run"), results=os.path.join(root, "results"), **tiny)
        t0 = time.perf_counter()
        evaluation.evaluate(training.resolve(args))
        wall = time.perf_counter() - t0
        parts = collections.OrderedDict(clock.spent)
        parts["the rest (start-up, checks, records)"] = wall - sum(clock.spent.values())
        inner, steps = inside_rollouts(os.path.join(root, "run", "checkpoint.pt"), a.task, 1 if a.tiny else a.inner)
    machine = f"{artifacts.machine(1)['cpu']}, {os.cpu_count()} cores"
    text = markdown(a.task, a.policy, parts, inner, steps, 1 if a.tiny else a.inner, machine, a.lean)
    print(text)
    if a.markdown:
        try:
            mark = f"cell_{a.task}" + ("" if a.lean == "compiled" else f"_{a.lean}")
            table1.into_markdown(a.markdown, f"<!-- {mark} -->", text, end=f"<!-- /{mark} -->", flag="--markdown")
        except tasks.UserError as e:
            sys.exit(f"error: {e}")
        print(f"wrote {a.markdown}")


if __name__ == "__main__":
    main()
