"""What every re-created MimicGen task shares: the table scene, the `object` vector, the
language plan, fast rendering, and the scripted-expert motion primitives.

MimicGen's own environments (Mandlekar et al. 2023) need robosuite 1.4; these are built
on robosuite 1.5 from primitive geometry, with MJCF written here. A task file
(`coffee.py`, ...) subclasses `TableTask` and gives four things, as docs/tasks.md
asks: the objects (`_build_objects`), the reset distribution (`_place_objects`), the
success test (`_check_success`) and the language plan (`plan`), plus an `Expert`.

Conventions kept from robosuite / MimicGen so that their data and ours read the same:
Panda, OSC_POSE delta control at 20 Hz, table 0.8 x 0.8 with its top at z = 0.8, sparse
reward 1 on success, episode over at success or at the horizon; the low-dim `object`
observation lists, per tracked body, its world position (3), quaternion xyzw (4), and its
position (3) and quaternion (4) in the end-effector frame, then joint angles.
"""
import gc
import os
import tempfile
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np
import robosuite.utils.transform_utils as T
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import MujocoXMLObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.binding_utils import MjRenderContextOffscreen
from robosuite.utils.observables import Observable, sensor

from . import lean_control

TABLE_SIZE = (0.8, 0.8, 0.05)      # MimicGen D0: 0.8 x 0.8 table
TABLE_TOP = np.array([0, 0, 0.8])  # table top at z = 0.8


@dataclass
class Step:
    """One step of a task's language plan: a sentence and a predicate on the sim state."""
    text: str
    done: Callable  # env -> bool; its per-step value is datagen_info/subtask_term_signals/<name>
    name: str


# ----------------------------------------------------------------------------- MJCF helpers
def box(name, size, pos=(0, 0, 0), rgba=(0.5, 0.5, 0.5, 1), euler=None, **attrs):
    """A collision box geom (robosuite adds the visual twin)."""
    e = f' euler="{euler[0]} {euler[1]} {euler[2]}"' if euler is not None else ""
    extra = "".join(f' {k}="{v}"' for k, v in attrs.items())
    return (f'<geom name="{name}" type="box" size="{size[0]} {size[1]} {size[2]}" '
            f'pos="{pos[0]} {pos[1]} {pos[2]}"{e} rgba="{rgba[0]} {rgba[1]} {rgba[2]} {rgba[3]}" '
            f'group="0"{extra}/>')


def cylinder(name, r, half_h, pos=(0, 0, 0), rgba=(0.5, 0.5, 0.5, 1), euler=None, **attrs):
    e = f' euler="{euler[0]} {euler[1]} {euler[2]}"' if euler is not None else ""
    extra = "".join(f' {k}="{v}"' for k, v in attrs.items())
    return (f'<geom name="{name}" type="cylinder" size="{r} {half_h}" '
            f'pos="{pos[0]} {pos[1]} {pos[2]}"{e} rgba="{rgba[0]} {rgba[1]} {rgba[2]} {rgba[3]}" '
            f'group="0"{extra}/>')


def ring_of_boxes(prefix, r_in, r_out, half_h, n=24, z=0.0, rgba=(0.5, 0.5, 0.5, 1), **attrs):
    """A hollow cylinder (MimicGen's pod holder) as n wall segments, axis along z."""
    r_mid, half_t = (r_in + r_out) / 2, (r_out - r_in) / 2
    half_w = r_out * np.tan(np.pi / n) * 1.05  # segments overlap a little, no gaps
    geoms = []
    for i in range(n):
        a = 2 * np.pi * i / n
        geoms.append(box(f"{prefix}{i}", (half_t, half_w, half_h),
                         (r_mid * np.cos(a), r_mid * np.sin(a), z), rgba, euler=(0, 0, a), **attrs))
    return "\n".join(geoms)


def mjcf_object(name, body_xml, free=True, bottom=-0.02, top=0.02, radius=0.05):
    """Wrap geoms/bodies in robosuite's object file layout and load it as a MujocoXMLObject.

    Fixed objects (`free=False`) get no joint; their pose is set on the root body by the task.
    """
    xml = f"""<mujoco model="{name}"><worldbody><body><body name="object">
{body_xml}
</body>
<site rgba="0 0 0 0" size="0.005" pos="0 0 {bottom}" name="bottom_site"/>
<site rgba="0 0 0 0" size="0.005" pos="0 0 {top}" name="top_site"/>
<site rgba="0 0 0 0" size="0.005" pos="{radius} {radius} 0" name="horizontal_radius_site"/>
</body></worldbody></mujoco>"""
    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as f:
        f.write(xml)
    try:
        return MujocoXMLObject(f.name, name=name, joints="default" if free else None,
                               obj_type="all", duplicate_collision_geoms=True)
    finally:
        os.unlink(f.name)


def fixed_object(name, body_xml, xy, yaw=0.0, z=None, **kw):
    """A fixed (jointless) object with its root body at (x, y, z) turned by `yaw`;
    z defaults to the table top."""
    obj = mjcf_object(name, body_xml, free=False, **kw)
    body = obj.get_obj()
    body.set("pos", f"{xy[0]} {xy[1]} {TABLE_TOP[2] if z is None else z}")
    q = yaw_quat_wxyz(yaw)
    body.set("quat", f"{q[0]} {q[1]} {q[2]} {q[3]}")
    return obj


def yaw_quat_wxyz(yaw):
    return np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])


# ----------------------------------------------------------------------------- the env
class OwnGLContext(MjRenderContextOffscreen):
    """robosuite's offscreen render context, freed from inside its own GL context.

    robosuite frees a context's MuJoCo GL objects (framebuffers, textures) in whatever GL
    context is current; GL object names are per-context, so freeing one env's renderer
    while another env's context is current deletes the other env's framebuffers (its
    frames turn to noise). This one binds itself first.
    """

    def __del__(self):
        try:
            self.gl_ctx.make_current()
        except Exception:
            pass
        super().__del__()


class TableTask(ManipulationEnv):
    """A Panda at a 0.8 x 0.8 table; subclasses add objects, plan, success and expert."""

    name = "Task_D0"    # MimicGen's env name (data.attrs env_args)
    key = "task"        # our command-line name (docs/names.md)
    horizon_default = 400
    tracked = ()        # body names (after prefixing) listed in the `object` vector
    tracked_joints = ()  # joint names whose qpos is appended to the `object` vector

    def __init__(self, use_camera_obs=False, camera_size=84, horizon=None, seed=None,
                 hard_reset=False, fast_render=True, has_offscreen_renderer=None, lean=None, **kwargs):
        self.fast_render = fast_render
        # lean: the substeps through lean_control, the same numbers (True: compiled; "python": numpy; False: off)
        self.lean, self._lean_ids = lean_control.default() if lean is None else lean, None
        kwargs.setdefault("initialization_noise", "default")
        super().__init__(
            robots="Panda",
            use_camera_obs=use_camera_obs,
            has_renderer=False,
            has_offscreen_renderer=use_camera_obs if has_offscreen_renderer is None else has_offscreen_renderer,
            camera_names=["agentview", "robot0_eye_in_hand"],
            camera_heights=camera_size,
            camera_widths=camera_size,
            control_freq=20,                       # MimicGen: 20 Hz
            horizon=horizon or self.horizon_default,
            hard_reset=hard_reset,
            renderer="mujoco",
            seed=seed,
            **kwargs,
        )

    # --- model ---------------------------------------------------------------------------
    def _load_model(self):
        super()._load_model()
        robot = self.robots[0].robot_model
        robot.set_base_xpos(robot.base_xpos_offset["table"](TABLE_SIZE[0]))
        arena = self._arena()
        arena.set_origin([0, 0, 0])
        self.objects = self._build_objects()
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot],
                                      mujoco_objects=list(self.objects.values()))

    def _arena(self):
        """The table (Square, robosuite's own task, keeps robosuite's table with its pegs)."""
        return TableArena(table_full_size=TABLE_SIZE, table_friction=(1.0, 5e-3, 1e-4), table_offset=TABLE_TOP)

    def _build_objects(self):
        """Return {key: MujocoObject}; fixed ones must have their root pose set here."""
        raise NotImplementedError

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model
        self.body_ids = {b: m.body_name2id(b) for b in self.tracked}
        self.joint_qpos = {j: m.get_joint_qpos_addr(j) for j in self.tracked_joints}
        self.eef_site = self.robots[0].eef_site_id["right"]
        g = self.robots[0].gripper["right"]
        self.finger_geoms = [set(m.geom_name2id(n) for n in g.important_geoms[k])
                             for k in ("left_fingerpad", "right_fingerpad")]

    def _reset_internal(self):
        if self.has_offscreen_renderer and self.sim._render_context_offscreen is None:
            if self.fast_render:
                # docs/environment.md, fast frames: no multisampling in the offscreen buffer
                self.sim.model._model.vis.quality.offsamples = 0
            OwnGLContext(self.sim, device_id=self.render_gpu_device_id)  # robosuite then reuses it
        super()._reset_internal()
        if not self.deterministic_reset:
            self._place_objects()
        self.sim.forward()
        self._reset_task_state()
        ctx = self.sim._render_context_offscreen
        if ctx is not None and self.fast_render:
            # docs/environment.md: shadows and reflections off, about 2x faster 84x84 frames on llvmpipe
            # (with multisampling off, about 3x)
            ctx.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    def _place_objects(self):
        """Sample the task's reset distribution with self.rng and write it into qpos."""
        raise NotImplementedError

    def _reset_task_state(self):
        """Latched flags and the like (none by default)."""

    def set_free_pose(self, obj_key, pos, yaw=0.0, quat_wxyz=None):
        joint = self.objects[obj_key].joints[0]
        q = yaw_quat_wxyz(yaw) if quat_wxyz is None else quat_wxyz
        self.sim.data.set_joint_qpos(joint, np.concatenate([pos, q]))

    # --- observations --------------------------------------------------------------------
    def _update_observables(self, force=False):
        """robosuite's, with this env's GL context bound first. robosuite makes a context
        current only when it creates it, so with a second camera env in the process (or one
        being garbage-collected, which unbinds every context) frames would be rendered into
        the wrong context. The garbage collector is held off until the frames are read."""
        ctx = self.sim._render_context_offscreen if self.use_camera_obs else None
        if ctx is None:
            return super()._update_observables(force)
        enabled = gc.isenabled()
        gc.disable()
        try:
            ctx.gl_ctx.make_current()
            super()._update_observables(force)
        finally:
            if enabled:
                gc.enable()

    def _setup_observables(self):
        observables = super()._setup_observables()

        @sensor(modality="object")
        def object(obs_cache):
            return self.object_vector()

        observables["object"] = Observable(name="object", sensor=object, sampling_rate=self.control_freq)
        return observables

    def object_vector(self):
        """Per tracked body: pos (3), quat xyzw (4), pos and quat in the eef frame; then joints."""
        d = self.sim.data
        eef_pos = np.array(d.site_xpos[self.eef_site])
        eef_quat = T.convert_quat(d.get_body_xquat(self.robots[0].robot_model.eef_name["right"]), to="xyzw")
        world_in_eef = T.pose_inv(T.pose2mat((eef_pos, eef_quat)))
        parts = []
        for b in self.tracked:
            pos = np.array(d.body_xpos[self.body_ids[b]])
            quat = T.convert_quat(np.array(d.body_xquat[self.body_ids[b]]), to="xyzw")
            rel_pos, rel_quat = T.mat2pose(T.pose_in_A_to_pose_in_B(T.pose2mat((pos, quat)), world_in_eef))
            parts += [pos, quat, rel_pos, rel_quat]
        parts += [np.array([d.qpos[self.joint_qpos[j]]]) for j in self.tracked_joints]
        return np.concatenate(parts) if parts else np.zeros(0)

    def step(self, action):
        """robosuite's step, with the observation read once, after a final mj_forward.

        DEVIATION (from robosuite 1.5's loop): robosuite samples observables inside the
        substep loop, where body/site positions still lag qpos by one substep (its
        "lite physics" step1/step2 split). Reading them after one mj_forward makes the
        stored observation a pure function of the stored state, so resetting to a state
        reproduces its observation exactly, and cameras still render once per step.
        """
        if self.done:
            raise ValueError("executing action in terminated episode")
        self.timestep += 1
        substeps = int(self.control_timestep / self.model_timestep)    # 25 substeps of 2 ms
        for k in range(substeps):
            if self.lite_physics:
                self.sim.step1()
            else:
                self.sim.forward()
            self._pre_action(action, policy_step=k == 0)
            if k == 0 and self.lean is True and self._lean_ids is not None:
                lean_control.control_step_compiled(self, self._lean_ids, substeps)   # this step2, the other 24
                break
            if self.lite_physics:
                self.sim.step2()
            else:
                self.sim.step()
        self.cur_time += self.control_timestep
        self.sim.forward()
        reward, done, info = self._post_action(action)
        self._update_observables(force=True)
        return self._get_observations(), reward, done, info

    def _pre_action(self, action, policy_step=False):
        """robosuite's, except the 24 substeps between goals: lean_control's, the same torques bitwise; on the
        compiled path the goal's substep too, through robosuite's controllers without the robot's history."""
        if policy_step or self._lean_ids is None:
            arm = self.robots[0].composite_controller.part_controllers.get("right")
            if policy_step and self.lean is True and self._lean_ids is not None and self._lean_ids.arm is arm:
                lean_control.policy_step(self, self._lean_ids, action)   # robosuite's, without its history
            else:
                super()._pre_action(action, policy_step)
            if policy_step and self.lean:
                if not lean_control.supported(self):
                    self._lean_ids = None
                elif self._lean_ids is None or self._lean_ids.arm is not arm:
                    self._lean_ids = lean_control.Ids(self)
                if self._lean_ids is not None:
                    lean_control.bind(self, self._lean_ids)   # the goal just set, for this step's substeps
            return
        lean_control.substep(self, self._lean_ids)      # lean="python": numpy, one substep at a time

    # --- task semantics ------------------------------------------------------------------
    def reward(self, action=None):
        return 1.0 if self._check_success() else 0.0  # sparse, as MimicGen

    def _post_action(self, action):
        reward, done, info = super()._post_action(action)
        self._update_task_state()
        info["success"] = reward > 0
        self.done = done or info["success"]  # MimicGen: episode ends at success or horizon
        return reward, self.done, info

    def _update_task_state(self):
        """Called after every env step (latched flags)."""

    def plan(self):
        """The language plan: a list of Step, in order."""
        raise NotImplementedError

    def plan_signals(self):
        """{step name: 0/1} for the current sim state (MimicGen's subtask_term_signals)."""
        return {s.name: int(bool(s.done(self))) for s in self.plan()}

    # --- state helpers used by predicates and experts ---------------------------------
    def body_pos(self, body):
        return np.array(self.sim.data.body_xpos[self.sim.model.body_name2id(body)])

    def body_mat(self, body):
        return np.array(self.sim.data.body_xmat[self.sim.model.body_name2id(body)]).reshape(3, 3)

    def geom_ids(self, obj_key):
        m = self.sim.model
        return set(m.geom_name2id(g) for g in self.objects[obj_key].contact_geoms)

    def contacts(self):
        d = self.sim.data._data
        n = d.ncon
        return d.contact.geom1[:n], d.contact.geom2[:n]

    def touching(self, geoms_a, geoms_b):
        g1, g2 = self.contacts()
        a, b = np.isin(g1, list(geoms_a)), np.isin(g2, list(geoms_b))
        a2, b2 = np.isin(g2, list(geoms_a)), np.isin(g1, list(geoms_b))
        return bool(np.any(a & b) or np.any(a2 & b2))

    def grasped(self, obj_key):
        """Both finger pads touch the object (robosuite's _check_grasp, vectorised)."""
        obj = self.geom_ids(obj_key)
        return all(self.touching(f, obj) for f in self.finger_geoms)

    @property
    def eef_pos(self):
        return np.array(self.sim.data.site_xpos[self.eef_site])

    @property
    def eef_mat(self):
        return np.array(self.sim.data.site_xmat[self.eef_site]).reshape(3, 3)

    @classmethod
    def env_args_static(cls, use_camera_obs=False, camera_size=84):
        """robomimic's env_args (the `data` attrs of a dataset) for this task."""
        return {"env_name": cls.name, "type": 1, "task": cls.key,
                "env_kwargs": {"robots": ["Panda"], "controller": "OSC_POSE", "control_freq": 20,
                               "horizon": cls.horizon_default,
                               "camera_names": ["agentview", "robot0_eye_in_hand"],
                               "camera_heights": camera_size, "camera_widths": camera_size,
                               "use_camera_obs": use_camera_obs}}


# ----------------------------------------------------------------------------- experts
def rot_error(R_target, R_current):
    """Axis-angle vector (world frame) that rotates R_current onto R_target."""
    return T.quat2axisangle(T.mat2quat(R_target @ R_current.T))


def yaw_of(R):
    """The rotation about z of a (near-upright) rotation matrix."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def rotz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


class Expert:
    """A scripted demonstrator: waypoints with feedback on the true sim state, plus noise.

    MimicGen-like suboptimality (docs/tasks.md): Gaussian action noise on the arm
    dimensions (MimicGen's default 0.05), a per-episode speed factor, and small rotation
    jitter so every action dimension varies in the data (docs/environment.md).
    A task's expert writes `script()` as a generator that yields actions.
    """

    def __init__(self, env, rng, noise=0.05, speed_range=(0.7, 1.2)):
        self.env, self.rng, self.noise = env, rng, noise
        self.speed = rng.uniform(*speed_range)
        self.R0 = env.eef_mat.copy()  # the reset gripper orientation (pointing down)
        self.noise_scale = 1.0        # lowered during fine alignment (MimicGen's noise is
        self.phase = ""               # on replayed human motion, which slows down there too)
        self._gen = self.script()

    def script(self):
        raise NotImplementedError

    def act(self):
        """The next action, or None once the script has finished."""
        try:
            a = next(self._gen)
        except StopIteration:
            return None
        a = np.asarray(a, dtype=np.float64).copy()
        a[:6] += self.rng.normal(0, self.noise * self.noise_scale, 6)
        return np.clip(a, -1, 1)

    # --- primitives (each yields actions until its target is reached) ------------------
    def servo(self, target_pos, R_target=None, grip=-1.0, gain=1.0, vmax=1.0):
        """One action toward a pose: P-control in OSC's delta units (0.05 m, 0.5 rad)."""
        env = self.env
        R_target = self.R0 if R_target is None else R_target
        dp = (np.asarray(target_pos) - env.eef_pos) / 0.05 * gain * 2.0
        v = vmax * self.speed
        dp = np.clip(dp, -v, v)
        dr = np.clip(rot_error(R_target, env.eef_mat) / 0.5 * 2.0, -0.6, 0.6)
        return np.concatenate([dp, dr, [grip]])

    def move(self, target, R=None, grip=-1.0, tol=0.008, rot_tol=0.08, vmax=1.0, max_steps=120,
             fine=False, phase=""):
        """Yield servo actions until within tol (m) and rot_tol (rad) of a target.

        `target` may be a callable (re-evaluated each step: feedback on moving objects);
        `fine` scales the action noise down to a quarter for precise alignment.
        """
        self.noise_scale, self.phase = (0.25 if fine else 1.0), phase
        for _ in range(max_steps):
            p = target() if callable(target) else target
            Rt = R() if callable(R) else R
            err = np.linalg.norm(np.asarray(p) - self.env.eef_pos)
            rerr = np.linalg.norm(rot_error(self.R0 if Rt is None else Rt, self.env.eef_mat))
            if err < tol and rerr < rot_tol:
                return
            yield self.servo(p, Rt, grip, vmax=vmax)

    def approach(self, target, R, clearance=0.07, phase="reach"):
        """Go to `clearance` above a target without sweeping low across the scene: rise to
        the higher of here and the hover height, cross over at that height, then drop."""
        up = np.array([0, 0, 1.0])
        p = target() if callable(target) else np.asarray(target)
        z = max(self.env.eef_pos[2], p[2] + clearance)
        T = target if callable(target) else (lambda: p)
        yield from self.move(lambda: T() * [1, 1, 0] + [0, 0, z], R, tol=0.015, phase=phase)
        yield from self.move(lambda: T() + up * clearance, R, tol=0.01, phase=phase)

    def grasp(self, target, R, clearance, what, descend_fine=True, hold_steps=10, hold_fine=False):
        """Top-down grasp: approach `clearance` above `target` (callable: the grip-site
        position), descend onto it, and close the fingers for `hold_steps` steps."""
        yield from self.approach(target, R, clearance, phase=f"reach {what}")
        yield from self.move(target, R, tol=0.004, vmax=0.5, fine=descend_fine, phase=f"descend {what}")
        yield from self.hold(target, R, grip=1.0, steps=hold_steps, fine=hold_fine)

    def hold(self, target, R=None, grip=-1.0, steps=8, fine=False):
        """Stay at a pose for a few steps (closing or opening the gripper)."""
        self.noise_scale = 0.25 if fine else 1.0
        for _ in range(steps):
            p = target() if callable(target) else target
            yield self.servo(p, R() if callable(R) else R, grip)

    def place(self, key, spot, half_h, lift_z, R=None, release_above=0.008, open_steps=8):
        """Carry a held object (origin `half_h` above its bottom) up to `lift_z`, over
        `spot()` (where its bottom centre should go), lower it until its bottom is
        `release_above` over the spot, and let go. `R` (callable) may turn it on the way.
        `open_steps` < 8 opens the fingers only part way (inside a container) and rises
        with them held there. Gives up (returns) if the object slips out of the gripper."""
        env = self.env
        up = np.array([0, 0, 1.0])
        R = R or (lambda: env.eef_mat)
        body = f"{key}_main"
        eef_for = lambda target: env.eef_pos + (target - env.body_pos(body))
        phases = [
            (lambda: env.eef_pos * [1, 1, 0] + [0, 0, lift_z], dict(tol=0.02, phase="lift")),
            (lambda: eef_for(spot()) * [1, 1, 0] + [0, 0, lift_z], dict(tol=0.01, phase="carry")),
            (lambda: eef_for(spot() + up * (half_h + 0.03)), dict(tol=0.008, phase="descend")),
            (lambda: eef_for(spot() + up * (half_h + release_above)),
             dict(tol=0.004, vmax=0.4, fine=True, max_steps=60, phase="lower")),
        ]
        for target, kw in phases:
            yield from self.move(target, R, grip=1.0, **kw)
            if not env.grasped(key):
                return
        yield from self.hold(lambda: env.eef_pos, lambda: env.eef_mat, grip=-1.0, steps=open_steps, fine=True)
        yield from self.move(lambda: env.eef_pos * [1, 1, 0] + [0, 0, lift_z], lambda: env.eef_mat, tol=0.02,
                             grip=-1.0 if open_steps >= 8 else 0.0, phase="rise")
