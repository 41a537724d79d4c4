"""The task registry: command-line name -> (env class, scripted expert class).

Names as in DESIGN.md section 1b. `make(name, **kw)` builds an env; `get(name)` gives
both classes. Importing this package imports robosuite but creates nothing.
"""
import importlib

# name -> (module, env class, expert class)
_REGISTRY = {
    "coffee": ("tasks.coffee", "Coffee", "CoffeeExpert"),
    "threading": ("tasks.needle_threading", "Threading", "ThreadingExpert"),
    "three_piece_assembly": ("tasks.three_piece_assembly", "ThreePieceAssembly", "ThreePieceAssemblyExpert"),
    "mug_cleanup": ("tasks.mug_cleanup", "MugCleanup", "MugCleanupExpert"),
    "hammer_cleanup": ("tasks.hammer_cleanup", "HammerCleanup", "HammerCleanupExpert"),
    "coffee_preparation": ("tasks.coffee_preparation", "CoffeePreparation", "CoffeePreparationExpert"),
    "kitchen": ("tasks.kitchen", "Kitchen", "KitchenExpert"),
    "push1": ("tasks.push", "Push1", "Push1Expert"),        # the paper's real-world pushing study (Sec. V-F)
    "push2": ("tasks.push", "Push2", "Push2Expert"),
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
    raise KeyError(f"unknown task {name!r}; choose one of: {', '.join(_REGISTRY)}")


def get(name):
    """(EnvClass, ExpertClass) for a task name; a clear error for an unknown one."""
    key = resolve(name)
    mod, env_cls, expert_cls = _REGISTRY[key]
    m = importlib.import_module(mod)
    return getattr(m, env_cls), getattr(m, expert_cls)


def make(name, **kwargs):
    env_cls, _ = get(name)
    return env_cls(**kwargs)
