"""The results store: one JSON record per task x obs x policy x scale x settings x seed (docs/evaluation.md).

A record's key hashes every setting that can change its outcome, the dataset's content hash among them, so
a rerun finds the records it already has and a check with other settings never replaces one. A record that
is truncated, damaged or hollow is moved aside and named, and its cell is redone by the next run.

Imports common/artifacts.py, common/cli.py; imported by 06_eval.py (and so by every chapter after it).
"""
import glob
import os

from common import artifacts, cli
from tasks import UserError

# Settings that came after records were committed: they join a record's key when set, so that the records made
# without them keep their keys (and a rerun reuses them)
LATER = {"at_step": 0, "goal_source": "expert"}


def record_key(args, dataset, **extra):
    """A cell's outcome-changing settings (05's configuration, rollouts, horizon, eta, latent, data, a kept
    checkpoint's step) and hash."""
    outcome = {k: v for k, v in cli.outcome(args, ("seeds",)).items() if not (k in LATER and v == LATER[k])}
    outcome = {**outcome, **extra, "dataset_fingerprint": artifacts.fingerprint(dataset)}
    return outcome, cli.digest(outcome)


def cell_path(results, task, obs, policy, scale, key, seed):
    """One record per cell, settings and seed: a different setting never replaces a record."""
    return os.path.join(results, "cells", f"{task}__{obs}__{policy}__{scale}__{key}__seed{seed}.json")


RECORD = ("task", "obs", "policy", "scale", "rollouts")   # what every record (06's, 07's, 08's) holds and tables read


def read_record(path):
    """A result record, or None if there is none; a truncated, damaged or hollow one (a field of RECORD
    missing, no rollouts, a rollout without its success) is moved aside and named in one line (a rerun of
    its cell redoes it)."""
    def reader(p):
        rec = artifacts.read_json(p)
        rollouts = rec.get("rollouts") if isinstance(rec, dict) else None
        if not (all(k in rec for k in RECORD) and isinstance(rec.get("outcome", {}), dict) and isinstance(rollouts, list)
                and rollouts and all(isinstance(r, dict) and "success" in r for r in rollouts)):
            raise ValueError("a field or the rollouts missing")
        return rec
    return artifacts.read(path, reader, "result record")


def check_results(results):
    """--results names a folder (made if missing), never a file: refused before any work."""
    if os.path.exists(results) and not os.path.isdir(results):
        raise UserError(f"--results {results} is a file; pass the results folder (the one holding cells/, e.g. results).")


def load_cells(results):
    """Every record; a corrupted one is named and moved aside (a rerun of its cell redoes it)."""
    check_results(results)
    return [read_record(p) for p in sorted(glob.glob(os.path.join(results, "cells", "*.json")))]
