"""Each evaluation trial's goal, made as a demo is: the scripted expert's run from the trial's initial state, or
MimicGen's generation from it (06's --goal-source). Both are seeded by the trial (seed, i) and nothing else, and a
failed run is replaced by the next draw, so a trial's goal is reproducible whatever the worker count.
06_eval.py's `trial_goal` turns the successful run's last stored frame into the goal (docs/evaluation.md).

Imports 01_data.py (its episodes and layout) and datagen/mimicgen.py; imported by 06_eval.py.
"""
import importlib
import json
import os

import numpy as np

from common import artifacts
from datagen import mimicgen
from tasks import UserError

data = importlib.import_module("01_data")

SEED_TAG = 2026                                   # keeps evaluation draws apart from collection's
MAX_DRAWS = 20                                    # an expert failing this often in a row: a broken expert
GEN_DRAWS = 100                                   # generation fails more often (HammerCleanup: 3 in 4)


def trial_seed(seed, i, draw=0):
    """The seed of trial (seed, i)'s draw `draw`: its initial state and its expert run depend on nothing else."""
    return [seed, i, draw, SEED_TAG]


def initial_state(env, seed, i, draw=0):
    """Reset the env to trial (seed, i)'s initial state, draw `draw` (01's run_episode draws the same)."""
    env.rng = np.random.default_rng([*trial_seed(seed, i, draw), 0])
    return env.reset()


def first_success(runner, seed, i, episode, draws, who, check):
    """(draw, last stored state, last stored observation) of trial (seed, i)'s first draw d = 0, 1, ...
    whose episode(d) succeeds, run at the task's own horizon; if `draws` all fail, an error naming `who`
    failed and what to `check`."""
    horizon, runner.horizon = runner.horizon, type(runner).horizon_default   # the goal's run has the task's horizon
    try:
        for draw in range(draws):
            ep = episode(draw)
            if ep["success"]:
                return draw, ep["states"][-1], {k: v[-1] for k, v in ep["obs"].items()}
    finally:
        runner.horizon = horizon
    raise RuntimeError(f"{who} failed {draws} draws in a row for trial ({seed}, {i}); {check}.")


def expert_final(runner, task, seed, i):
    """(draw, last stored state, last stored observation) of the expert's first successful draw."""
    episode = lambda draw: data.run_episode(task, trial_seed(seed, i, draw), images=runner.use_camera_obs,
                                            camera_size=runner.camera_heights[0], env=runner)[0]
    return first_success(runner, seed, i, episode, MAX_DRAWS, "the scripted expert",
                         "check the task's expert with bench/expert_success.py")


def generated_final(runner, task, seed, i, gen):
    """(draw, last stored state, last stored observation) of the first successful MimicGen attempt from trial
    (seed, i)'s initial state, draw 0, 1, ...: the goal drawn the way the training demos were made.
    mimicgen.generate_episode seeds its scene as initial_state does, so each draw starts where its rollout
    will; its other draws (segment offsets, source choice, noise) come from the same trial seed."""
    sources, opts = gen
    episode = lambda draw: mimicgen.generate_episode(runner, task, sources, trial_seed(seed, i, draw),
                                                     images=runner.use_camera_obs, **opts)
    return first_success(runner, seed, i, episode, GEN_DRAWS, "MimicGen",
                         "check the task's generation with `python -m datagen.mimicgen`")


def generation_of(dataset, task):
    """The sources file and options a generated dataset was made with (its data.attrs['mimicgen'] record;
    the sources lie beside it, as `generate` puts them), checked by content."""
    with data.open_dataset(dataset) as f:
        made = f["data"].attrs.get("mimicgen")
    if made is None:
        raise UserError(f"--goal-source generated draws goals as {dataset}'s demos were generated, but that "
                        f"file was not generated here; pass --goal-source expert or a generated --dataset.")
    made = json.loads(made)
    source = os.path.join(os.path.dirname(os.path.abspath(dataset)), made["source"])
    if not os.path.exists(source) or artifacts.fingerprint(source) != made["source_fingerprint"]:
        raise UserError(f"{source}, the sources {dataset} was generated from, is missing or has changed; "
                        f"--goal-source generated needs them (or pass --goal-source expert).")
    return source, {k: made[k] for k in ("noise", "interpolation_steps", "selection", "per_subtask")}
