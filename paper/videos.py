"""Rollout videos (`06_eval.py --video N`): the agentview frame, the predicted subgoal(s)
beside it, and how far the task's language plan has got.

A state (or frozen-feature) policy's predicted subgoal is a vector; it is shown as the nearest training
demo frame, rendered by replaying that frame's stored state. An image policy's decoded
subgoal frames are shown as they come out of the planner's decoder.

Imports 01_data.py; imported by 06_eval.py, whose `write_videos` runs the rollouts and draws each frame here.
"""
import importlib
import os

import numpy as np
import torch
from PIL import Image, ImageDraw

data = importlib.import_module("01_data")


def plan_progress(env, n):
    """Language-plan steps done so far, latched in plan order (as subtask_term_signals'
    first firings): step n counts once its predicate has held, even if it later stops."""
    steps = env.plan()
    while n < len(steps) and steps[n].done(env):
        n += 1
    return n


def video_frame(env, obs, agent, t, n_done, size=168):
    """[agentview | predicted subgoal(s)], each panel labelled, and the plan's progress."""
    up = lambda im: np.asarray(Image.fromarray(im).resize((size, size), Image.NEAREST))
    panels, names = [up(np.ascontiguousarray(obs["agentview_image"][::-1]))], ["observation"]
    if agent.subgoal is not None and agent.image:
        panels += [up((sg[0][::-1] * 255).clip(0, 255).astype(np.uint8)) for sg in agent.subgoal[0].cpu().numpy()]
        names += [f"{p} subgoal (decoded)" for p in agent.parts]
    elif agent.subgoal is not None and getattr(agent, "render_subgoal", None):
        panels += [up(agent.render_subgoal(sg)) for sg in agent.subgoal[0]]
        names += [f"{p} subgoal (nearest demo)" for p in agent.parts]
    steps = env.plan()
    todo = steps[n_done].text if n_done < len(steps) else "all steps done"
    canvas = Image.new("RGB", (size * len(panels), size + 34), "white")
    canvas.paste(Image.fromarray(np.concatenate(panels, 1)), (0, 0))
    draw = ImageDraw.Draw(canvas)
    for k, name in enumerate(names):
        draw.text((4 + k * size, size + 18), name[:30], fill="gray")
    draw.text((4, size + 2), f"t={t}  plan {n_done}/{len(steps)} done; now: {todo}", fill="black")
    return np.asarray(canvas)


class SubgoalRenderer:
    """For state (and frozen-feature) policies: show a predicted subgoal vector as its nearest demo
    frame in the planner's space, rendered from that frame's stored state."""

    def __init__(self, agent, env_cls):
        demos = data.load_demos(agent.args.dataset, data.LOW_DIM_KEYS, "train")
        self.x = torch.as_tensor(np.concatenate(list(agent.demo_vectors().values())))
        self.states = np.concatenate([d["states"] for d in demos.values()])
        self.models = sum([[d["model_file"]] * len(d["actions"]) for d in demos.values()], [])
        self.env, self.model = env_cls(use_camera_obs=True), None

    def __call__(self, sg):
        k = int(torch.cdist(sg[None].cpu(), self.x).argmin())
        model = self.models[k] if self.models[k] != self.model else None
        self.model = self.models[k]
        return np.ascontiguousarray(data.reset_to(self.env, self.states[k], model)["agentview_image"][::-1])
