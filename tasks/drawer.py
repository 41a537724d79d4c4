"""A cabinet with a sliding drawer (MimicGen's drawer tasks), and the expert's drawer moves.

Used by MugCleanup and HammerCleanup (the short drawer, cabinet ~0.24 x 0.23 x 0.13) and
CoffeePreparation (the long drawer, cabinet ~0.24 x 0.3 x 0.13). Cabinet frame: origin on
the table under the cabinet, the drawer opens toward the frame's -y (slide qpos < 0 is
open, 0 is closed, as MimicGen's). The drawer body's origin is the top of its bottom plate.
"""
import numpy as np

from tasks.base import box, fixed_object

WALL = 0.005
HANDLE_Z = 0.065   # handle height above the drawer bottom (its posts pass under the cabinet top)
HANDLE_OFF = 0.076  # handle bar distance in front of the drawer front
WOOD, HANDLE = (0.55, 0.42, 0.3, 1), (0.3, 0.3, 0.32, 1)
CLOSED_TOL = 0.01  # MimicGen: drawer counts as closed when slide > -0.01


def cabinet_xml(half=(0.12, 0.115, 0.065), bottom_half=(0.08, 0.09, 0.008), travel=0.2):
    """Cabinet walls (fixed) and the drawer on a slide joint along y, with a bar handle."""
    hx, hy, hz = half
    bx, by, bz = bottom_half
    wall_h = 0.024                      # drawer side-wall half-height
    floor_t = 0.012                     # a thick cabinet floor: the drawer rides 2.4 cm up, clear of low
    z0 = 2 * floor_t + 0.002            # plates on the table (CoffeePreparation's machine base)
    dy = -WALL                          # drawer centre, closed (back wall at +y)
    front_y = -by - 0.006
    front_top = 2 * hz - 2 * WALL - 0.004 - (z0 + 2 * bz)   # drawer frame
    front_hh = (front_top + 2 * bz) / 2
    geoms = [
        box("side_px", (WALL, hy, hz), (hx - WALL, 0, hz), WOOD),
        box("side_nx", (WALL, hy, hz), (-hx + WALL, 0, hz), WOOD),
        box("back", (hx, WALL, hz), (0, hy - WALL, hz), WOOD),
        box("top", (hx, hy, WALL), (0, 0, 2 * hz - WALL), WOOD),
        box("floor", (hx, hy, floor_t), (0, 0, floor_t), WOOD),
    ]
    drawer = [
        box("bottom", (bx, by, bz), (0, 0, -bz), WOOD, friction="1 0.005 0.0001"),
        box("wall_px", (0.004, by, wall_h), (bx - 0.004, 0, wall_h), WOOD),
        box("wall_nx", (0.004, by, wall_h), (-bx + 0.004, 0, wall_h), WOOD),
        box("wall_back", (bx, 0.004, wall_h), (0, by - 0.004, wall_h), WOOD),
        # the front spans from just under the drawer bottom to 4 mm below the cabinet top
        box("front", (hx - 2 * WALL - 0.002, 0.006, front_hh), (0, front_y, front_top - front_hh), WOOD),
        # the bar stands 7 cm off the front, high up, so an open gripper straddling it from
        # above clears both the drawer front and the cabinet top
        box("handle_post_px", (0.005, 0.035, 0.005), (0.035, front_y - 0.041, HANDLE_Z), HANDLE),
        box("handle_post_nx", (0.005, 0.035, 0.005), (-0.035, front_y - 0.041, HANDLE_Z), HANDLE),
        box("handle", (0.045, 0.006, 0.006), (0, front_y - HANDLE_OFF, HANDLE_Z), HANDLE, friction="1.5 0.005 0.0001"),
        f'<site name="handle_site" pos="0 {front_y - HANDLE_OFF} {HANDLE_Z}" size="0.003" rgba="0 0 0 0"/>',
    ]
    # DEVIATION: MimicGen's slide range is [-1, 0]; ours stops where the drawer would leave
    # the cabinet (`travel`), so a pulled drawer cannot fall out.
    return "\n".join(geoms) + f"""
<body name="drawer" pos="0 {dy} {z0 + 2 * bz}">
  <joint name="slide" type="slide" axis="0 1 0" range="{-travel} 0" limited="true" damping="5" frictionloss="0.3" armature="0.2"/>
  {chr(10).join(drawer)}
</body>"""


def make_cabinet(name, xy, yaw, **kw):
    return fixed_object(name, cabinet_xml(**kw), xy, yaw, bottom=0, top=0.13, radius=0.15)


class DrawerQueries:
    """Mixin for a TableTask with a cabinet named `self.cabinet_name`."""

    cabinet_name = "cabinet"

    def slide(self):
        return float(self.sim.data.qpos[self.joint_qpos[f"{self.cabinet_name}_slide"]])

    def drawer_closed(self):
        return self.slide() > -CLOSED_TOL

    def handle_pos(self):
        return np.array(self.sim.data.site_xpos[self.sim.model.site_name2id(f"{self.cabinet_name}_handle_site")])

    def drawer_bottom_pos(self):
        return self.body_pos(f"{self.cabinet_name}_drawer")

    def open_dir(self):
        """World direction in which the drawer opens (the cabinet frame's -y)."""
        return -self.body_mat(f"{self.cabinet_name}_main")[:, 1]

    def drawer_bottom_geoms(self):
        return {self.sim.model.geom_name2id(f"{self.cabinet_name}_bottom")}

    def opened(self, distance):
        """The plan's "open the drawer" step: open by `distance` and let go. The hand leaving the
        handle ends the step (not the slide crossing a mark mid-pull), so MimicGen's subtask that
        ends there holds the whole pull and the next one starts with the drawer at rest."""
        cabinet = self.geom_ids(self.cabinet_name)
        return self.slide() < -distance and not any(self.touching(f, cabinet) for f in self.finger_geoms)


def open_drawer(expert, R, distance):
    """Grasp the handle from the top, pull it `distance` along the opening direction, let go."""
    env = expert.env
    up = np.array([0, 0, 1.0])
    yield from expert.grasp(lambda: env.handle_pos() + up * 0.004, R, 0.056, "handle", hold_steps=8, hold_fine=True)
    target_slide = -distance
    for _ in range(120):
        remaining = env.slide() - target_slide
        if remaining < 0.005:
            break
        expert.phase = "pull"
        yield expert.servo(env.handle_pos() + up * 0.004 + env.open_dir() * min(remaining, 0.04), R,
                           grip=1.0, vmax=0.6)
    yield from expert.hold(lambda: env.eef_pos, R, grip=-1.0, steps=6, fine=True)
    yield from expert.move(lambda: env.eef_pos + up * (env.handle_pos()[2] + 0.12 - env.eef_pos[2]), R, tol=0.015)


def close_drawer(expert, R):
    """Grasp the handle and push the drawer shut, then let go and rise."""
    env = expert.env
    up = np.array([0, 0, 1.0])
    yield from expert.grasp(lambda: env.handle_pos() + up * 0.004, R, 0.056, "handle", hold_steps=8, hold_fine=True)
    for _ in range(120):
        if env.slide() > -0.002:
            break
        expert.phase = "push"
        yield expert.servo(env.handle_pos() + up * 0.004 - env.open_dir() * min(-env.slide() + 0.01, 0.04), R,
                           grip=1.0, vmax=0.6)
    yield from expert.hold(lambda: env.eef_pos, R, grip=-1.0, steps=6, fine=True)
    yield from expert.move(lambda: env.eef_pos + up * (env.handle_pos()[2] + 0.12 - env.eef_pos[2]), R, tol=0.015)
