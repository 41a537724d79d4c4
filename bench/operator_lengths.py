"""The teleoperator model's source demos on every task, fixed against calibrated, beside the scripted
expert: how many attempts finish within the task's horizon, and how long the finished ones are.

    python bench/operator_lengths.py [--attempts 12] [--tasks coffee kitchen]

Attempt i of a task uses the seeds of source demo i (teleop.collect_sources: (0, i, SOURCE_TAG)), so
the numbers describe the source files each operator would make. Nothing here is fitted: the pace was
fitted on Square alone (`python -m datagen.teleop calibrate`). Writes results/calibration/operator_lengths.json.
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from common import artifacts  # noqa: E402
import tasks  # noqa: E402
from datagen import teleop  # noqa: E402

SEVEN = ("coffee", "threading", "three_piece_assembly", "mug_cleanup", "hammer_cleanup", "kitchen",
         "coffee_preparation")


def summary(ok, good, attempts, horizon):
    """None for the length where no attempt finished."""
    m = float(np.mean(good)) if good else None
    return {"finished": ok, "attempts": attempts, "length": m, "std": float(np.std(good)) if good else None,
            "horizon_fraction": m / horizon if good else None}


def cell(r):
    if r["length"] is None:
        return f"{r['finished']}/{r['attempts']}"
    return f"{r['finished']}/{r['attempts']} {r['length']:.0f} +- {r['std']:.0f} ({r['horizon_fraction']:.2f})"


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--attempts", type=int, default=12)
    p.add_argument("--tasks", nargs="*", default=["square", *SEVEN])
    p.add_argument("--out", default="results/calibration/operator_lengths.json")
    a = p.parse_args()
    out = artifacts.read_json(a.out) if os.path.exists(a.out) else {}
    drivers = {"scripted expert": None, **{name: teleop.driven_by(op) for name, op in teleop.OPERATORS.items()}}
    for task in a.tasks:
        horizon, row, env, t0 = tasks.get(task)[0].horizon_default, {}, None, time.time()
        for name, drive in drivers.items():
            # the expert alone with 01's collection noise; driven by an operator, the hand's drift replaces it
            seeds = [[0, i, teleop.SOURCE_TAG] for i in range(a.attempts)]
            ok, good, env = teleop.finished_lengths(task, seeds, drive, 0.05 if drive is None else 0.0, env)
            row[name] = summary(ok, good, a.attempts, horizon)
        out[task] = {"horizon": horizon, **row}
        artifacts.write_json(a.out, out)
        print(f"{task:22s} horizon {horizon}  " + "  ".join(f"{n}: {cell(r)}" for n, r in row.items())
              + f"  ({time.time() - t0:.0f} s)", flush=True)
