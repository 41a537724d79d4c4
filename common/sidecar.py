"""The subgoal labels' file: a sidecar HDF5 beside the dataset (data/coffee.subgoals.hdf5) that holds, per
definition and demo, the index of each step's subgoal (idx/<definition>/<demo>), the UVD subgoals and the
embeddings they were chosen on, and the fingerprint of what they were made from. 02_subgoals.py's `label`
writes it; training reads it (`load_labels`), and refuses labels of another dataset version.

Imports common/artifacts.py and tasks/ (UserError); imported by 02_subgoals.py (which re-exports it).
"""
import json
import os

import h5py
import numpy as np

from common import artifacts
from tasks import UserError


def sidecar_path(dataset):
    return os.path.splitext(dataset)[0] + ".subgoals.hdf5"


def sidecar_info(path):
    """(fingerprint, definitions present) of a sidecar, or None; a corrupted one is moved aside."""
    def reader(p):
        with h5py.File(p, "r") as f:
            return json.loads(f.attrs["fingerprint"]), list(f["idx"])
    return artifacts.read(path, reader, "subgoal sidecar")


def write_sidecar(path, fp, labels, extra):
    tmp = path + ".partial"
    artifacts.room_for(tmp, sum(np.asarray(x).nbytes for per_demo in [*labels.values(), extra["uvd_points"],
                                                                      extra["embedding"]] for x in per_demo.values()))
    with h5py.File(tmp, "w") as f:
        f.attrs["fingerprint"], f.attrs["embedder"] = json.dumps(fp), extra["embedder"]
        f.attrs["segments"], f.attrs["delta"] = extra["segments"], extra["delta"]   # as used (a rule's value)
        groups = [(f"idx/{c}", idx, np.int64) for c, idx in labels.items()]
        for group, per_demo, dtype in groups + [("uvd_subgoals", extra["uvd_points"], np.int64),
                                                ("embedding", extra["embedding"], np.float32)]:
            for n, x in per_demo.items():
                f.create_dataset(f"{group}/{n}", data=np.asarray(x, dtype))
    os.replace(tmp, path)
    rules = f", time-II K = {extra['segments']}, visual-II delta = {extra['delta']}" if extra["embedding"] else ""
    print(f"wrote {path} ({len(labels['goal'])} demos: {', '.join(labels)}; embedder {extra['embedder']}{rules})")


def load_labels(dataset, defs):
    """{demo: idx (T, len(defs))} for a list of single definitions, e.g. `parts(policy)`,
    from the sidecar (`label` writes it); column j is g_{defs[j]}."""
    path = sidecar_path(dataset)
    made = sidecar_info(path)
    if made is None:
        raise UserError(f"no subgoal labels at {path}; run `python 02_subgoals.py label {dataset}`.")
    if made[0]["dataset"] != artifacts.fingerprint(dataset):
        raise UserError(f"{path} was labelled from another version of {dataset}; run "
                             f"`python 02_subgoals.py label {dataset}` again (05_train.py relabels by itself).")
    if set(defs) - set(made[1]):
        raise UserError(f"{path} has no {', '.join(sorted(set(defs) - set(made[1])))} labels yet; run "
                             f"`python 02_subgoals.py label {dataset}` (05_train.py labels what a policy needs).")
    with h5py.File(path, "r") as f:
        return {n: np.stack([f[f"idx/{c}/{n}"][()] for c in defs], 1)
                if defs else np.zeros((len(f[f"idx/goal/{n}"]), 0), np.int64) for n in f["idx/goal"]}
