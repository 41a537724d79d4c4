"""Env stepping speed of each task next to robosuite's own Lift, measured in the same run.

    MUJOCO_GL=egl python bench/env_speed.py [--steps 300] [--image-steps 100] [--tasks coffee]

For each task: env steps/s replaying its scripted expert's actions (no images), the same
with both 84x84 cameras (this project's render path: shadows and reflections off), and
the raw `mj_step` ceiling of the same model (substeps/s / 25), and the task through robosuite's
own controller substeps (`lean=False`: tasks/lean_control.py off, the same numbers bitwise)
and through lean_control's plain numpy substep (`lean="python"`, the lean path before the compiled
control step: "today") beside the default, compiled one (`1.62x today`). References, same run:
robosuite Lift (Panda, OSC, 20 Hz, random actions) without images, and Lift with both
84x84 cameras through robosuite's default render path. Prints ratios; asserts nothing.
Targets: task >= 0.8x Lift; task with cameras >= 2x Lift's default camera path; the compiled
control step >= 1.5x the numpy substep on every task.

    python bench/env_speed.py --markdown docs/timings.md [--profile coffee]

also writes the steps/s table, and where a `--profile` task's env step spends its time (cProfile of
its expert's actions, grouped by part), into docs/timings.md between its `<!-- env_speed -->` markers.
"""
import argparse
import cProfile
import importlib
import os
import platform
import pstats
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import robosuite  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import tasks  # noqa: E402
from common import artifacts  # noqa: E402
from paper import table1  # noqa: E402 (into_markdown)

D = importlib.import_module("01_data")

# cProfile entries -> the part of an env step they belong to (tottime, so no time counts twice)
PARTS = (("the compiled control step: 24 substeps, MuJoCo's physics and the OSC arithmetic in one call",
          ("_control_kernel",)),
         ("MuJoCo from Python (the first substep's mj_step1, mj_forward after the substeps)",
          ("mj_step1", "mj_step2", "mj_forward")),
         ("the policy step through robosuite's controllers (the goal, the first substep's torques)",
          ("robots/", "controllers/", "control_utils", "opspace_matrices", "nullspace_torques", "orientation_error")),
         ("observables (robosuite's machinery and the object vector)", ("observables.py", "object_vector",
                                                                        "_update_observables", "_get_observations")))


def rate(env, actions, n, rounds=3):
    """Best of `rounds` runs of n env steps (steps/s; reset time excluded). The best run
    is the one least disturbed by other work on a shared machine."""
    return max(_rate(env, actions, n) for _ in range(rounds))


def paired(env_a, env_b, actions, n, pairs=6):
    """(best rate of env_a, best of env_b) over `pairs` alternating runs of each: a slow spell of a shared
    machine (its speed drifts by 2x over minutes) then falls on both paths alike, not on one path's block."""
    a = b = 0.0
    for _ in range(pairs):
        a, b = max(a, _rate(env_a, actions, n)), max(b, _rate(env_b, actions, n))
    return a, b


def _rate(env, actions, n):
    env.reset()
    for a in actions[:5]:
        env.step(a)  # warm-up (numba JIT in robosuite's controllers)
    total, done_steps, i = 0.0, 0, 0
    env.reset()
    while done_steps < n:
        t0 = time.perf_counter()
        _, _, done, _ = env.step(actions[i % len(actions)])
        total += time.perf_counter() - t0
        done_steps, i = done_steps + 1, i + 1
        if done:
            env.reset()
            i = 0
    return n / total


def mj_ceiling(model, n=5000):
    data = mujoco.MjData(model)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    return n / (time.perf_counter() - t0) / 25  # 25 substeps of 2 ms per 20 Hz env step


def profile(name, acts, steps=200):
    """{part: share of the env step's time} over `steps` steps of the default (compiled) path."""
    env = tasks.make(name, use_camera_obs=False)
    _rate(env, acts, 20)
    env.reset()
    pr = cProfile.Profile()
    pr.enable()
    for i in range(steps):
        if env.step(acts[i % len(acts)])[2]:
            env.reset()
    pr.disable()
    stats = pstats.Stats(pr).stats              # (file, line, function) -> (calls, ncalls, tottime, cumtime, callers)
    total = sum(v[2] for v in stats.values())
    shares = {label: 0.0 for label, _ in PARTS}
    for (path, _, fn), v in stats.items():
        label = next((lbl for lbl, keys in PARTS if any(k in fn or k in path for k in keys)), "the rest (Python around them)")
        shares[label] = shares.get(label, 0.0) + v[2] / total
    return shares


def markdown(rows, shares, task):
    """The tables docs/timings.md holds between its markers."""
    lines = [f"Machine: {artifacts.machine(1)['cpu']}, {os.cpu_count()} cores, Python {platform.python_version()}; "
             f"one process, best of 6 alternating runs of the compiled and numpy paths, best of 3 for the others.", "",
             "| task | compiled control step (steps/s) | numpy substep | compiled / numpy | robosuite's substeps | "
             "mj_step ceiling | share of the ceiling | with both cameras |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['task']} | {r['compiled']:.0f} | {r['numpy']:.0f} | {r['compiled'] / r['numpy']:.2f}x today | "
              f"{r['robosuite']:.0f} | {r['ceiling']:.0f} | {r['compiled'] / r['ceiling']:.2f} | {r['cameras']:.1f} |"
              for r in rows]
    if shares:
        lines += ["", f"Where {task}'s env step goes (cProfile, the compiled path, own time of each function):", "",
                  "| part | share of the step |", "|---|---|"]
        lines += [f"| {k} | {v:.0%} |" for k, v in sorted(shares.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines)


def lift(cameras):
    kw = dict(camera_names=["agentview", "robot0_eye_in_hand"], camera_heights=84, camera_widths=84) if cameras else {}
    return robosuite.make("Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=cameras,
                          use_camera_obs=cameras, control_freq=20, horizon=10_000, ignore_done=True,
                          hard_reset=False, **kw)


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--image-steps", type=int, default=60)
    p.add_argument("--tasks", nargs="*", default=tasks.names())
    p.add_argument("--markdown", default="", help="also write the tables into this file, between <!-- env_speed --> markers")
    p.add_argument("--profile", default="", help="a task whose env step to split by part (cProfile)")
    a = p.parse_args()
    rows = []
    rng = np.random.default_rng(0)
    rand = rng.uniform(-1, 1, (500, 7))
    lift_env = lift(False)
    lift_rate = rate(lift_env, rand, a.steps)
    lift_mj = mj_ceiling(lift_env.sim.model._model)
    lift_cam_env = lift(True)
    lift_cam = rate(lift_cam_env, rand, a.image_steps)
    print(f"{'robosuite Lift':22s} {lift_rate:7.1f} steps/s   cameras(default path) {lift_cam:6.1f}   "
          f"mj_step ceiling {lift_mj:7.0f}", flush=True)
    for name in a.tasks:
        ep, env = D.run_episode(name, 0)
        acts = ep["actions"]
        # Lift is re-measured right beside each task, with the same best-of-3, so a ratio
        # compares two measurements taken under the same load
        lift_rate = rate(lift_env, rand, a.steps)
        numpy_env = tasks.make(name, use_camera_obs=False, lean="python")
        r, today = paired(env, numpy_env, acts, a.steps)
        plain = rate(tasks.make(name, use_camera_obs=False, lean=False), acts, a.steps)
        ceil = mj_ceiling(env.sim.model._model)
        # robosuite's Lift does not re-bind its GL context before rendering: bind it here,
        # or its frames would go to the last-created context (and come back 15x "faster")
        lift_cam_env.sim._render_context_offscreen.gl_ctx.make_current()
        lift_cam = rate(lift_cam_env, rand, a.image_steps)
        cam_env = tasks.make(name, use_camera_obs=True, camera_size=84)
        cam = rate(cam_env, acts, a.image_steps)
        cam_env.close()
        print(f"{name:22s} {r:7.1f} steps/s ({r / lift_rate:4.2f}x Lift {lift_rate:5.1f})   cameras {cam:6.1f} "
              f"({cam / lift_cam:4.2f}x Lift default cameras {lift_cam:4.1f})   mj_step ceiling {ceil:7.0f} "
              f"({r / ceil:4.2f} of it)   robosuite's substeps {plain:6.1f} (lean {r / plain:4.2f}x)   "
              f"numpy substep {today:6.1f} (compiled {r / today:4.2f}x today)", flush=True)
        rows.append({"task": name, "compiled": r, "numpy": today, "robosuite": plain, "ceiling": ceil, "cameras": cam})
        if name == a.profile:
            shares = profile(name, acts)
            print("  " + "\n  ".join(f"{v:5.1%}  {k}" for k, v in sorted(shares.items(), key=lambda kv: -kv[1])))
    if a.markdown:
        table = markdown(rows, shares if a.profile in a.tasks else {}, a.profile)
        try:
            table1.into_markdown(a.markdown, "<!-- env_speed -->", table, end="<!-- /env_speed -->", flag="--markdown")
        except tasks.UserError as e:
            sys.exit(f"error: {e}")
        print(f"wrote {a.markdown}")
