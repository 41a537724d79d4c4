"""Kitchen (MimicGen D0): stove on, pot on the stove, bread in the pot, pot to the serving
region, stove off.

Horizon 800. Bread (box half-size 0.015 x 0.025 x 0.02), a pot with two handles (base
~0.1 x 0.12, walls ~7 cm), a stove (0.19 x 0.19 with a burner that shows a red flame when
on), a button on a hinge (range +-0.3 rad, reset off; the stove is on while the hinge is
>= 0), and a visual serving region (0.14 x 0.20). D0: bread x in [0.05, 0.08], y in
[-0.18, -0.12]; pot x in [0.175, 0.18], y in [-0.15, -0.13], yaw in [-0.1, 0.1], both as
offsets from a table-body centre at x = -0.2. Success (MimicGen): pot within
(0.05, 0.10, 0.05) of the serving region, stove off, bread touching the pot, and at some
earlier step the stove on with the bread in the pot and the pot on the burner (latched).
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, TableTask, box, cylinder, fixed_object, mjcf_object, rotz

BREAD_HALF = (0.015, 0.025, 0.02)
# DEVIATION: the pot is ~15% larger than MimicGen's (~0.086 x 0.106) so that an open Panda
# gripper fits inside it to let go of the bread.
POT_HALF = (0.05, 0.06, 0.004)          # base slab; walls 7 cm
WALL_T, WALL_HH = 0.003, 0.035
POT_DENSITY = "200"                     # a light pot: it is carried by one handle
HANDLE_OFF = 0.056                      # handle plate distance outside the +-y walls (an open
                                        # finger fits between plate and wall)
STOVE_XY, STOVE_HALF = np.array([0.08, 0.17]), (0.095, 0.095, 0.01)
BUTTON_XY = np.array([-0.13, 0.19])
BUTTON_RANGE = 0.3                      # hinge range +-0.3 rad, on when >= 0
SERVE_XY, SERVE_HALF = np.array([0.15, -0.12]), (0.07, 0.10)
SERVE_TOL = np.array([0.05, 0.10, 0.05])  # MimicGen: pot within these of the serving region
BURNER_TOL = 0.05                       # pot centre within 5 cm of the burner
TABLE_BODY_X = -0.2                     # MimicGen's ranges are offsets from here
BREAD_X, BREAD_Y = (0.05, 0.08), (-0.18, -0.12)
POT_X, POT_Y, POT_YAW = (0.175, 0.18), (-0.15, -0.13), (-0.1, 0.1)

METAL, DARK, BREAD, BLUE = (0.55, 0.55, 0.6, 1), (0.2, 0.2, 0.22, 1), (0.85, 0.65, 0.35, 1), (0.3, 0.4, 0.9, 0.6)


def pot_xml():
    """Origin at the centre of the base slab; handles are vertical plates outside +-y."""
    bx, by, bz = POT_HALF
    z = bz + WALL_HH
    g = [box("base", POT_HALF, (0, 0, 0), METAL, density=POT_DENSITY),
         box("wall_px", (WALL_T, by, WALL_HH), (bx - WALL_T, 0, z), METAL, density=POT_DENSITY),
         box("wall_nx", (WALL_T, by, WALL_HH), (-bx + WALL_T, 0, z), METAL, density=POT_DENSITY),
         box("wall_py", (bx, WALL_T, WALL_HH), (0, by - WALL_T, z), METAL, density=POT_DENSITY),
         box("wall_ny", (bx, WALL_T, WALL_HH), (0, -by + WALL_T, z), METAL, density=POT_DENSITY)]
    for s, name in ((1, "p"), (-1, "n")):
        # a low arm, so the finger between plate and wall passes over it
        g.append(box(f"handle_arm_{name}", (0.01, HANDLE_OFF / 2, 0.005), (0, s * (by + HANDLE_OFF / 2), 0.035),
                     DARK, density=POT_DENSITY))
        g.append(box(f"handle_{name}", (0.02, 0.004, 0.025), (0, s * (by + HANDLE_OFF), 0.055), DARK,
                     density=POT_DENSITY, friction="1.5 0.05 0.0001", condim="4"))
        g.append(f'<site name="handle_{name}_site" pos="0 {s * (by + HANDLE_OFF)} 0.074" size="0.003" rgba="0 0 0 0"/>')
    return "\n".join(g)


def stove_xml():
    hx, hy, hz = STOVE_HALF
    flame = (f'<geom name="flame" type="cylinder" size="0.04 0.002" pos="0 0 {2 * hz + 0.003}" '
             f'rgba="1 0.2 0 0" contype="0" conaffinity="0" group="1"/>')
    return "\n".join([box("top", STOVE_HALF, (0, 0, hz), DARK),
                      cylinder("burner", 0.05, 0.001, (0, 0, 2 * hz + 0.001), (0.35, 0.35, 0.35, 1)),
                      flame,
                      f'<site name="burner_site" pos="0 0 {2 * hz}" size="0.003" rgba="0 0 0 0"/>'])


def button_xml():
    """A rocker switch: press its raised end to flip it (about the body's x axis)."""
    return f"""{box("base", (0.03, 0.045, 0.02), (0, 0, 0.02), DARK)}
{box("pivot", (0.01, 0.008, 0.005), (0, 0, 0.045), DARK)}
<body name="rocker" pos="0 0 0.06">
  <joint name="hinge" type="hinge" axis="1 0 0" range="{-BUTTON_RANGE} {BUTTON_RANGE}" limited="true"
         damping="0.1" frictionloss="0.02" armature="0.002" solreflimit="0.005 1"/>
  {box("rocker", (0.02, 0.04, 0.006), (0, 0, 0), (0.8, 0.1, 0.1, 1), density="500")}
  <site name="end_py" pos="0 0.032 0.006" size="0.003" rgba="0 0 0 0"/>
  <site name="end_ny" pos="0 -0.032 0.006" size="0.003" rgba="0 0 0 0"/>
</body>"""


def serving_xml():
    return (f'<geom name="region" type="box" size="{SERVE_HALF[0]} {SERVE_HALF[1]} 0.0005" pos="0 0 0.0005" '
            f'rgba="{BLUE[0]} {BLUE[1]} {BLUE[2]} {BLUE[3]}" contype="0" conaffinity="0" group="0"/>')


class Kitchen(TableTask):
    name = "Kitchen_D0"
    key = "kitchen"
    horizon_default = 800
    tracked = ("bread_main", "pot_main", "stove_main", "button_rocker")
    tracked_joints = ("button_hinge",)

    def _build_objects(self):
        return {"stove": fixed_object("stove", stove_xml(), STOVE_XY, bottom=0, top=0.02, radius=0.1),
                "button": fixed_object("button", button_xml(), BUTTON_XY, bottom=0, top=0.05, radius=0.04),
                "serving": fixed_object("serving", serving_xml(), SERVE_XY, bottom=0, top=0.001, radius=0.1),
                "pot": mjcf_object("pot", pot_xml(), bottom=-POT_HALF[2], top=0.08, radius=0.1),
                "bread": mjcf_object("bread", box("loaf", BREAD_HALF, (0, 0, 0), BREAD, density="200",
                                                  friction="1.5 0.005 0.0001", condim="4"),
                                     bottom=-BREAD_HALF[2], top=BREAD_HALF[2], radius=0.03)}

    def _place_objects(self):
        px, py = TABLE_BODY_X + self.rng.uniform(*POT_X), self.rng.uniform(*POT_Y)
        self.set_free_pose("pot", np.array([px, py, TABLE_TOP[2] + POT_HALF[2] + 0.001]), self.rng.uniform(*POT_YAW))
        bx, by = TABLE_BODY_X + self.rng.uniform(*BREAD_X), self.rng.uniform(*BREAD_Y)
        self.set_free_pose("bread", np.array([bx, by, TABLE_TOP[2] + BREAD_HALF[2] + 0.001]))
        self.sim.data.qpos[self.joint_qpos["button_hinge"]] = -BUTTON_RANGE   # reset off

    # --- state ---------------------------------------------------------------------------
    def _reset_task_state(self):
        self.cooked = False   # latched: stove on, bread in pot, pot on burner at some step
        self._flame = self.sim.model.geom_name2id("stove_flame")
        self._show_flame()

    def _update_task_state(self):
        self._show_flame()
        if self.stove_on() and self.bread_in_pot() and self.pot_on_burner():
            self.cooked = True

    def _show_flame(self):
        self.sim.model.geom_rgba[self._flame, 3] = 1.0 if self.stove_on() else 0.0

    def stove_on(self):
        return bool(self.sim.data.qpos[self.joint_qpos["button_hinge"]] >= 0)

    def burner_pos(self):
        return np.array(self.sim.data.site_xpos[self.sim.model.site_name2id("stove_burner_site")])

    def pot_on_burner(self):
        return bool(np.linalg.norm(self.body_pos("pot_main")[:2] - self.burner_pos()[:2]) < BURNER_TOL
                    and self.touching(self.geom_ids("pot"), self.geom_ids("stove")))

    def bread_in_pot(self):
        return self.touching(self.geom_ids("bread"), {self.sim.model.geom_name2id("pot_base")})

    def pot_served(self):
        d = np.abs(self.body_pos("pot_main") - np.array([*SERVE_XY, TABLE_TOP[2]]))
        return bool(np.all(d < SERVE_TOL))

    def _check_success(self):
        return bool(self.pot_served() and not self.stove_on()
                    and self.touching(self.geom_ids("bread"), self.geom_ids("pot")) and self.cooked)

    def plan(self):
        return [
            Step("turn on the stove", lambda e: e.stove_on(), "stove_on"),
            Step("grasp the pot", lambda e: e.grasped("pot"), "grasp_pot"),
            Step("place the pot on the stove", lambda e: e.pot_on_burner() and not e.grasped("pot"), "pot_on_stove"),
            Step("grasp the bread", lambda e: e.grasped("bread"), "grasp_bread"),
            Step("put the bread in the pot", lambda e: e.bread_in_pot() and not e.grasped("bread"), "bread_in_pot"),
            Step("move the pot to the serving region", lambda e: e.pot_served() and not e.grasped("pot"), "serve"),
            Step("turn off the stove", lambda e: e._check_success(), "stove_off"),
        ]

    def button_end(self, side):
        return np.array(self.sim.data.site_xpos[self.sim.model.site_name2id(f"button_end_{side}")])


class KitchenExpert(Expert):
    def press(self, side, R):
        """Press one end of the rocker down with closed fingers."""
        env = self.env
        up = np.array([0, 0, 1.0])
        end = env.button_end(side).copy()
        yield from self.approach(end + up * 0.025, R, 0.05, phase="reach button")
        yield from self.hold(end + up * 0.025, R, grip=1.0, steps=6)
        yield from self.move(end - up * 0.006, R, grip=1.0, tol=0.006, vmax=0.3, max_steps=30, phase="press")
        yield from self.move(end + up * 0.08, R, grip=1.0, tol=0.02, phase="release button")

    def grasp_pot(self, R):
        env = self.env
        site = lambda: np.array(env.sim.data.site_xpos[env.sim.model.site_name2id("pot_handle_n_site")])
        yield from self.grasp(site, R, 0.07, "pot")

    def script(self):
        env = self.env
        up = np.array([0, 0, 1.0])
        R_press = rotz(np.pi / 2) @ self.R0           # fingers along x, across the rocker
        yield from self.press("ny", R_press)           # stove on
        R_pot = rotz(self.rng.uniform(-0.05, 0.05)) @ self.R0   # fingers across the handle plate
        lift = TABLE_TOP[2] + 0.2
        yield from self.grasp_pot(R_pot)
        yield from self.place("pot", lambda: env.burner_pos(), POT_HALF[2], lift_z=lift)
        grip_bread = lambda: env.body_pos("bread_main") + up * 0.008
        # fingers across the bread's thin side: they need open only 5 cm to let go inside the pot
        R_bread = rotz(np.pi / 2 + self.rng.uniform(-0.05, 0.05)) @ self.R0
        yield from self.grasp(grip_bread, R_bread, 0.07, "bread")
        yield from self.place("bread", lambda: env.body_pos("pot_main") + up * POT_HALF[2], BREAD_HALF[2],
                              lift_z=lift + 0.05, release_above=0.01, open_steps=5)
        yield from self.grasp_pot(R_pot)
        yield from self.place("pot", lambda: np.array([*SERVE_XY, TABLE_TOP[2]]), POT_HALF[2], lift_z=lift)
        yield from self.press("py", R_press)           # stove off
