"""The task registry: command-line name -> (env class, scripted expert class).

Names as in docs/names.md. `make(name, **kw)` builds an env; `get(name)` gives both
classes. The package defines `UserError`, the one exception for a user's bad input, and keeps
robosuite's start-up chatter off the console (`quiet_robosuite`, before the task modules import robosuite).
"""
import logging
import os
import tempfile


class UserError(Exception):
    """Bad input from a user (unknown name, missing or malformed file, wrong shape): the
    message says what was wrong and what to do. Scripts print it as one line and exit 2;
    every other exception is a bug and keeps its traceback."""


ROBOSUITE_LOG = os.path.join(tempfile.gettempdir(), "pds_robosuite.log")


class _RobosuiteToFile(logging.Filter):
    """robosuite logs warnings at import (no private macro file, no robosuite_models, no mink)
    and an INFO line per env; every spawned worker repeats them. Below ERROR they go to
    ROBOSUITE_LOG instead of the console, unless PDS_VERBOSE=1 (the scripts' --verbose)."""

    def filter(self, record):
        if record.levelno >= logging.ERROR or os.environ.get("PDS_VERBOSE") == "1":
            return True
        with open(ROBOSUITE_LOG, "a") as f:
            f.write(f"[{os.getpid()}] {record.levelname} {record.getMessage()}\n")
        return False


def quiet_robosuite():
    """Install the filter on robosuite's logger; it must run before robosuite is imported,
    which is why this package (imported before any task module) does it."""
    logger = logging.getLogger("robosuite_logs")   # robosuite.utils.log_utils' logger name
    if not any(isinstance(f, _RobosuiteToFile) for f in logger.filters):
        logger.addFilter(_RobosuiteToFile())


quiet_robosuite()

from tasks.coffee import Coffee, CoffeeExpert  # noqa: E402 (robosuite is imported here, after its filter)
from tasks.coffee_preparation import CoffeePreparation, CoffeePreparationExpert  # noqa: E402
from tasks.hammer_cleanup import HammerCleanup, HammerCleanupExpert  # noqa: E402
from tasks.kitchen import Kitchen, KitchenExpert  # noqa: E402
from tasks.mug_cleanup import MugCleanup, MugCleanupExpert  # noqa: E402
from tasks.needle_threading import Threading, ThreadingExpert  # noqa: E402
from tasks.push import Push1, Push1Expert, Push2, Push2Expert  # noqa: E402
from tasks.square import Square, SquareExpert  # noqa: E402
from tasks.three_piece_assembly import ThreePieceAssembly, ThreePieceAssemblyExpert  # noqa: E402

# name -> (env class, expert class)
_REGISTRY = {
    "coffee": (Coffee, CoffeeExpert),
    "threading": (Threading, ThreadingExpert),
    "three_piece_assembly": (ThreePieceAssembly, ThreePieceAssemblyExpert),
    "mug_cleanup": (MugCleanup, MugCleanupExpert),
    "hammer_cleanup": (HammerCleanup, HammerCleanupExpert),
    "coffee_preparation": (CoffeePreparation, CoffeePreparationExpert),
    "kitchen": (Kitchen, KitchenExpert),
    "square": (Square, SquareExpert),   # robosuite's NutAssemblySquare: the operator's calibration
    "push1": (Push1, Push1Expert),      # the paper's real-world pushing study (Sec. V-F)
    "push2": (Push2, Push2Expert),
}


def names():
    return list(_REGISTRY)


def _squash(s):
    s = s.lower().replace("_", "").replace("-", "")
    return s[:-2] if s.endswith("d0") else s


def resolve(name):
    """Our name for a task given ours or MimicGen's env name (`Coffee_D0` -> `coffee`)."""
    for key in _REGISTRY:
        if _squash(key) == _squash(name):
            return key
    raise UserError(f"unknown task {name!r}; choose one of: {', '.join(_REGISTRY)}.")


def get(name):
    """(EnvClass, ExpertClass) for a task name; a clear error for an unknown one."""
    return _REGISTRY[resolve(name)]


def make(name, **kwargs):
    env_cls, _ = get(name)
    return env_cls(**kwargs)
