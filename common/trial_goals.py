"""Trial goals, computed once per task and shared by every cell that evaluates on it.

An evaluation trial (seed, i) has one goal: the scripted expert's last stored frame from the
trial's initial state, the next draw while the expert fails (06_eval.trial_goal). It depends on
the task, the trial and the code that runs the expert, and on nothing a cell trains. So the ten
policies of a Table I row, and their sample-latent twins, all need the same 60 goals. Recomputing
them costs an expert episode per rollout, about 30% of a Coffee cell's evaluation and more on the
long tasks.

`Store(task)` keeps, per trial, the draw, the goal's flattened MuJoCo state and its low-dim
observation. Each trial is one small .npz file under `data/goals/<task>/<code>/` (or under
`$PDS_GOALS`), written atomically, so worker processes and parallel sweeps can share the folder.
`<code>` is a hash of everything the expert's run depends on: the task files, 01's episode runner
and replay, 06's trial seeding, and the robosuite and mujoco versions. An edit to any of them
starts a new folder, never a stale goal. A hit gives the same goal bitwise:
- without cameras, the stored observation itself;
- with cameras, the stored state rendered in the rollout's env, which is 06's unrendered-expert
  path (tests/test_eval.py).

Imports numpy, robosuite and mujoco; imported by 06_eval.py.
"""
import glob
import hashlib
import inspect
import os

import mujoco
import numpy as np
import robosuite

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))   # the checkout


def code_digest(functions, constants, files=()):
    """A short hash of the code and versions a result depends on: every task file, the given files
    (relative to the checkout), the given functions' and classes' source, the constants,
    robosuite's and mujoco's versions."""
    h = hashlib.sha256(f"robosuite {robosuite.__version__} mujoco {mujoco.__version__} {constants!r}".encode())
    for path in sorted(glob.glob(os.path.join(ROOT, "tasks", "*.py"))) + [os.path.join(ROOT, f) for f in files]:
        with open(path, "rb") as f:
            h.update(f.read())
    for fn in functions:
        h.update(inspect.getsource(fn).encode())
    return h.hexdigest()[:12]


class Store:
    """The goals of one task's trials, as files: get(seed, i) -> (draw, state, obs) or None; put(...)."""

    def __init__(self, task, digest, root=None):
        root = root or os.environ.get("PDS_GOALS") or os.path.join(ROOT, "data", "goals")
        self.dir = os.path.join(root, task, digest)

    def _path(self, seed, i):
        return os.path.join(self.dir, f"seed{seed}_trial{i}.npz")

    def get(self, seed, i):
        path = self._path(seed, i)
        if not os.path.exists(path):
            return None
        try:
            with np.load(path) as z:
                obs = {k[4:]: z[k] for k in z.files if k.startswith("obs/")}
                return int(z["draw"]), z["state"], obs
        except (OSError, ValueError, KeyError):   # a damaged file is recomputed, never trusted
            return None

    def put(self, seed, i, draw, state, obs):
        os.makedirs(self.dir, exist_ok=True)
        path = self._path(seed, i)
        tmp = f"{path}.{os.getpid()}.partial"
        with open(tmp, "wb") as f:
            np.savez(f, draw=np.int64(draw), state=np.asarray(state), **{f"obs/{k}": np.asarray(v) for k, v in obs.items()})
        os.replace(tmp, path)                     # atomic: a reader sees the whole file or none
