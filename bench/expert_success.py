"""Scripted-expert success rate and mean demo length over seeded episodes, per task.

    python bench/expert_success.py --episodes 50 [--tasks coffee threading]

Episode i of a task uses seed (i, 0) for the env and (i, 1) for the expert, exactly as
`01_data.py collect --seed 0` draws them, so the numbers describe the collected data.
"""
import argparse
import importlib
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import tasks  # noqa: E402

D = importlib.import_module("01_data")

if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--tasks", nargs="*", default=tasks.names())
    a = p.parse_args()
    for name in a.tasks:
        env, ok, lengths, steps_in_order = None, [], [], []
        t0 = time.time()
        for i in range(a.episodes):
            ep, env = D.run_episode(name, i, env=env)
            ok.append(ep["success"])
            lengths.append(len(ep["actions"]))
            if ep["success"]:  # every plan step's predicate fires, in plan order; the last (success)
                *steps, last = env.plan()  # holds after the final action, in the state a demo does not store
                firsts = [int(np.argmax(ep["signals"][s.name])) if ep["signals"][s.name].any() else -1 for s in steps]
                steps_in_order.append(min(firsts, default=0) >= 0 and firsts == sorted(firsts) and last.done(env))
        print(f"{name:22s} success {np.mean(ok):.2f} ({sum(ok)}/{a.episodes})  mean length "
              f"{np.mean(lengths):.0f}  plan steps in order {np.mean(steps_in_order):.2f}  "
              f"({time.time() - t0:.0f} s)", flush=True)
