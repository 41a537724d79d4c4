"""A training run's checkpoint and its guards: written atomically as state_dicts and plain dicts (so that
`weights_only` loading reads it), read back checked, kept along the way (--keep-every), and the loss guard
that stops a run at a NaN or exploding term, naming it. 05_train.py's loop calls them.

Imports common/artifacts.py and tasks/ (UserError); imported by 05_train.py (which re-exports them).
"""
import dataclasses
import os

import numpy as np
import torch

from common import artifacts
from tasks import UserError


class TrainingError(UserError):
    """A run that cannot go on (the message says why, what is kept and what to do)."""


def save_checkpoint(path, models, opts, args, dims, stats, env_args, step, rng):
    """State_dicts and plain dicts (weights_only loads), atomically; 06's `Agent` rebuilds the nets from `args`."""
    ckpt = {"step": step, "args": dataclasses.asdict(args), "dims": dims, "env_args": env_args,
            "dataset_fingerprint": artifacts.fingerprint(args.dataset),
            "stats": {k: {"mean": v["mean"].tolist(), "std": v["std"].tolist()} for k, v in stats.items()},
            "models": {k: m.state_dict() for k, m in models.items() if m is not None},
            "opts": {k: o.state_dict() for k, o in opts.items()},
            "rng": {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state()}}
    artifacts.torch_save(path, ckpt)


def kept_path(run, step):
    """Where --keep-every keeps the run's checkpoint of `step`."""
    return os.path.join(run, f"checkpoint_{step}.pt")


def load_checkpoint(path, device="cpu"):
    """A checkpoint, checked; a corrupted or outdated one is moved aside and named."""
    ckpt = artifacts.read(path, lambda p: torch.load(p, map_location=device, weights_only=True), "checkpoint")
    if ckpt is None:
        raise UserError(f"no checkpoint at {path}; train one with `python 05_train.py` (see --help).")
    if "dataset_fingerprint" not in ckpt:
        raise UserError(f"{path} was written by an older version of 05_train.py: moved aside to "
                        f"{artifacts.set_aside(path, 'outdated')}; rerun to retrain.")
    ckpt["stats"] = {k: {"mean": np.array(v["mean"]), "std": np.array(v["std"])} for k, v in ckpt["stats"].items()}
    return ckpt


def check_terms(terms, step, ckpt_path, limit=1e6):
    """The loss terms as floats; a NaN or exploding one stops the run, naming the term and the step (the last
    checkpoint is good)."""
    terms = {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in terms.items()}
    for name, v in terms.items():
        if not np.isfinite(v) or abs(v) > limit:
            kept = f"the last good checkpoint {ckpt_path} is kept" if os.path.exists(ckpt_path) else "no checkpoint was written yet"
            raise TrainingError(f"loss term '{name}' is {v:.3g} at step {step}; {kept}; "
                                f"lower --lr (or --planner.beta) and rerun with --resume.")
    return terms


def crash_if_asked(step, env="PDS_TEST_CRASH_AT"):
    """Tests only: the process dies abruptly, with no clean-up, when step `$PDS_TEST_CRASH_AT` starts."""
    if os.environ.get(env) and step == int(os.environ[env]):
        os._exit(137)
