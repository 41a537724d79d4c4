"""Table I's sweep on Ray: every cell (train, then evaluate) is one Ray task.

`python 06_eval.py sweep --backend ray` runs the cells that `06_eval.py sweep` runs one
after another, as Ray tasks, each with its own CPU count: max(--workers, --threads), the
rollout processes it starts and the torch threads it trains with (and one GPU with
`--device cuda`). A cell is 06's `evaluate` unchanged, called in a Ray worker that imports
the chapters from this checkout and runs in the sweep's working directory, so it reads and
writes the same data/, runs/ and results/, and its records are the local backend's (the same
config, checkpoint and rollouts; only the wall-clock time differs). The results store makes a
sweep resumable either way: a cell whose records exist is skipped, a cell that failed is
redone by the next run of the same sweep.

Without --address this starts a local Ray instance (`ray.init()`); with it, it connects to a
running cluster. On a cluster every node needs this checkout at the same path and a shared
file system under it (data/, runs/ and results/ are files: docs/scales.md, "Table I on a
cluster"). Ray is optional (`pip install -r requirements-ray.txt`); nothing else imports it.

Imported by 06_eval.py, which hands it the cells and the function that runs one; imports only tasks/
(and Ray, when it runs).
"""
import os
import pickle
import sys

from tqdm import tqdm

from tasks import UserError


def resources(cell):
    """What one cell holds while it runs: CPUs for its rollout processes or its training threads."""
    return {"num_cpus": max(cell.workers, cell.threads, 1), "num_gpus": 1 if cell.device.startswith("cuda") else 0}


def _cell(code, cwd, pickled):
    """One cell, in a Ray worker: `run_cell(cell)` (06's cell_success: evaluate, then the success mean and
    std), run from the driver's working directory `cwd` with the chapters imported from `code`. Both come
    pickled, by name: their module (06_eval) imports only once `code` is on the path."""
    os.chdir(cwd)
    sys.path.insert(0, code) if code not in sys.path else None
    os.environ["PYTHONPATH"] = os.pathsep.join([code] + [p for p in [os.environ.get("PYTHONPATH")] if p])  # its rollout processes
    run_cell, cell = pickle.loads(pickled)
    return run_cell(cell)


def run(cells, run_cell, address=""):
    """Run 06's cells (their --workers and --threads already resolved where the sweep started, by
    06's `resolve_counts`: inside a Ray worker 0 would mean the task's CPUs) as Ray tasks; prints
    each cell's success as it finishes, and names any that failed (their records are not written:
    rerun the same sweep to redo them)."""
    try:
        import ray
    except ImportError:
        raise UserError("--backend ray needs Ray: `pip install -r requirements-ray.txt` (or use --backend local).")
    code, cwd = os.path.dirname(os.path.dirname(os.path.abspath(__file__))), os.path.abspath(os.getcwd())   # the checkout
    env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "TQDM_DISABLE": "1"}           # many cells' bars would interleave: one bar over the cells instead
    local = {} if address else {"include_dashboard": False, "object_store_memory": 256 * 2 ** 20}
    ray.init(address=address or None, runtime_env={"env_vars": env}, logging_level="warning", **local)
    # _cell travels by value: a Ray worker starts outside this checkout, so it could not import this module
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        task = ray.remote(_cell)
        pending = {task.options(**resources(c)).remote(code, cwd, pickle.dumps((run_cell, c))): c for c in cells}
        bar, failed = tqdm(total=len(cells), desc="sweep (ray)", unit="cell"), []
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            c = pending.pop(ref)
            try:
                mean, std = ray.get(ref)
                bar.write(f"{c.policy}  {c.task}  {c.obs}  success {mean:.2f} +- {std:.2f}")
            except ray.exceptions.RayTaskError as e:
                failed.append(f"{c.task}/{c.policy}: {str(e.cause).splitlines()[0] if e.cause else e}")
                bar.write(f"{c.policy}  {c.task}  {c.obs}  FAILED ({failed[-1]})")
            bar.update()
        bar.close()
    finally:
        ray.shutdown()
    if failed:
        raise UserError(f"{len(failed)} of {len(cells)} cells failed ({'; '.join(failed)}); the other cells' records "
                        f"are kept: fix the cause and rerun the same sweep to redo only these.")
