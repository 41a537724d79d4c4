"""MimicGen generation throughput against scripted collection, in env steps per second,
measured in the same run on the same machine (one process each, one after the other).

    python bench/generation_speed.py [--task coffee] [--episodes 10]

Prints each rate and their ratio; the target is generation >= 0.8x collection. Both record
the same things per step (obs, state, signals, datagen_info); generation adds the pose
transform and the target-pose -> action conversion. Each runs twice, on an env with the compiled
controller substep (the default) and on one with the numpy substep (`lean="python"`, "today"):
the same episodes, bit for bit, so the ratio is the substep's alone.
"""
import argparse
import importlib
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from datagen import mimicgen  # noqa: E402
import tasks  # noqa: E402

D = importlib.import_module("01_data")

if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="coffee")
    p.add_argument("--episodes", type=int, default=10)
    a = p.parse_args()
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        for lean in ("python", True):
            env = tasks.make(a.task, lean=lean)
            D.run_episode(a.task, 10_000, env=env)              # warm-up (numba's kernels load), untimed
            src = os.path.join(tmp, f"source_{lean}.hdf5")
            t0, steps, eps = time.time(), 0, []
            for i in range(a.episodes):                         # scripted collection, as `collect` runs it
                ep, env = D.run_episode(a.task, i, env=env)
                steps += len(ep["actions"])
                eps.append(ep)
            collect_rate = steps / (time.time() - t0)
            D.write_dataset(src, [e for e in eps if e["success"]], tasks.get(a.task)[0].env_args_static())
            sources = mimicgen.load_sources(src, a.task)
            t0, steps, ok = time.time(), 0, 0
            for i in range(a.episodes):                         # generation attempts from those demos
                ep = mimicgen.generate_episode(env, a.task, sources, [0, i, mimicgen.GEN_TAG])
                steps += len(ep["actions"])
                ok += ep["success"]
            rates[lean] = collect_rate, steps / (time.time() - t0)
            print(f"{a.task} ({'compiled' if lean is True else 'numpy'} substep): collection {collect_rate:.0f} env "
                  f"steps/s, generation {rates[lean][1]:.0f} env steps/s ({ok}/{a.episodes} succeeded); ratio "
                  f"{rates[lean][1] / collect_rate:.2f} (target >= 0.8)", flush=True)
    (c0, g0), (c1, g1) = rates["python"], rates[True]
    print(f"compiled substep: collection {c1 / c0:.2f}x today, generation {g1 / g0:.2f}x today")
