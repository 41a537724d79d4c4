"""The three scales in one table: every size that differs between them, written once (docs/scales.md).

  course  a 2-core laptop. It is the command line's default and the default of the configurations that run
          a cell (05's, 06's and 08's Args). DEVIATION: smaller networks, fewer steps, demos and rollouts.
  lab     the course networks and evaluation with the paper's 1000 demos and four times the course's steps:
          the step up that lifted both HammerCleanup policies in docs/diagnosis.md (arm 4), by about one
          training run's spread; about three times a course cell's cost. DEVIATION, as the course's.
  paper   the paper's sizes (Sec. V; robomimic's where the paper defers to it). They are the defaults of the
          chapters' model configurations (03's planner, 04's policy), which are the paper's.

A chapter's field reads its default from here: `COURSE["steps"]` in 05, `PAPER["planner.hidden"]` in 03.
`at_scale(scale, cls)` is a configuration at any scale; the command line starts from it, so a flag still
overrides the scale's value. A dotted name is a field of a chapter's Args nested in 05's (`planner.hidden`).

Imports common/cli.py and tasks/ (UserError); imported by 03, 04, 05, 06 and 08.
"""
import dataclasses

from common import cli
from tasks import UserError

DEFAULT = "course"

TABLE = {
    # field                    course        lab           paper       the paper's value: where it comes from
    "demos":                   (100,         1000,         1000),      # Sec. V-A: MimicGen's 1000 per task
    "steps":                   (5_000,       20_000,       100_000),   # gradient steps (robomimic's scale)
    "batch":                   (64,          64,           100),       # state windows per step (robomimic)
    "lr":                      (1e-3,        1e-3,         1e-4),      # Adam (robomimic)
    "image_encoder":           ("frozen",    "frozen",     "joint"),   # Sec. IV-B: trained jointly; here: frozen VIP
    "planner.hidden":          ((256, 256),  (256, 256),   (300, 400)),  # the planner's MLPs (robomimic's VAE)
    "planner.gan_weight":      (0.0,         0.0,          1.0),       # Sec. IV-B's patch GAN (pix2pix's weight)
    "policy_net.hidden":       (256,         256,          400),       # LSTM width, state (robomimic BC-RNN)
    "policy_net.image_hidden": (400,         400,          1000),      # LSTM width, images (robomimic BC-RNN)
    "seeds":                   (3,           3,            5),         # Sec. V-D: 5 seeds of 100 rollouts
    "rollouts":                (20,          20,           100),
}
# The multi-task cell (08), on top: "evaluated in each environment over 300 rounds" (Sec. V-E): 3 x 100.
# DEVIATION: frozen features at every scale (08_multitask.py says why).
MULTITASK = {
    "seeds":                   (3,           3,            3),
    "rollouts":                (10,          10,           100),
    "image_encoder":           ("frozen",    "frozen",     "frozen"),
}
SCALES = ("course", "lab", "paper")
COURSE, LAB, PAPER = ({k: v[i] for k, v in TABLE.items()} for i in range(len(SCALES)))
MULTITASK_COURSE = {k: v[0] for k, v in MULTITASK.items()}


def nested(flat):
    """{"planner.hidden": x} -> {"planner": {"hidden": x}}, as cli.override takes it."""
    out = {}
    for name, v in flat.items():
        head, _, rest = name.partition(".")
        out[head] = {**out.get(head, {}), rest: v} if rest else v
    return out


def course(cls, prefix):
    """A chapter's Args (03's, 04's) with the course's values of the fields `prefix.*`: 05's nested default."""
    return cli.override(cls(), nested({k[len(prefix) + 1:]: v for k, v in COURSE.items() if k.startswith(prefix + ".")}))


def at_scale(scale, cls, **changes):
    """`cls` (05's Args or a dataclass extending it, as 06's and 08's) at a scale, then `changes`. A class
    with `scale_rows = MULTITASK` gets those rows on top."""
    if scale not in SCALES:
        raise UserError(f"unknown scale {scale!r}; choose one of: {', '.join(SCALES)}.")
    i, fields = SCALES.index(scale), {f.name for f in dataclasses.fields(cls)}
    rows = {**TABLE, **getattr(cls, "scale_rows", {})}
    column = {k: v[i] for k, v in rows.items() if k.split(".")[0] in fields}
    return cli.override(cls(), {**nested(column), "scale": scale, **changes})


def from_argv(cls, argv):
    """The command line's starting configuration: the scale its --scale names (course if none)."""
    return at_scale(cli.flag(argv, "--scale", DEFAULT), cls)
