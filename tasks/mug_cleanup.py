"""MugCleanup (MimicGen D0): open the drawer, put the mug in it, close the drawer.

Horizon 500. A mug (~6.4 cm tall, with a handle) and a short drawer fixed at (0, 0.3):
cabinet ~0.24 x 0.23 x 0.13, drawer bottom half-size ~0.08 x 0.09 x 0.008, a slide along
y, negative is open, reset closed. D0: mug x in [-0.15, 0.15], y in [-0.25, -0.10], yaw
in [0, 2pi]. Success (MimicGen): slide > -0.01, mug upright (1 - R[2,2] < 1e-3) and
touching the drawer bottom.
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, TableTask, box, cylinder, mjcf_object, ring_of_boxes, rotz, yaw_of
from tasks.drawer import DrawerQueries, close_drawer, make_cabinet, open_drawer

MUG_R_OUT, MUG_R_IN, MUG_HH = 0.032, 0.027, 0.032   # ~6.4 cm tall
UPRIGHT_TOL = 1e-3                                  # MimicGen: 1 - R[2,2] < 1e-3
MUG_X, MUG_Y, MUG_YAW = (-0.15, 0.15), (-0.25, -0.10), (0.0, 2 * np.pi)
CABINET_XY, CABINET_YAW = np.array([0.0, 0.3]), 0.0
PULL = 0.17                                         # how far the expert opens the drawer
WHITE = (0.9, 0.88, 0.82, 1)


def mug_xml(rgba=WHITE):
    """Origin at the mug's centre; the handle sticks out along the body's +x."""
    wall_hh = MUG_HH - 0.003
    handle_x = MUG_R_OUT + 0.011
    return "\n".join([
        cylinder("bottom", MUG_R_OUT, 0.003, (0, 0, -MUG_HH + 0.003), rgba, density="400"),
        ring_of_boxes("wall", MUG_R_IN, MUG_R_OUT, wall_hh, n=16, z=0.003, rgba=rgba, density="400",
                      friction="1.2 0.005 0.0001", condim="4"),
        box("handle_top", (0.008, 0.004, 0.003), (MUG_R_OUT + 0.005, 0, 0.016), rgba, density="400"),
        box("handle_bottom", (0.008, 0.004, 0.003), (MUG_R_OUT + 0.005, 0, -0.014), rgba, density="400"),
        box("handle_side", (0.003, 0.004, 0.018), (handle_x, 0, 0.001), rgba, density="400"),
    ])


def upright(R):
    return 1 - R[2, 2] < UPRIGHT_TOL


class MugCleanup(DrawerQueries, TableTask):
    name = "MugCleanup_D0"
    key = "mug_cleanup"
    horizon_default = 500
    tracked = ("mug_main", "cabinet_drawer")
    tracked_joints = ("cabinet_slide",)

    def _build_objects(self):
        return {"cabinet": make_cabinet("cabinet", CABINET_XY, CABINET_YAW),
                "mug": mjcf_object("mug", mug_xml(), bottom=-MUG_HH, top=MUG_HH, radius=MUG_R_OUT)}

    def _place_objects(self):
        x, y, yaw = self.rng.uniform(*MUG_X), self.rng.uniform(*MUG_Y), self.rng.uniform(*MUG_YAW)
        self.set_free_pose("mug", np.array([x, y, TABLE_TOP[2] + MUG_HH + 0.001]), yaw)
        self.sim.data.qpos[self.joint_qpos["cabinet_slide"]] = 0.0  # reset closed

    def mug_in_drawer(self):
        return upright(self.body_mat("mug_main")) and self.touching(self.geom_ids("mug"), self.drawer_bottom_geoms())

    def _check_success(self):
        return bool(self.drawer_closed() and self.mug_in_drawer())

    def plan(self):
        return [
            Step("open the drawer", lambda e: e.opened(0.12), "open"),
            Step("grasp the mug", lambda e: e.grasped("mug"), "grasp"),
            Step("put the mug in the drawer", lambda e: e.mug_in_drawer() and not e.grasped("mug"), "place"),
            Step("close the drawer", lambda e: e._check_success(), "close"),
        ]


def rim_grasp(expert, key, yaw_of_handle):
    """Grasp a mug by its rim on the x side away from its handle (fingers along world x,
    one inside the mug and one outside). Yields actions; returns the grasp orientation."""
    env = expert.env
    h = yaw_of_handle
    alpha = 0.0 if abs(np.angle(np.exp(1j * h))) > np.pi / 2 else np.pi  # the side away from the handle
    R = rotz(np.pi / 2 + expert.rng.uniform(-0.1, 0.1)) @ expert.R0
    r_mid = (MUG_R_IN + MUG_R_OUT) / 2
    rim = lambda: env.body_pos(f"{key}_main") + [r_mid * np.cos(alpha), r_mid * np.sin(alpha), MUG_HH - 0.012]
    yield from expert.grasp(rim, R, 0.07, "mug")
    return R


class MugCleanupExpert(Expert):
    def script(self):
        env = self.env
        R_handle = rotz(self.rng.uniform(-0.1, 0.1)) @ self.R0   # fingers along the pull direction
        yield from open_drawer(self, R_handle, PULL)
        mug_yaw = yaw_of(env.body_mat("mug_main"))
        yield from rim_grasp(self, "mug", mug_yaw)
        yield from self.place("mug", lambda: env.drawer_bottom_pos(), MUG_HH, lift_z=TABLE_TOP[2] + 0.22)
        yield from close_drawer(self, R_handle)
