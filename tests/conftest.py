import importlib
import os
import sys
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
# trial goals (common/trial_goals.py) go to a folder of the test session's own, not the repository's data/
os.environ.setdefault("PDS_GOALS", tempfile.mkdtemp(prefix="pds_goals_"))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def data():
    return importlib.import_module("01_data")


@pytest.fixture(scope="session")
def coffee_file(data, tmp_path_factory):
    """Two real Coffee demos from the scripted expert (seeds 0 and 1)."""
    eps = [data.run_episode("coffee", s)[0] for s in (0, 1)]
    import tasks
    Env, _ = tasks.get("coffee")
    path = str(tmp_path_factory.mktemp("data") / "coffee.hdf5")
    data.write_dataset(path, eps, Env.env_args_static(), valid_frac=0.5)
    return path, eps
