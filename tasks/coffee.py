"""Coffee (MimicGen D0): grasp the pod, insert it into the machine's pod holder, close the lid.

Horizon 400. The machine is fixed at (0, -0.1) on the table, yaw -pi/6; the pod starts at
x in [-0.13, -0.07], y in [0.17, 0.23]. The lid hinges about the machine's x axis, range
0..2pi/3, and resets open at 2pi/3. Success (MimicGen's `_check_success`): hinge angle
< 15 deg, pod centre within (holder inner r - pod r) of the holder axis in xy, pod bottom
above the holder floor and pod top below the lid.

Machine frame (origin on the table under the machine, y toward the holder):
a base plate, a tall body at the back, the pod holder (hollow cylinder with a floor)
on an arm in front of the body, and the lid on a hinge at the body's top front edge.
"""
import numpy as np

from tasks.base import (TABLE_TOP, Expert, Step, TableTask, box, cylinder, fixed_object, mjcf_object,
                        ring_of_boxes, rotz)

POD_R, POD_HH = 0.024, 0.023          # MimicGen pod: r ~0.024, half-height ~0.023
HOLDER_R_OUT, HOLDER_HH = 0.0295, 0.028
# DEVIATION: holder inner radius 0.026, not ~0.025: a 1 mm clearance jams the pod in a
# 24-segment polygonal wall; 2 mm keeps the insertion a precise one (success tol 2 mm).
HOLDER_R_IN = 0.026
HOLDER_XYZ = np.array([0.0, 0.06, 0.212])  # holder centre, machine frame (top at 0.24)
FLOOR_T = 0.003
HINGE_YZ = (-0.005, 0.245)
LID_HALF = (0.036, 0.05, 0.006)
TAB_HALF = (0.018, 0.014, 0.004)      # optional lift tab on the lid's front edge
LID_OPEN = 2 * np.pi / 3              # reset open at 2pi/3
LID_CLOSED_TOL = np.deg2rad(15)       # success: hinge angle < 15 deg
INSERT_Z_TOL = 0.02                   # MimicGen "insertion" metric: bottom within 2 cm of floor
MACHINE_XY, MACHINE_YAW = np.array([0.0, -0.1]), -np.pi / 6
POD_X, POD_Y = (-0.13, -0.07), (0.17, 0.23)

GREY, DARK, RED = (0.6, 0.6, 0.62, 1), (0.25, 0.25, 0.28, 1), (0.8, 0.15, 0.1, 1)


def machine_xml(base_front=0.11, lid_tab=False):
    """The coffee machine: fixed body with a hinged lid (primitive geometry).

    `base_front`: how far the base plate reaches in front (CoffeePreparation puts the mug
    there); `lid_tab`: a small tab on the lid's front edge for the gripper to lift it by.
    """
    hy, hz = HINGE_YZ
    hx, hyc, hzc = HOLDER_XYZ
    tab = box("lid_tab", TAB_HALF, (0, LID_HALF[1] + TAB_HALF[1], 0), RED, density="400") if lid_tab else ""
    return f"""
{box("base", (0.08, (0.11 + base_front) / 2, 0.01), (0, (base_front - 0.11) / 2, 0.01), DARK)}
{box("body", (0.06, 0.04, 0.12), (0, -0.06, 0.12), GREY)}
{box("arm", (0.02, 0.026, 0.01), (0, 0.005, hzc - HOLDER_HH + 0.01), GREY)}
<body name="holder" pos="{hx} {hyc} {hzc}">
  {ring_of_boxes("holder_wall", HOLDER_R_IN, HOLDER_R_OUT, HOLDER_HH, n=24, rgba=GREY)}
  {cylinder("holder_floor", HOLDER_R_OUT, FLOOR_T, (0, 0, -HOLDER_HH + FLOOR_T), GREY)}
</body>
<body name="lid" pos="0 {hy + LID_HALF[1]} {hz + LID_HALF[2]}">
  <joint name="hinge" type="hinge" axis="1 0 0" pos="0 {-LID_HALF[1]} {-LID_HALF[2]}"
         range="0 {LID_OPEN}" limited="true" damping="0.02" armature="0.001"/>
  {box("lid", LID_HALF, (0, 0, 0), RED, density="400")}
  {tab}
</body>"""


def pod_xml():
    return cylinder("pod", POD_R, POD_HH, rgba=(0.55, 0.35, 0.15, 1), density="300",
                    friction="1 0.005 0.0001", condim="4")


class Coffee(TableTask):
    name = "Coffee_D0"
    key = "coffee"
    horizon_default = 400
    tracked = ("coffee_pod_main", "coffee_machine_main", "coffee_machine_holder", "coffee_machine_lid")
    tracked_joints = ("coffee_machine_hinge",)  # 4 x 14 + 1 = 57 values, as MimicGen's Coffee

    def _build_objects(self):
        machine = fixed_object("coffee_machine", machine_xml(), MACHINE_XY, MACHINE_YAW, bottom=0, top=0.25,
                               radius=0.11)
        pod = mjcf_object("coffee_pod", pod_xml(), bottom=-POD_HH, top=POD_HH, radius=POD_R)
        return {"machine": machine, "pod": pod}

    def _place_objects(self):
        x, y = self.rng.uniform(*POD_X), self.rng.uniform(*POD_Y)  # D0 pod range
        self.set_free_pose("pod", np.array([x, y, TABLE_TOP[2] + POD_HH + 0.001]))
        self.sim.data.qpos[self.joint_qpos["coffee_machine_hinge"]] = LID_OPEN  # reset open

    # --- geometry queries ---------------------------------------------------------------
    def hinge_angle(self):
        return float(self.sim.data.qpos[self.joint_qpos["coffee_machine_hinge"]])

    def holder_pos(self):
        return self.body_pos("coffee_machine_holder")

    def pod_pos(self):
        return self.body_pos("coffee_pod_main")

    def pod_in_holder_xy(self):
        return np.linalg.norm(self.pod_pos()[:2] - self.holder_pos()[:2]) <= HOLDER_R_IN - POD_R

    def pod_inserted(self):
        """MimicGen's "insertion" metric: centred, and the pod's bottom within 2 cm above the
        holder's bottom (z_lim_low = holder z - holder half-height, as MimicGen writes it)."""
        low = self.holder_pos()[2] - HOLDER_HH
        bottom = self.pod_pos()[2] - POD_HH
        return self.pod_in_holder_xy() and low < bottom < low + INSERT_Z_TOL

    def _check_success(self):
        return self.coffee_done()

    def coffee_done(self):
        """Lid closed on a pod seated in the holder (MimicGen's Coffee criterion)."""
        floor = self.holder_pos()[2] - HOLDER_HH
        lid_bottom = self.body_pos("coffee_machine_lid")[2] - LID_HALF[2]
        pod = self.pod_pos()
        pod_ok = self.pod_in_holder_xy() and pod[2] - POD_HH > floor and pod[2] + POD_HH < lid_bottom
        return bool(self.hinge_angle() < LID_CLOSED_TOL and pod_ok)

    def plan(self):
        return [
            Step("grasp the coffee pod", lambda e: e.grasped("pod"), "grasp"),
            Step("insert the pod into the pod holder", lambda e: e.pod_inserted(), "insertion"),
            Step("close the lid of the coffee machine", lambda e: e.coffee_done(), "lid"),
        ]

    machine_xy, machine_yaw = MACHINE_XY, MACHINE_YAW

    def machine_frame(self, p):
        """Machine-frame point -> world."""
        return np.array([*self.machine_xy, TABLE_TOP[2]]) + rotz(self.machine_yaw) @ np.asarray(p)


def grasp_pod(expert, R):
    """Grasp the pod near its top (so the fingers clear the holder rim later)."""
    env = expert.env
    up = np.array([0, 0, 1.0])
    grasp = lambda: env.pod_pos() + up * (POD_HH - 0.012)
    yield from expert.grasp(grasp, R, 0.08, "pod", descend_fine=False)


def insert_pod(expert, R):
    """Carry the held pod over the holder, line it up with feedback on the pod itself
    (it may have slipped in the grasp), lower it part way in and let it drop."""
    env = expert.env
    rim = env.holder_pos()[2] + HOLDER_HH
    yield from expert.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, rim + 0.10], R, grip=1.0, tol=0.02)

    def over_holder(h):
        off = env.pod_pos() - env.eef_pos
        return np.array([*(env.holder_pos()[:2] - off[:2]), rim + h + POD_HH - off[2]])

    yield from expert.move(lambda: over_holder(0.03), R, grip=1.0, tol=0.006, phase="over")
    yield from expert.move(lambda: over_holder(0.01), R, grip=1.0, tol=0.0015, vmax=0.3,
                           max_steps=60, fine=True, phase="align")
    yield from expert.move(lambda: over_holder(-0.014), R, grip=1.0, tol=0.003, vmax=0.3,
                           max_steps=40, fine=True, phase="lower")
    yield from expert.hold(lambda: env.eef_pos, R, grip=-1.0, steps=8, fine=True)
    yield from expert.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, rim + 0.10], R, tol=0.02)


def close_lid(expert):
    """Come in behind the open lid, push it over the top, then press it down."""
    env = expert.env
    R_push = rotz(env.machine_yaw + np.pi / 2) @ expert.R0  # fingers across the lid
    hy, hz = HINGE_YZ
    behind = lambda dy, z: env.machine_frame([0, hy + dy, hz + z])
    yield from expert.move(behind(-0.11, 0.13), R_push, grip=1.0, tol=0.02, phase="behind lid")
    yield from expert.move(behind(-0.11, 0.055), R_push, grip=1.0, tol=0.01)
    yield from expert.move(behind(0.03, 0.055), R_push, grip=1.0, tol=0.01, vmax=0.5, phase="push lid")
    yield from expert.move(behind(0.03, 0.10), R_push, grip=1.0, tol=0.01)
    yield from expert.move(behind(LID_HALF[1] + 0.01, 0.10), R_push, grip=1.0, tol=0.01)
    for _ in range(30):
        if env.hinge_angle() < LID_CLOSED_TOL * 0.5:
            break
        expert.phase = "press lid"
        yield expert.servo(behind(LID_HALF[1] + 0.01, 0.02), R_push, grip=1.0, vmax=0.4)
    yield from expert.move(behind(LID_HALF[1], 0.10), R_push, grip=1.0, tol=0.02)


class CoffeeExpert(Expert):
    """Grasp the pod, insert it into the holder, push the lid shut."""

    def script(self):
        # fingers along the machine's x axis, so neither finger passes over the lid hinge
        R_grasp = rotz(self.env.machine_yaw + np.pi / 2 + self.rng.uniform(-0.3, 0.3)) @ self.R0
        yield from grasp_pod(self, R_grasp)
        yield from insert_pod(self, R_grasp)
        yield from close_lid(self)
