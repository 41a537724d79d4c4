"""ThreePieceAssembly (MimicGen D0): put piece 1 into the base, then piece 2 onto piece 1.

Horizon 500. A base plate (5 x 5 units of 0.019 with a centred 3 x 3 hole), piece 1 (a
3 x 3 plate of units 0.017 with a one-unit ridge on top) that fits the hole, and piece 2
(units 0.02: a plate whose underside has a slot that fits the ridge, and a knob on top).
D0: base fixed at the table centre; pieces x, y in [-0.22, 0.22], fixed yaw. Success
(MimicGen): piece 1 xy within 0.02 of the base and released; piece 2 xy within 0.02 of
piece 1, its z within 0.02 of its assembled height, and released.

All three bodies have their origin at the centre of their lowest slab.
"""
import numpy as np

from tasks.base import TABLE_TOP, Expert, Step, TableTask, box, fixed_object, mjcf_object, rotz

U_BASE, U_P1, U_P2 = 0.019, 0.017, 0.02
BASE_HH = 0.01                          # base slab half-height
P1_HH, RIDGE_HH = 0.01, 0.0125          # piece 1 plate and ridge half-heights
P2_HH, P2_TOP_HH, KNOB_HH = 0.0135, 0.005, 0.015
SLOT_HALF = U_P1 / 2 + 0.003            # slot half-width: the ridge's plus 3 mm clearance
XY_TOL, Z_TOL = 0.02, 0.02              # MimicGen's success tolerances
# DEVIATION: MimicGen tests piece 2 at base z + 0.08, the stack height of its meshes; ours
# is built from thinner slabs, so the same test uses our assembled height instead.
STACK_DZ = 2 * P1_HH + P2_HH - BASE_HH  # piece 2 origin above the base origin, seated
PIECE_RANGE = (-0.22, 0.22)

GREEN, RED, BLUE = (0.3, 0.6, 0.3, 1), (0.8, 0.25, 0.2, 1), (0.25, 0.35, 0.8, 1)


def base_xml():
    o, h = 2.5 * U_BASE, 1.5 * U_BASE     # outer and hole half-widths
    w, c = (o - h) / 2, (o + h) / 2       # frame bar half-width and centre offset
    return "\n".join([
        box("bar_px", (w, o, BASE_HH), (c, 0, 0), GREEN), box("bar_nx", (w, o, BASE_HH), (-c, 0, 0), GREEN),
        box("bar_py", (h, w, BASE_HH), (0, c, 0), GREEN), box("bar_ny", (h, w, BASE_HH), (0, -c, 0), GREEN)])


def piece1_xml():
    p = 1.5 * U_P1
    return "\n".join([
        box("plate", (p, p, P1_HH), (0, 0, 0), RED, density="500", friction="1.2 0.005 0.0001"),
        box("ridge", (U_P1 / 2, p, RIDGE_HH), (0, 0, P1_HH + RIDGE_HH), RED, density="500",
            friction="1.5 0.005 0.0001", condim="4")])


def piece2_xml():
    p = 1.5 * U_P2
    w = (p - SLOT_HALF) / 2
    top_z = P2_HH + P2_TOP_HH
    return "\n".join([
        box("side_px", (w, p, P2_HH), (SLOT_HALF + w, 0, 0), BLUE, density="500"),
        box("side_nx", (w, p, P2_HH), (-SLOT_HALF - w, 0, 0), BLUE, density="500"),
        box("top", (p, p, P2_TOP_HH), (0, 0, top_z), BLUE, density="500"),
        box("knob", (U_P2 / 2, U_P2 / 2, KNOB_HH), (0, 0, top_z + P2_TOP_HH + KNOB_HH), BLUE,
            density="500", friction="1.5 0.005 0.0001", condim="4")])


class ThreePieceAssembly(TableTask):
    name = "ThreePieceAssembly_D0"
    key = "three_piece_assembly"
    horizon_default = 500
    tracked = ("base_main", "piece_1_main", "piece_2_main")

    def _build_objects(self):
        base = fixed_object("base", base_xml(), (0, 0), z=TABLE_TOP[2] + BASE_HH, bottom=-BASE_HH, top=BASE_HH,
                            radius=0.05)
        p1 = mjcf_object("piece_1", piece1_xml(), bottom=-P1_HH, top=P1_HH + 2 * RIDGE_HH, radius=0.03)
        p2 = mjcf_object("piece_2", piece2_xml(), bottom=-P2_HH, top=0.06, radius=0.035)
        return {"base": base, "piece_1": p1, "piece_2": p2}

    def _place_objects(self):
        """Rejection-sample both pieces clear of the base and of each other (fixed yaw)."""
        while True:
            a, b = self.rng.uniform(*PIECE_RANGE, 2), self.rng.uniform(*PIECE_RANGE, 2)
            if min(np.linalg.norm(a), np.linalg.norm(b)) > 0.12 and np.linalg.norm(a - b) > 0.10:
                break
        self.set_free_pose("piece_1", np.array([*a, TABLE_TOP[2] + P1_HH + 0.001]))
        self.set_free_pose("piece_2", np.array([*b, TABLE_TOP[2] + P2_HH + 0.001]))

    def pos(self, key):
        return self.body_pos(f"{key}_main")

    def yaw(self, key):
        R = self.body_mat(f"{key}_main")
        return np.arctan2(R[1, 0], R[0, 0])

    def piece1_inserted(self):
        d = self.pos("piece_1") - self.pos("base")
        return bool(np.linalg.norm(d[:2]) < XY_TOL and abs(d[2] - (P1_HH - BASE_HH)) < 0.004)

    def piece2_seated(self):
        d2 = self.pos("piece_2") - self.pos("piece_1")
        dz = self.pos("piece_2")[2] - self.pos("base")[2] - STACK_DZ
        return bool(np.linalg.norm(d2[:2]) < XY_TOL and abs(dz) < Z_TOL)

    def _check_success(self):
        d1 = self.pos("piece_1") - self.pos("base")
        p1_ok = np.linalg.norm(d1[:2]) < XY_TOL and not self.grasped("piece_1")
        return bool(p1_ok and self.piece2_seated() and not self.grasped("piece_2"))

    def plan(self):
        return [
            Step("grasp piece 1 by its ridge", lambda e: e.grasped("piece_1"), "grasp_1"),
            Step("insert piece 1 into the base", lambda e: e.piece1_inserted(), "insert_1"),
            Step("grasp piece 2 by its knob", lambda e: e.grasped("piece_2"), "grasp_2"),
            Step("put piece 2 onto piece 1", lambda e: e._check_success(), "insert_2"),
        ]


class ThreePieceAssemblyExpert(Expert):
    """Pick each piece from the top, carry it over its target, align with feedback on the
    piece itself (position and yaw), lower it into place and let go."""

    def script(self):
        env = self.env
        up = np.array([0, 0, 1.0])
        R = rotz(np.pi / 2 + self.rng.uniform(-0.05, 0.05)) @ self.R0  # fingers along world x
        travel_z = TABLE_TOP[2] + 0.16
        ridge = lambda: env.pos("piece_1") + up * (P1_HH + RIDGE_HH + 0.004)
        knob = lambda: env.pos("piece_2") + up * (P2_HH + 2 * P2_TOP_HH + KNOB_HH + 0.003)
        for key, grasp_at, target in (("piece_1", ridge, lambda: env.pos("base") + up * (P1_HH - BASE_HH)),
                                      ("piece_2", knob, lambda: env.pos("piece_1") + up * (STACK_DZ - P1_HH + BASE_HH))):
            yield from self.move(lambda: grasp_at() + up * 0.07, R, tol=0.01, phase=f"reach {key}")
            yield from self.move(grasp_at, R, tol=0.004, vmax=0.5, fine=True, phase=f"descend {key}")
            yield from self.hold(grasp_at, R, grip=1.0, steps=10)
            yield from self.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, travel_z], R, grip=1.0, tol=0.02)

            def eef_for(piece_target, key=key, target=target):
                return env.eef_pos + (piece_target - env.pos(key))

            def R_align(key=key):
                ref = 0.0 if key == "piece_1" else env.yaw("piece_1")
                return rotz(ref - env.yaw(key)) @ env.eef_mat

            yield from self.move(lambda: eef_for(target() + up * 0.04), R_align, grip=1.0, tol=0.01,
                                 phase=f"carry {key}")
            yield from self.move(lambda: eef_for(target() + up * 0.012), R_align, grip=1.0, tol=0.0015,
                                 rot_tol=0.02, vmax=0.3, fine=True, max_steps=60, phase=f"align {key}")
            yield from self.move(lambda: eef_for(target() + up * 0.001), R_align, grip=1.0, tol=0.002,
                                 rot_tol=0.03, vmax=0.25, fine=True, max_steps=40, phase=f"lower {key}")
            yield from self.hold(lambda: env.eef_pos, lambda: env.eef_mat, grip=-1.0, steps=8, fine=True)
            yield from self.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, travel_z], R, tol=0.02)
