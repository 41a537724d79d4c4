"""Push1 / Push2: the paper's real-world non-prehensile pushing study (Sec. V-F, Fig. 5), in simulation.

The robot starts away from a box, comes down behind it, makes contact with its closed
fingers and pushes the box onto a blue goal point on the table. Push2 puts a second box
(the obstacle) between the box and the goal; the box must be pushed around it.

The paper gives no dimensions; these are stated here. Box: 10 x 10 x 6 cm, 240 g (wider than the open gripper, so both fingertips push one face), start
x in [-0.08, 0.04], y in [-0.22, -0.14] (the paper stresses the randomness of the start).
Goal point: (0.0, 0.16) (Push2: (0.0, 0.18)), pushes run across the table. Obstacle (Push2): a 6 x 6 x 5 cm box, 0.5 kg,
half-way between the box and the goal, +-1 cm. Horizon 400 (Push2: 1000: the detour takes the expert ~700 steps).
Success: the box centre within SUCCESS_RADIUS (3 cm) of the goal point in the table plane;
in Push2 also the obstacle moved less than KNOCK_LIMIT (3 cm) from where it started.
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, TableTask, box, cylinder, fixed_object, mjcf_object

BOX_HALF = 0.05                       # 10 x 10 cm footprint: wider than the open gripper (8 cm)
BOX_HALF_Z = 0.03                     # 6 cm tall: the hand passes over it while the fingertips push
OBST_HALF = (0.03, 0.03, 0.025)       # 6 x 6 x 5 cm obstacle: the open hand passes over it
SUCCESS_RADIUS = 0.03                 # box centre within 3 cm of the goal point
KNOCK_LIMIT = 0.03                    # Push2: the obstacle may move less than 3 cm
BOX_X, BOX_Y = (-0.08, 0.04), (-0.22, -0.14)   # pushed across the table (+y), where the Panda reaches low
PUSH_Z = 0.035                        # fingertip height above the table while pushing
RED, BLUE, GRAY = (0.8, 0.2, 0.15, 1), (0.1, 0.3, 0.95, 1), (0.5, 0.5, 0.55, 1)


class Push1(TableTask):
    name = "Push1"
    key = "push1"
    horizon_default = 400
    tracked = ("box_main",)
    goal_xy = np.array([0.0, 0.16])

    def _build_objects(self):
        cube = mjcf_object("box", box("cube", (BOX_HALF, BOX_HALF, BOX_HALF_Z), (0, 0, 0), RED, density="400",
                                      friction="0.6 0.005 0.0001"), bottom=-BOX_HALF_Z, top=BOX_HALF_Z, radius=BOX_HALF)
        # the goal point: a blue disc painted on the table (no collision)
        mark = fixed_object("goal", cylinder("disc", 0.02, 0.0005, (0, 0, 0.0005), BLUE, contype="0",
                                             conaffinity="0"), self.goal_xy, bottom=0, top=0.001, radius=0.02)
        return {"box": cube, "goal": mark}

    def _place_objects(self):
        self.box_start = np.array([self.rng.uniform(*BOX_X), self.rng.uniform(*BOX_Y)])
        self.set_free_pose("box", np.array([*self.box_start, TABLE_TOP[2] + BOX_HALF_Z + 0.001]),
                           self.rng.uniform(-0.3, 0.3))

    def box_xy(self):
        return self.body_pos("box_main")[:2]

    def box_at_goal(self):
        return bool(np.linalg.norm(self.box_xy() - self.goal_xy) < SUCCESS_RADIUS)

    def _check_success(self):
        return self.box_at_goal()

    def gripper_geoms(self):
        m = self.sim.model
        return set(m.geom_name2id(g) for g in self.robots[0].gripper["right"].contact_geoms)

    def path(self):
        """Where the box is pushed, in order: the goal (Push2 adds a detour)."""
        return [self.goal_xy]

    def behind_box(self):
        """The fingertips low, within 6 cm of the box's near face, on the side away from the
        first point of the box's path (inside a 45-degree cone around that direction)."""
        p = self.eef_pos
        to = self.path()[0] - self.box_xy()
        off = self.box_xy() - p[:2]
        if p[2] > TABLE_TOP[2] + 2 * BOX_HALF_Z or np.linalg.norm(off) > BOX_HALF * np.sqrt(2) + 0.06:
            return False
        return bool(off @ to > np.cos(np.pi / 4) * np.linalg.norm(off) * np.linalg.norm(to))

    def in_contact(self):
        return self.touching(self.gripper_geoms(), self.geom_ids("box"))

    def plan(self):
        return [
            Step("move behind the box", lambda e: e.behind_box(), "behind"),
            Step("make contact with the box", lambda e: e.in_contact(), "contact"),
            Step("push the box to the goal", lambda e: e.box_at_goal(), "push"),
        ]


class Push2(Push1):
    name = "Push2"
    key = "push2"
    horizon_default = 1000
    tracked = ("box_main", "obstacle_main")
    goal_xy = np.array([0.0, 0.18])

    def _build_objects(self):
        objs = super()._build_objects()
        objs["obstacle"] = mjcf_object("obstacle", box("block", OBST_HALF, (0, 0, 0), GRAY, density="2800",
                                                       friction="0.6 0.005 0.0001"),
                                       bottom=-OBST_HALF[2], top=OBST_HALF[2], radius=OBST_HALF[0])
        return objs

    def _place_objects(self):
        super()._place_objects()
        mid = (self.box_start + self.goal_xy) / 2 + self.rng.uniform(-0.01, 0.01, 2)
        self.obstacle_start = mid
        self.side_coin = self.rng.choice([-1.0, 1.0])
        self.set_free_pose("obstacle", np.array([*mid, TABLE_TOP[2] + OBST_HALF[2] + 0.001]))

    def path(self):
        """Around the obstacle on the robot's side: points beside the obstacle's near edge, its
        middle and its far edge, then the goal. The middle point keeps the box on its line
        (pushed only towards a far point it drifts towards the obstacle and knocks it)."""
        d = self.goal_xy - self.box_start
        d = d / np.linalg.norm(d)
        n = np.array([-d[1], d[0]])
        side = -np.sign(n[0])                                  # the robot's side (-x): reachable low
        clear = OBST_HALF[0] + BOX_HALF + 0.10                 # lateral: the box passes 10 cm clear
        ahead = OBST_HALF[0] + BOX_HALF + 0.03                 # along d: before and after the obstacle
        beside = lambda s: self.obstacle_start + n * side * clear + d * s
        return [beside(-ahead), beside(0.0), beside(ahead + 0.04), self.goal_xy]

    def obstacle_moved(self):
        return float(np.linalg.norm(self.body_pos("obstacle_main")[:2] - self.obstacle_start))

    def past_obstacle(self):
        """The box is beyond the obstacle along the start -> goal line, and clear of it."""
        d = self.goal_xy - self.box_start
        d = d / np.linalg.norm(d)
        return bool((self.box_xy() - self.body_pos("obstacle_main")[:2]) @ d > OBST_HALF[0] + BOX_HALF)

    def _check_success(self):
        return self.box_at_goal() and self.obstacle_moved() < KNOCK_LIMIT

    def plan(self):
        steps = super().plan()
        return steps[:2] + [Step("go around the obstacle", lambda e: e.past_obstacle(), "around"), steps[2]]


class Push1Expert(Expert):
    """For each waypoint: rise, cross over to a stand-off point behind the box (opposite the
    waypoint), come down, and push with feedback. The fingers are open and turned across
    the push direction, so both fingertips meet one face of the box (a line contact keeps
    a pushed box from spinning away); the pusher aims through the box centre at the
    waypoint, and goes round again when the box slips off the line or stops moving."""

    def waypoints(self):
        return [lambda: self.env.goal_xy]

    tols = (0.012,)                      # how close the box must come to each waypoint

    def script(self):
        for target, tol in zip(self.waypoints(), self.tols):
            yield from self.push_to(target, tol)

    def direction(self, target):
        d = target() - self.env.box_xy()
        return d / max(np.linalg.norm(d), 1e-6)

    def R_across(self, u):
        """Gripper pointing straight down with its finger axis (the eef x axis) across u,
        turned the shorter way from the reset orientation (the fingers are symmetric).
        DEVIATION from the other experts' R0: level, so both fingertips clear the table."""
        x = np.array([-u[1], u[0], 0.0])
        x = x if x @ self.R0[:, 0] >= 0 else -x
        z = np.array([0.0, 0.0, -1.0])
        return np.stack([x, np.cross(z, x), z], 1)

    def push_to(self, target, tol):
        env = self.env
        z_push = TABLE_TOP[2] + PUSH_Z
        # stand-off: clear of the box's corners whatever its yaw (half-diagonal + 3 cm)
        stand = lambda: np.array([*(env.box_xy() - self.direction(target) * (BOX_HALF * np.sqrt(2) + 0.03)), z_push])
        R = lambda: self.R_across(self.direction(target))
        yield from self.reposition(stand, R)
        self.phase, last_box, still = "push", env.box_xy(), 0
        for _ in range(300):
            err = target() - env.box_xy()
            if np.linalg.norm(err) < tol:
                break
            u = self.direction(target)
            n = np.array([-u[1], u[0]])
            rel = env.eef_pos[:2] - env.box_xy()
            touching = rel @ u > -(BOX_HALF + 0.015)            # the fingertips at the face
            still = still + 1 if touching and np.linalg.norm(env.box_xy() - last_box) < 5e-4 else 0
            last_box = env.box_xy()
            if abs(rel @ n) > 0.03 or rel @ u > -BOX_HALF + 0.02 or still > 15:   # off the line or stuck
                yield from self.reposition(stand, R)
                self.phase, still = "push", 0
                continue
            slow = np.clip(np.linalg.norm(err) / 0.06, 0.3, 1.0)          # ease off near the target
            aim = env.box_xy() - u * BOX_HALF + u * 0.015                  # through the centre: steers the box
            yield self.servo(np.array([*aim, z_push]), R(), grip=-1.0, vmax=0.5 * slow)
        # back off so the box is left alone
        back = env.eef_pos - np.array([*self.direction(target) * 0.04, -0.02])
        yield from self.move(back, R(), tol=0.01, max_steps=20, phase="release")

    def reposition(self, stand, R):
        """Rise clear of both boxes, cross over to the stand-off point, come down."""
        env = self.env
        z_safe = TABLE_TOP[2] + 2 * OBST_HALF[2] + 0.05
        if np.linalg.norm(env.eef_pos[:2] - stand()[:2]) < 0.015 and env.eef_pos[2] < stand()[2] + 0.015:
            return
        yield from self.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, max(z_safe, env.eef_pos[2])],
                             R, tol=0.02, rot_tol=0.3, phase="rise")
        yield from self.move(lambda: stand() * [1, 1, 0] + [0, 0, z_safe], R, tol=0.012, phase="cross")
        yield from self.move(stand, R, tol=0.01, vmax=0.6, phase="come down")


class Push2Expert(Push1Expert):
    """Around the obstacle along the env's path: beside its near edge, its middle, its far
    edge, then the goal."""

    tols = (0.015, 0.02, 0.04, 0.012)    # near edge, middle: on the line; far edge: roughly; the goal

    def waypoints(self):
        return [lambda p=p: p for p in self.env.path()]
