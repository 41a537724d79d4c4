"""HammerCleanup (MimicGen D0): open the drawer, put the hammer in it, close the drawer.

Horizon 500. A hammer (a 5 cm handle of radius 0.012, MimicGen's handle_length
0.045-0.05, and a head) and the short drawer of
MugCleanup at world (0, 0.30). D0: hammer x in [0.10, 0.18], y in [-0.20, -0.13] as
offsets from a table centre at x = -0.2, yaw in [-0.1, 0.1]. Success (MimicGen): the
hammer inside the drawer (its z in a band just above the drawer bottom, y > 0.22) and
the slide > -0.01.
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, TableTask, box, mjcf_object, rotz, yaw_of
from tasks.drawer import DrawerQueries, close_drawer, make_cabinet, open_drawer
from tasks.mug_cleanup import CABINET_XY, CABINET_YAW

PULL = 0.12   # the hammer needs only a strip of the drawer; the open drawer's handle then
              # stays clear of the hand reaching for the hammer

HANDLE_R, HANDLE_HL = 0.012, 0.025             # handle half-width (MimicGen radius 0.012), half-length
HEAD_HALF = (0.015, 0.028, 0.012)
TABLE_CENTRE_X = -0.2                          # MimicGen's hammer ranges are offsets from here
HAMMER_X, HAMMER_Y, HAMMER_YAW = (0.10, 0.18), (-0.20, -0.13), (-0.1, 0.1)
IN_DRAWER_Y = 0.22                             # MimicGen: hammer y > 0.22 ...
IN_DRAWER_DZ = 0.03                            # ... and z within a band above the drawer bottom
STEEL, WOOD = (0.5, 0.5, 0.55, 1), (0.6, 0.45, 0.25, 1)


def hammer_xml():
    """Origin at the handle's centre, handle along the body's x, head at +x."""
    return "\n".join([
        # a square handle (robosuite's HammerObject handle_shape "box"): the finger pads get
        # face contact, so the hammer cannot pivot in the grasp
        box("handle", (HANDLE_HL, HANDLE_R, HANDLE_R), (0, 0, 0), WOOD, density="400",
            friction="1.5 0.05 0.0001", condim="4"),
        box("head", HEAD_HALF, (HANDLE_HL + HEAD_HALF[0], 0, 0), STEEL, density="600"),
    ])


class HammerCleanup(DrawerQueries, TableTask):
    name = "HammerCleanup_D0"
    key = "hammer_cleanup"
    horizon_default = 500
    tracked = ("hammer_main", "cabinet_drawer")
    tracked_joints = ("cabinet_slide",)

    def _build_objects(self):
        return {"cabinet": make_cabinet("cabinet", CABINET_XY, CABINET_YAW),
                "hammer": mjcf_object("hammer", hammer_xml(), bottom=-HANDLE_R, top=HANDLE_R, radius=0.09)}

    def _place_objects(self):
        x = TABLE_CENTRE_X + self.rng.uniform(*HAMMER_X)
        y, yaw = self.rng.uniform(*HAMMER_Y), self.rng.uniform(*HAMMER_YAW)
        self.set_free_pose("hammer", np.array([x, y, TABLE_TOP[2] + HANDLE_R + 0.001]), yaw)
        self.sim.data.qpos[self.joint_qpos["cabinet_slide"]] = 0.0

    def hammer_in_drawer(self):
        p = self.body_pos("hammer_main")
        dz = p[2] - self.drawer_bottom_pos()[2]
        return bool(0 < dz < IN_DRAWER_DZ and p[1] > IN_DRAWER_Y)

    def hammer_on_drawer_bottom(self):
        return self.touching(self.geom_ids("hammer"), self.drawer_bottom_geoms())

    def _check_success(self):
        return bool(self.drawer_closed() and self.hammer_in_drawer())

    def plan(self):
        return [
            Step("open the drawer", lambda e: e.opened(0.1), "open"),
            Step("grasp the hammer by its handle", lambda e: e.grasped("hammer"), "grasp"),
            Step("put the hammer in the drawer",
                 lambda e: e.hammer_on_drawer_bottom() and not e.grasped("hammer"), "place"),
            Step("close the drawer", lambda e: e._check_success(), "close"),
        ]


class HammerCleanupExpert(Expert):
    """Open the drawer part way; grasp the handle next to the head (near the centre of mass),
    lay the hammer as it lies in the strip of drawer outside the cabinet; close the drawer."""

    def script(self):
        env = self.env
        up = np.array([0, 0, 1.0])
        R_handle = rotz(self.rng.uniform(-0.1, 0.1)) @ self.R0
        yield from open_drawer(self, R_handle, PULL)
        psi = yaw_of(env.body_mat("hammer_main"))
        R = rotz(psi + self.rng.uniform(-0.05, 0.05)) @ self.R0  # fingers across the handle
        axis = lambda: env.body_mat("hammer_main")[:, 0]
        # mid-handle: the ~2 cm finger pads stay clear of the wider head even with noise;
        # 1 cm up so the fingertips clear the table
        grip_at = lambda: env.body_pos("hammer_main") + axis() * 0.003 + up * 0.01
        yield from self.grasp(grip_at, R, 0.07, "hammer")
        # centre of the strip between the open drawer's front wall and the cabinet front;
        # the hammer's extent is centred 1.5 cm from its origin toward the head
        # (along the opening direction from the drawer centre: front wall at 0.09, cabinet
        # front at 0.11 - PULL)
        strip = 0.5 * (0.09 + 0.11 - PULL)
        spot = lambda: env.drawer_bottom_pos() + env.open_dir() * strip - axis() * 0.015
        yield from self.place("hammer", spot, HANDLE_R, lift_z=TABLE_TOP[2] + 0.2)
        yield from close_drawer(self, R_handle)
