"""Threading (MimicGen D0): grasp the needle by its handle and thread it through the ring.

Horizon 400. A needle (a 12 cm shaft, half-size 0.005 x 0.06 x 0.005, on a ~4 cm cube
handle) and a fixed tripod: three tilted legs, a post, and a square ring with a 1.6 cm
hole in the tripod's y-z plane. D0: needle x in [-0.2, -0.05], y in [0.15, 0.25], yaw in
[-2pi/3, -pi/3]; tripod at (0, -0.15), yaw pi/2 (so the ring faces the world y axis).
Success (MimicGen): the shaft centre within 0.012 m of the ring centre.

(The file is not called threading.py so that it can never shadow Python's `threading`.)
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, TableTask, box, fixed_object, mjcf_object, rotz

HANDLE_H = 0.02                       # handle half-size (a ~4 cm cube)
SHAFT_HALF = (0.005, 0.06, 0.005)     # MimicGen needle shaft
HOLE_HALF = 0.008                     # 1.6 cm hole
BAR = 0.005                           # ring bar half-thickness
RING_Z = 0.13                         # ring centre above the table
SUCCESS_DIST = 0.012                  # MimicGen: shaft centre within 0.012 m of ring centre
TRIPOD_XY, TRIPOD_YAW = np.array([0.0, -0.15]), np.pi / 2
NEEDLE_X, NEEDLE_Y, NEEDLE_YAW = (-0.2, -0.05), (0.15, 0.25), (-2 * np.pi / 3, -np.pi / 3)

BLUE, WOOD, METAL = (0.2, 0.35, 0.8, 1), (0.55, 0.4, 0.25, 1), (0.7, 0.7, 0.75, 1)


def needle_xml():
    """Handle at the body origin; the shaft sticks out along the body's +y axis."""
    return (box("handle", (HANDLE_H, HANDLE_H, HANDLE_H), (0, 0, 0), BLUE, density="150",
                friction="1.5 0.005 0.0001", condim="4") + "\n" +
            f'<body name="shaft" pos="0 {HANDLE_H + SHAFT_HALF[1]} 0">'
            + box("shaft", SHAFT_HALF, (0, 0, 0), METAL, density="150") + "</body>")


def tripod_xml():
    """Tripod frame: ring in the y-z plane at height RING_Z (its normal is the frame's x)."""
    legs = []
    for i in range(3):
        a = 2 * np.pi * i / 3
        # a leg from the floor at radius 0.06 up to the post's foot, tilted inward
        legs.append(f'<geom name="leg{i}" type="capsule" fromto="{0.06 * np.cos(a)} {0.06 * np.sin(a)} 0.004 '
                    f'0 0 0.06" size="0.006" rgba="{WOOD[0]} {WOOD[1]} {WOOD[2]} 1" group="0"/>')
    r = HOLE_HALF + BAR  # bar centre offset from the ring centre
    ring = [
        box("ring_top", (0.004, r + BAR, BAR), (0, 0, RING_Z + r), WOOD),
        box("ring_bottom", (0.004, r + BAR, BAR), (0, 0, RING_Z - r), WOOD),
        box("ring_left", (0.004, BAR, HOLE_HALF), (0, -r, RING_Z), WOOD),
        box("ring_right", (0.004, BAR, HOLE_HALF), (0, r, RING_Z), WOOD),
    ]
    post = box("post", (0.006, 0.006, (RING_Z - r - BAR - 0.06) / 2),
               (0, 0, 0.06 + (RING_Z - r - BAR - 0.06) / 2), WOOD)
    return "\n".join(legs + [post] + ring + [f'<site name="ring_centre" pos="0 0 {RING_Z}" size="0.002" rgba="0 0 0 0"/>'])


class Threading(TableTask):
    name = "Threading_D0"
    key = "threading"
    horizon_default = 400
    tracked = ("needle_main", "tripod_main")

    def _build_objects(self):
        tripod = fixed_object("tripod", tripod_xml(), TRIPOD_XY, TRIPOD_YAW, bottom=0, top=RING_Z + 0.03, radius=0.07)
        needle = mjcf_object("needle", needle_xml(), bottom=-HANDLE_H, top=HANDLE_H, radius=0.1)
        return {"tripod": tripod, "needle": needle}

    def _place_objects(self):
        x, y = self.rng.uniform(*NEEDLE_X), self.rng.uniform(*NEEDLE_Y)
        yaw = self.rng.uniform(*NEEDLE_YAW)
        self.set_free_pose("needle", np.array([x, y, TABLE_TOP[2] + HANDLE_H + 0.001]), yaw)

    def ring_centre(self):
        return np.array(self.sim.data.site_xpos[self.sim.model.site_name2id("tripod_ring_centre")])

    def shaft_centre(self):
        return self.body_pos("needle_shaft")

    def shaft_dir(self):
        return self.body_mat("needle_main")[:, 1]

    def _check_success(self):
        return bool(np.linalg.norm(self.shaft_centre() - self.ring_centre()) < SUCCESS_DIST)

    def plan(self):
        return [
            Step("grasp the needle by its handle", lambda e: e.grasped("needle"), "grasp"),
            Step("thread the needle through the ring", lambda e: e._check_success(), "thread"),
        ]


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class ThreadingExpert(Expert):
    """Grasp the handle across the shaft axis, turn the shaft to point along -y at the ring,
    line the tip up with the hole, and push it through (all with feedback on the needle)."""

    def script(self):
        env = self.env
        up = np.array([0, 0, 1.0])
        u = env.shaft_dir()
        psi = np.arctan2(u[1], u[0]) - np.pi / 2            # needle yaw
        R_grasp = rotz(_wrap(psi + np.pi / 2) + self.rng.uniform(-0.1, 0.1)) @ self.R0
        handle = lambda: env.body_pos("needle_main")
        yield from self.move(lambda: handle() + up * 0.08, R_grasp, tol=0.01)
        yield from self.move(lambda: handle() + up * 0.002, R_grasp, tol=0.004, vmax=0.5, fine=True)
        yield from self.hold(lambda: handle() + up * 0.002, R_grasp, grip=1.0, steps=10)
        yield from self.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, env.ring_centre()[2] + 0.06],
                             R_grasp, grip=1.0, tol=0.02)

        def R_align():
            """Rotate the eef so the shaft turns onto the insertion direction -y (feedback)."""
            u = env.shaft_dir()
            err = _wrap(-np.pi / 2 - np.arctan2(u[1], u[0]))
            pitch = np.arcsin(np.clip(u[2], -1, 1))         # shaft sagging in the grasp
            axis = np.cross(u, [0, 0, 1.0])
            n = np.linalg.norm(axis)
            Rp = _axis_angle(axis / n, -pitch) if n > 1e-6 else np.eye(3)
            return rotz(err) @ Rp @ env.eef_mat

        def eef_for_shaft(c_target):
            return env.eef_pos + (c_target - env.shaft_centre())

        ring = env.ring_centre()
        ahead = lambda d: ring + np.array([0, d + SHAFT_HALF[1], 0])   # shaft centre d before the tip reaches the ring
        yield from self.move(lambda: eef_for_shaft(ahead(0.06) + up * 0.04), R_align, grip=1.0, tol=0.01,
                             rot_tol=0.05, phase="turn")
        yield from self.move(lambda: eef_for_shaft(ahead(0.025)), R_align, grip=1.0, tol=0.002,
                             rot_tol=0.03, vmax=0.4, fine=True, phase="line up")
        for d in (0.0, -0.03, -SHAFT_HALF[1]):
            yield from self.move(lambda: eef_for_shaft(ahead(d)), R_align, grip=1.0, tol=0.003,
                                 rot_tol=0.04, vmax=0.3, fine=True, max_steps=40, phase="push")
        yield from self.hold(lambda: eef_for_shaft(ring), R_align, grip=1.0, steps=5, fine=True)


def _axis_angle(axis, angle):
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
