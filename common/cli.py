"""The command line every chapter shares: tyro over its dataclass of arguments (CleanRL's
convention: a field is a flag, its docstring line the --help), sub-commands, and the
boundary checks.

- `run(main, commands)`: parse, check, call `main(args)`. A `UserError` (bad input) prints
  one line on stderr and exits 2, and so does an OSError the user fixes by choosing a path
  (`os_error`: a name too long, a file in a folder's place, a full disk); any other exception
  is a bug and keeps its traceback.
- The number types: `Count` (an int >= 1), `Natural` (an int >= 0), `Positive` and
  `NonNegative` floats, `Sizes` (layer sizes, each >= 1). A field declared with one is
  checked where it comes in from the user, with a sentence naming the flag.
- `--device cuda` on a machine without CUDA is refused in one line.
- Nested configurations: `override` (a nested dataclasses.replace), `from_dict` (back from a
  checkpoint's dict), `outcome` (the fields that can change a result, for keys and checks),
  `digest` (their short hash), `narrow` (one configuration class from another).

Imports tasks/ (its UserError) and common/artifacts.py (no_space); imported by 01_data.py and later chapters.
"""
import dataclasses
import errno
import hashlib
import inspect
import json
import os
import sys
import typing
from typing import Annotated

import torch
import tyro

from common import artifacts
from tasks import UserError


class AtLeast:
    """Annotation marker: the number (or each number of a tuple) is >= lo, or > lo if strict."""

    def __init__(self, lo, strict=False):
        self.lo, self.strict = lo, strict

    def ok(self, v):
        return v > self.lo if self.strict else v >= self.lo

    def __repr__(self):
        return f"{'above' if self.strict else 'at least'} {self.lo}"


Count = Annotated[int, AtLeast(1)]
Natural = Annotated[int, AtLeast(0)]
Positive = Annotated[float, AtLeast(0, strict=True)]
NonNegative = Annotated[float, AtLeast(0)]
Sizes = Annotated[tuple[int, ...], AtLeast(1)]
DatasetPath = Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="DATASET")]   # a command's first word


def check_numbers(args, prefix="--"):
    """Every marked field of a (nested) dataclass is in range, or one sentence names the flag."""
    for name, hint in typing.get_type_hints(type(args), include_extras=True).items():
        value, marks = getattr(args, name), getattr(hint, "__metadata__", ())
        if dataclasses.is_dataclass(value):
            folded = tyro.conf.OmitArgPrefixes in marks          # 02's `label --n`, not `--subgoals.n`
            check_numbers(value, prefix if folded else f"{prefix}{name.replace('_', '-')}.")
            continue
        for mark in (m for m in marks if isinstance(m, AtLeast)):
            values = value if isinstance(value, (tuple, list)) else [value]
            if not values or not all(mark.ok(v) for v in values):
                raise UserError(f"{prefix}{name.replace('_', '-')} must be {mark} (got {value}).")


def override(cfg, changes):
    """dataclasses.replace, into nested dataclasses: override(a, {"planner": {"modes": 5}})."""
    return dataclasses.replace(cfg, **{k: override(getattr(cfg, k), v) if isinstance(v, dict) else v
                                       for k, v in changes.items()})


def from_dict(cls, d):
    """A (nested) configuration back from its dataclasses.asdict form, as a checkpoint keeps it."""
    return cls(**{f.name: from_dict(f.type, d[f.name]) if dataclasses.is_dataclass(f.type) else d[f.name]
                  for f in dataclasses.fields(cls) if f.name in d})


def outcome(args, drop=()):
    """The fields of a (nested) configuration that can change a result, flattened to dotted
    names: everything but paths, resumption, logging, workers, device and testing aids, and
    the demos to make and how (the dataset's content hash, kept beside, stands for the data),
    and, for a state run, the image settings."""
    skip = {"dataset", "demos", "demos_from", "run", "resume", "ckpt_every", "keep_every", "log_every", "workers",
            "device",
            "results", "video", "overwrite", "data_dir", *drop}
    if getattr(args, "obs", None) == "state":
        skip.add("image_encoder")      # how frames are encoded is no part of a state run (05's --image-encoder)
    if getattr(args, "image_encoder", "bc") != "bc" or getattr(args, "obs", None) == "state":
        skip.add("bc")                 # the BC-pretrained encoder's settings (encoders/bc_encoder.py) matter to it only
    out = {}
    for k, v in dataclasses.asdict(args).items():
        if k not in skip:
            out.update({f"{k}.{k2}": v2 for k2, v2 in v.items() if k2 not in skip} if isinstance(v, dict) else {k: v})
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def digest(settings, n=8):
    """A short, stable hash of a dict of settings (run folder variants, record keys)."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:n]


def narrow(cls, args, **changes):
    """The fields of `cls` taken from `args` (a dataclass extending it, or one it extends), then `changes`."""
    return cls(**{**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}, **changes})


def check_device(args):
    device = getattr(args, "device", "cpu")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UserError(f"--device {device} asked for, but this machine has no CUDA device; use --device cpu.")


def flag(argv, name, default):
    """The value of `name` on a raw command line (`--x v` or `--x=v`, the last one wins), before
    tyro parses it: 05 picks its starting configuration by --scale."""
    words = [a.split("=", 1)[1] if a.startswith(name + "=") else argv[i + 1] for i, a in enumerate(argv)
             if a.startswith(name + "=") or (a == name and i + 1 < len(argv))]
    return words[-1] if words else default


def run(main, commands, default=None, defaults=None, argv=None):
    """`commands`: a chapter's dataclass, or {word: dataclass}, the first word picking one
    (else `default`). `defaults(cls, argv)` may give the instance the flags override (05's
    scales); `--verbose` lets robosuite's log through."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--verbose" in argv:
        argv.remove("--verbose")
        os.environ["PDS_VERBOSE"] = "1"                   # read by tasks' log filter, in workers too
    commands, default = (commands, default) if isinstance(commands, dict) else ({None: commands}, None)
    word = argv.pop(0) if argv and argv[0] in commands else default
    script = os.path.basename(sys.argv[0])
    about = inspect.cleandoc(commands[word].__doc__ or "") + "\n\n--verbose: robosuite's start-up log on the console too"
    if word:
        about += f"\n\ncommands: {' | '.join(commands)} (default {default}; `{script} WORD --help` for each)"
    try:
        cls = commands[word]
        args = tyro.cli(cls, args=argv, default=defaults(cls, argv) if defaults else None,
                        prog=f"{script} {word}" if word else script, description=about)
        check_numbers(args)
        check_device(args)
        return main(args)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except OSError as e:                  # a path the system refuses: the user's to change, in one line
        line = os_error(e)
        if line is None:
            raise
        print(f"error: {line}", file=sys.stderr)
        sys.exit(2)


# What to do about a path the operating system refuses (a name too long, a file where a folder should be,
# a full disk, no permission); other OS errors keep their traceback.
OS_ADVICE = {errno.ENAMETOOLONG: "pass a shorter --run, --out or --results name",
             errno.ENOTDIR: "a file stands where a folder is needed; pass a folder's path, or move the file",
             errno.EISDIR: "a folder stands where a file is needed; pass a file's path",
             errno.EEXIST: "a file stands where a folder is needed; pass a folder's path, or move the file",
             errno.ENOSPC: "free space and rerun (finished work is kept and resumed)",
             errno.EDQUOT: "free space and rerun (finished work is kept and resumed)",
             errno.EACCES: "pass a path you can write to",
             errno.EROFS: "pass a path you can write to"}


def os_error(e):
    """One line for an OSError a user can fix by choosing another path, or None."""
    if artifacts.no_space(e):
        e = OSError(errno.ENOSPC, "No space left on device", getattr(e, "filename", None))
    advice = OS_ADVICE.get(e.errno)
    if advice is None:
        return None
    where = f" ({e.filename[:80]}{'...' if len(e.filename) > 80 else ''})" if isinstance(e.filename, str) else ""
    return f"{e.strerror or e}{where}; {advice}."
