"""Square (robosuite's NutAssemblySquare): put the square nut on the square peg.

The calibration task, not a Table I task (docs/mimicgen.md, "Calibrating the operator"). robosuite
ships it and people's demos of it are published (robomimic's proficient-human Square: 200 demos,
150.8 steps on average), so the teleoperator model's pace can be held against real people here.

robosuite's scene, as NutAssemblySquare builds it: its PegsArena (the 0.8 x 0.8 table with its top
at z = 0.82 and two fixed pegs; the square one, `peg1`, a 3.2 cm square post standing 13 cm above
the table at (0.23, 0.10)), its SquareNutObject (a square ring whose hole is 4.55 cm across, with a
handle along the nut's x axis, the handle site 5.4 cm from the ring's centre), its reset range (nut
x in [-0.115, -0.11], y in [0.11, 0.225] about the table's centre, any yaw, dropped from 6 cm as
robosuite's placement sampler does) and its success check (`NutAssembly._check_success`, called
here: the nut's centre within 3 cm of the peg's axis in x and y, less than 5 cm above the table, and
the hand more than about 4 cm from it). Horizon 400, MimicGen's Square_D0.

DEVIATION (from NutAssemblySquare): the round nut is not in the model. NutAssemblySquare builds it
and moves it out of the scene at every reset; nothing in the task touches it. The nut is named
`square_nut` (robosuite: `SquareNut`), after MimicGen's object_ref.
"""
import numpy as np
from robosuite.environments.manipulation.nut_assembly import NutAssembly
from robosuite.models.arenas import PegsArena
from robosuite.models.objects import SquareNutObject

from tasks.base import TABLE_SIZE, Expert, Step, TableTask, rotz, yaw_of

TABLE_Z = 0.82                               # NutAssembly's table_offset: its top 2 cm above our tasks'
NUT_X, NUT_Y = (-0.115, -0.11), (0.11, 0.225)   # NutAssemblySquare's UniformRandomSampler ranges
DROP = 0.02 + 0.05                           # its z_offset, less the nut's bottom site (5 cm below the ring)
NUT_HH = 0.01                                # the ring's half-thickness
HANDLE = 0.054                               # the handle site, along the nut's x axis from the ring's centre
PEG_TOP = 0.85 + 0.1                         # peg1's centre (PegsArena) + its half-height


class Square(TableTask):
    name = "Square_D0"
    key = "square"
    horizon_default = 400
    tracked = ("square_nut_main",)
    on_peg = NutAssembly.on_peg                # robosuite's test of a nut on its peg (what _check_success calls)

    def _arena(self):
        return PegsArena(table_full_size=TABLE_SIZE, table_friction=(1, 0.005, 0.0001), table_offset=(0, 0, TABLE_Z))

    def _build_objects(self):
        return {"square_nut": SquareNutObject(name="square_nut")}

    def _setup_references(self):
        super()._setup_references()
        # what robosuite's on_peg and _check_success read
        self.table_offset, self.single_object_mode = (0, 0, TABLE_Z), 2
        self.nuts = [self.objects["square_nut"]]
        self.obj_body_id = {"square_nut": self.sim.model.body_name2id("square_nut_main")}
        self.peg1_body_id = self.sim.model.body_name2id("peg1")
        self.objects_on_pegs = np.zeros(1)

    def _place_objects(self):
        x, y = self.rng.uniform(*NUT_X), self.rng.uniform(*NUT_Y)
        self.set_free_pose("square_nut", np.array([x, y, TABLE_Z + DROP]), self.rng.uniform(0, 2 * np.pi))

    def _check_success(self):
        return bool(NutAssembly._check_success(self))      # robosuite's own test, on this env's nut and peg

    def peg_pos(self):
        return self.body_pos("peg1")

    def nut_pos(self):
        return self.body_pos("square_nut_main")

    def handle_pos(self):
        return self.nut_pos() + self.body_mat("square_nut_main")[:, 0] * HANDLE

    def nut_yaw(self):
        return yaw_of(self.body_mat("square_nut_main"))

    def plan(self):
        return [
            Step("grasp the square nut by its handle", lambda e: e.grasped("square_nut"), "grasp"),
            Step("put the nut on the square peg", lambda e: e._check_success(), "place"),
        ]


def quarter(a):
    """The turn (rad) that brings yaw `a` to its nearest multiple of 90 degrees: the square hole's
    sides then run along the peg's."""
    return (np.round(a / (np.pi / 2)) * np.pi / 2) - a


def half_turn(a):
    """`a` wrapped to (-pi/2, pi/2]: two fingers look the same turned by 180 degrees."""
    return a - np.pi * np.round(a / np.pi)


class SquareExpert(Expert):
    """Grasp the handle with the fingers across it, lift the ring over the peg's top, turn it to
    the nearest quarter turn on the way, line its hole up with the peg on the nut's own position
    (feedback: it may have turned in the grasp), lower it down the peg and let go."""

    def script(self):
        env = self.env
        up = np.array([0, 0, 1.0])
        yaw = env.nut_yaw()
        R_grasp = rotz(half_turn(yaw) + self.rng.uniform(-0.05, 0.05)) @ self.R0   # fingers across the handle
        # 6 mm out from the handle site, the fingers clear the ring's wall; the pads 8 mm above the
        # handle's centre, their tips clear the table
        axis = lambda: env.body_mat("square_nut_main")[:, 0]
        yield from self.grasp(lambda: env.handle_pos() + axis() * 0.006 + up * 0.008, R_grasp, 0.07, "square nut")
        if not env.grasped("square_nut"):
            return
        clear = PEG_TOP + 0.03 + NUT_HH              # the ring's centre 3 cm over the peg's top

        def eef_for(nut_target):                     # the hand's target that puts the ring's centre there
            return env.eef_pos + (nut_target - env.nut_pos())

        def square_up():                             # the hand's turn about z that sets the ring's sides
            yaw = env.nut_yaw()                      # along the peg's (the ring may have turned in the grasp)
            return rotz(quarter(yaw)) @ env.eef_mat

        over = lambda h: eef_for(np.array([*env.peg_pos()[:2], h]))
        phases = [
            (lambda: env.eef_pos * [1, 1, 0] + [0, 0, clear + 0.01], R_grasp, dict(tol=0.02, phase="lift")),
            (lambda: over(clear), square_up, dict(tol=0.01, phase="carry")),
            (lambda: over(PEG_TOP + 0.012 + NUT_HH), square_up,
             dict(tol=0.002, rot_tol=0.03, vmax=0.4, fine=True, max_steps=60, phase="align")),
            (lambda: over(PEG_TOP - 0.015), square_up, dict(tol=0.004, vmax=0.4, fine=True, max_steps=40, phase="lower")),
        ]
        for target, R, kw in phases:
            yield from self.move(target, R, grip=1.0, **kw)
            if not env.grasped("square_nut"):
                return
        # let go with the ring 2.5 cm down the peg: it falls level to the table, the hand already away
        yield from self.hold(lambda: env.eef_pos, lambda: env.eef_mat, grip=-1.0, steps=8, fine=True)
        yield from self.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, clear], lambda: env.eef_mat, tol=0.02,
                             phase="rise")
