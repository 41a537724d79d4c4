"""A contact sheet per task: one scripted-expert episode, agentview frames at the first
step, at each language-step boundary (the first step its predicate holds) and at the end.

    MUJOCO_GL=egl python -m tasks.contact_sheet --task kitchen       # -> data/sheets/kitchen.png
    MUJOCO_GL=egl python -m tasks.contact_sheet --all                # every task, ~1 min each

So a person can check that a scene is what its file claims and that the plan's
predicates fire where the sentences say.
"""
import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402


def episode_frames(name, seed=0, size=160):
    """Run the expert once; return [(caption, frame)] and whether it succeeded."""
    Env, Expert = tasks.get(name)
    env = Env(use_camera_obs=True, camera_size=size)
    env.rng = np.random.default_rng([seed, 0])
    obs = env.reset()
    expert = Expert(env, np.random.default_rng([seed, 1]))
    frames = [("start", obs["agentview_image"][::-1].copy())]  # flipped for display only
    pending = list(env.plan())
    success = False
    for t in range(env.horizon):
        a = expert.act()
        if a is None:
            break
        obs, _, done, info = env.step(a)
        while pending and pending[0].done(env):  # the plan's order: the next step first
            frames.append((f"t={t + 1}: {pending.pop(0).text}", obs["agentview_image"][::-1].copy()))
        success = bool(info["success"])
        if done:
            break
    frames.append((f"end t={t + 1} ({'success' if success else 'failure'})", obs["agentview_image"][::-1].copy()))
    env.close()
    return frames, success


def contact_sheet(name, out, seed=0):
    frames, success = episode_frames(name, seed)
    n = len(frames)
    cols = min(n, 5)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (caption, img) in zip(axes.flat, frames):
        ax.imshow(img)
        ax.set_title(caption, fontsize=8, wrap=True)
    fig.suptitle(f"{name} (seed {seed}): agentview at each language-step boundary", fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out, success


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="coffee")
    p.add_argument("--all", action="store_true", help="every registered task")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out-dir", default=os.path.join("data", "sheets"))
    a = p.parse_args()
    for name in (tasks.names() if a.all else [tasks.resolve(a.task)]):
        path, ok = contact_sheet(name, os.path.join(a.out_dir, f"{name}.png"), a.seed)
        print(f"wrote {path} ({'expert succeeded' if ok else 'expert FAILED'})")
