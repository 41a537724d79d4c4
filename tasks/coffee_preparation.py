"""CoffeePreparation (MimicGen D0): mug onto the machine, lid up, pod out of the drawer and
into the holder, lid down.

Horizon 800. The coffee machine of Coffee (lid reset closed), a mug, and a long drawer
(cabinet ~0.24 x 0.3 x 0.13, slide along y) holding the pod. Steps: grasp the mug; place
it on the machine base; open the lid; open the drawer; grasp the pod; insert it into the
holder; close the lid. Success (MimicGen): the Coffee criterion, and the mug upright and
touching the machine base. D0: drawer fixed at (0.15, -0.35), yaw pi; machine fixed at
(-0.15, -0.25), yaw -pi/6; mug x in [0.05, 0.20], y in [0.05, 0.25]; pod x in
[-0.03, 0.03], y in [-0.05, 0.03] in the drawer bottom's frame.
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, fixed_object, mjcf_object, rotz, yaw_of
from tasks.coffee import (HINGE_YZ, LID_HALF, POD_HH, TAB_HALF, Coffee, close_lid, insert_pod,
                          grasp_pod, machine_xml, pod_xml)
from tasks.drawer import DrawerQueries, make_cabinet, open_drawer
from tasks.mug_cleanup import MUG_HH, mug_xml, rim_grasp, upright

# DEVIATION: MimicGen D0 fixes the machine at (-0.15, -0.25). There, placing the mug on
# its base and lifting its lid happen so close to the Panda's base that the wrist sits on
# its joint-6 limit and the OSC expert cannot follow the lid's arc; the machine moves
# 5 cm away from the robot and 5 cm toward the table centre (its mug spot clear of the
# opening drawer).
MACHINE_XY, MACHINE_YAW = np.array([-0.10, -0.20]), -np.pi / 6
CABINET_XY, CABINET_YAW = np.array([0.15, -0.35]), np.pi
MUG_X, MUG_Y, MUG_YAW = (0.05, 0.20), (0.05, 0.25), (0.0, 2 * np.pi)
POD_X, POD_Y = (-0.03, 0.03), (-0.05, 0.03)   # drawer-bottom frame
BASE_FRONT = 0.22     # the machine's base plate reaches 22 cm in front: the mug goes there
MUG_SPOT_Y = 0.165    # machine-frame y of the mug on the base (in front of the holder)
# the long drawer is 3 cm wider inside than the short one, so fingers along x clear its
# side walls wherever the pod is sampled
LONG_DRAWER = dict(half=(0.12, 0.15, 0.065), bottom_half=(0.095, 0.125, 0.008), travel=0.26)
PULL = 0.25           # far enough that the hand over the pod is clear of the cabinet top
HOME = TABLE_TOP + np.array([-0.05, -0.05, 0.35])


class CoffeePreparation(DrawerQueries, Coffee):
    name = "CoffeePreparation_D0"
    key = "coffee_preparation"
    horizon_default = 800
    machine_xy, machine_yaw = MACHINE_XY, MACHINE_YAW
    tracked = ("coffee_pod_main", "coffee_machine_main", "coffee_machine_holder", "coffee_machine_lid",
               "mug_main", "cabinet_drawer")
    tracked_joints = ("coffee_machine_hinge", "cabinet_slide")

    def _build_objects(self):
        machine = fixed_object("coffee_machine", machine_xml(base_front=BASE_FRONT, lid_tab=True), MACHINE_XY,
                               MACHINE_YAW, bottom=0, top=0.25, radius=0.2)
        return {"machine": machine,
                "cabinet": make_cabinet("cabinet", CABINET_XY, CABINET_YAW, **LONG_DRAWER),
                "pod": mjcf_object("coffee_pod", pod_xml(), bottom=-POD_HH, top=POD_HH, radius=0.024),
                "mug": mjcf_object("mug", mug_xml(), bottom=-MUG_HH, top=MUG_HH, radius=0.032)}

    def _place_objects(self):
        self.sim.data.qpos[self.joint_qpos["cabinet_slide"]] = 0.0
        self.sim.data.qpos[self.joint_qpos["coffee_machine_hinge"]] = 0.0   # lid reset closed
        self.sim.forward()
        x, y, yaw = self.rng.uniform(*MUG_X), self.rng.uniform(*MUG_Y), self.rng.uniform(*MUG_YAW)
        self.set_free_pose("mug", np.array([x, y, TABLE_TOP[2] + MUG_HH + 0.001]), yaw)
        # the pod: sampled in the (closed) drawer bottom's frame
        px, py = self.rng.uniform(*POD_X), self.rng.uniform(*POD_Y)
        R = self.body_mat("cabinet_main")
        pod = self.drawer_bottom_pos() + R @ np.array([px, py, 0]) + [0, 0, POD_HH + 0.001]
        self.set_free_pose("pod", pod)

    def mug_on_base(self):
        base = {self.sim.model.geom_name2id("coffee_machine_base")}
        return upright(self.body_mat("mug_main")) and self.touching(self.geom_ids("mug"), base)

    def _check_success(self):
        return bool(self.coffee_done() and self.mug_on_base())

    def plan(self):
        return [
            Step("grasp the mug", lambda e: e.grasped("mug"), "grasp_mug"),
            Step("place the mug on the coffee machine base",
                 lambda e: e.mug_on_base() and not e.grasped("mug"), "place_mug"),
            Step("open the lid of the coffee machine", lambda e: e.hinge_angle() > np.pi / 2, "open_lid"),
            Step("open the drawer", lambda e: e.opened(0.15), "open_drawer"),
            Step("grasp the coffee pod", lambda e: e.grasped("pod"), "grasp_pod"),
            Step("insert the pod into the pod holder", lambda e: e.pod_inserted(), "insert_pod"),
            Step("close the lid of the coffee machine", lambda e: e._check_success(), "close_lid"),
        ]


def open_lid(expert):
    """Pinch the lid's tab across the hinge axis (it pivots between the fingertips) and
    carry it along its circle past the vertical; gravity takes the lid to its 2pi/3 stop."""
    env = expert.env
    hy, hz = HINGE_YZ
    r = LID_HALF[1] * 2 + TAB_HALF[1]          # hinge -> tab centre
    R = rotz(env.machine_yaw + np.pi / 2) @ expert.R0   # fingers along the machine x (the hinge axis)
    c = LID_HALF[2]                            # the tab sits at the lid's mid-thickness
    tab = lambda a: env.machine_frame([0, hy + r * np.cos(a) - c * np.sin(a), hz + r * np.sin(a) + c * np.cos(a)])
    up = np.array([0, 0, 1.0])
    yield from expert.approach(lambda: tab(0.0), R, 0.06, phase="reach lid tab")
    yield from expert.move(lambda: tab(0.0) + up * 0.004, R, tol=0.004, vmax=0.4, fine=True)
    yield from expert.hold(lambda: tab(0.0) + up * 0.004, R, grip=1.0, steps=8, fine=True)
    for a in np.linspace(0.15, 1.85, 12):      # lift along the arc, a little ahead of the lid
        yield from expert.move(lambda a=a: tab(a), R, grip=1.0, tol=0.012, vmax=0.5, max_steps=20,
                               phase="lift lid")
    yield from expert.hold(lambda: env.eef_pos, R, grip=-1.0, steps=6)
    yield from expert.move(env.eef_pos + up * 0.06, R, tol=0.02, phase="clear lid")


class CoffeePreparationExpert(Expert):
    def script(self):
        env = self.env
        mug_yaw = yaw_of(env.body_mat("mug_main"))
        yield from rim_grasp(self, "mug", mug_yaw)
        spot = lambda: env.machine_frame([0, MUG_SPOT_Y, 0.02])
        yield from self.place("mug", spot, MUG_HH, lift_z=TABLE_TOP[2] + 0.2)
        # back to a relaxed pose high over the table: placing the mug this close to the robot
        # leaves the wrist near its joint limit, where the lid's arc cannot be followed
        yield from self.move(HOME, self.R0, tol=0.03, phase="home")
        yield from open_lid(self)
        yield from self.move(HOME, self.R0, tol=0.03, phase="home")
        R_handle = rotz(self.rng.uniform(-0.1, 0.1)) @ self.R0   # fingers along the pull (world y)
        yield from open_drawer(self, R_handle, PULL)
        # fingers along the machine's x, as the insertion needs them (no turn while holding
        # the pod, which could tilt it in the grasp); the hand stays clear of the cabinet top
        R_pod = rotz(env.machine_yaw + np.pi / 2 + self.rng.uniform(-0.1, 0.1)) @ self.R0
        yield from grasp_pod(self, R_pod)
        yield from insert_pod(self, R_pod)
        yield from close_lid(self)
