"""common/raysweep.py: a sweep on Ray writes the records the local backend writes (2 cells, 20 training
steps, 2 rollouts), and names what to install when Ray is missing. Needs Ray
(requirements-ray.txt, which CI installs); skipped without it."""
import dataclasses
import importlib
import json
import os
import sys

import pytest

from common import artifacts
from tasks import UserError

evaluation = importlib.import_module("06_eval")


def records(results):
    """Every record under results/cells by file name, without the one field that may differ (its time)."""
    out = {}
    for name in sorted(os.listdir(os.path.join(results, "cells"))):
        if name.endswith(".json"):
            rec = artifacts.read_json(os.path.join(results, "cells", name))
            out[name] = {k: v for k, v in rec.items() if k != "wall_s"}
    return out


@pytest.mark.slow
def test_ray_backend_gives_the_local_backends_records(coffee_file, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    args = evaluation.at_scale("course", evaluation.Sweep, tasks="coffee", policies="time-1,pds-l1", seeds=1,
                               rollouts=2, workers=1, threads=1, steps=20, horizon=30, log_every=10,
                               dataset=coffee_file[0], results="res")
    for backend in ("local", "ray"):               # each in a folder of its own: its own runs/ and res/
        os.makedirs(tmp_path / backend)
        monkeypatch.chdir(tmp_path / backend)
        evaluation.sweep(dataclasses.replace(args, backend=backend))
    local, ray = records(str(tmp_path / "local" / "res")), records(str(tmp_path / "ray" / "res"))
    assert len(local) == 2 and sorted(local) == sorted(ray)
    for name in local:                             # the same config, checkpoint path and rollouts
        assert json.dumps(local[name], sort_keys=True) == json.dumps(ray[name], sort_keys=True), name
    for backend in ("local", "ray"):               # each trained its own checkpoints
        assert os.path.exists(tmp_path / backend / local[name]["checkpoint"])
    assert {r["policy"] for r in local.values()} == {"time-1", "pds-l1"}
    assert all(len(r["rollouts"]) == 2 and r["args"]["workers"] == 1 for r in local.values())


def test_unknown_backend_and_missing_ray_say_what_to_do(monkeypatch):
    args = evaluation.at_scale("course", evaluation.Sweep, tasks="coffee", policies="goal", backend="spark")
    with pytest.raises(UserError, match="unknown --backend 'spark'; choose local or ray"):
        evaluation.sweep(args)
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(UserError, match="pip install -r requirements-ray.txt"):
        importlib.import_module("common.raysweep").run([args], evaluation.cell_success)
