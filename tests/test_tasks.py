"""tasks/: each scripted expert succeeds on seeded episodes, its plan fires in order, and
the success tests reject hand-placed failures."""
import os

import numpy as np
import pytest

import tasks


@pytest.mark.slow
@pytest.mark.parametrize("name", tasks.names())
def test_expert_succeeds_and_plan_fires_in_order(data, name):
    env = None
    for seed in (0, 1):
        ep, env = data.run_episode(name, seed, env=env)
        assert ep["success"], f"{name} expert failed on seed {seed}"
        # signals[t] is about s_t, recorded before a_t (as MimicGen records them): every step but the
        # last fires in the stored frames, in order; the last is the task's success, which holds in the
        # state after the final action, the one a demo does not store
        *steps, last = env.plan()
        firsts = [int(np.argmax(ep["signals"][s.name])) if ep["signals"][s.name].any() else -1 for s in steps]
        assert min(firsts, default=0) >= 0 and firsts == sorted(firsts), (name, firsts)
        assert last.done(env) and not ep["signals"][last.name][:-1].any()
        assert np.abs(ep["actions"]).max() <= 1.0


@pytest.mark.parametrize("name", tasks.names())
def test_initial_state_is_not_a_success(name):
    env = tasks.make(name)
    for s in range(3):
        env.rng = np.random.default_rng(s)
        env.reset()
        assert not env._check_success()
        assert not any(env.plan_signals().values())


def test_same_seed_same_initial_state():
    env = tasks.make("three_piece_assembly")
    states = []
    for s in (5, 6, 5):
        env.rng = np.random.default_rng([s, 0])
        env.reset()
        states.append(env.sim.get_state().flatten())
    np.testing.assert_array_equal(states[0][1:], states[2][1:])
    assert np.abs(states[0] - states[1]).max() > 1e-3


def test_coffee_success_rules():
    from tasks.coffee import HOLDER_HH, POD_HH
    env = tasks.make("coffee")
    env.rng = np.random.default_rng(0)
    env.reset()
    h = env.holder_pos()
    seated = h + [0, 0, -HOLDER_HH + 0.006 + POD_HH + 0.0005]
    env.set_free_pose("pod", seated)
    qa = env.joint_qpos["coffee_machine_hinge"]
    env.sim.data.qpos[qa] = 0.0
    env.sim.forward()
    assert env._check_success()
    env.sim.data.qpos[qa] = np.deg2rad(20)         # lid not closed enough
    env.sim.forward()
    assert not env._check_success()
    env.sim.data.qpos[qa] = 0.0
    env.set_free_pose("pod", seated + [0.01, 0, 0])  # off the holder axis
    env.sim.forward()
    assert not env._check_success()


def test_threading_success_rule():
    env = tasks.make("threading")
    env.rng = np.random.default_rng(0)
    env.reset()
    ring = env.ring_centre()
    # place the needle so that the shaft centre sits at the ring centre, shaft along -y
    from tasks.needle_threading import HANDLE_H, SHAFT_HALF
    yaw = np.pi  # body +y -> world -y
    env.set_free_pose("needle", ring + [0, HANDLE_H + SHAFT_HALF[1], 0], yaw)
    env.sim.forward()
    assert np.linalg.norm(env.shaft_centre() - ring) < 1e-6 and env._check_success()
    env.set_free_pose("needle", ring + [0, HANDLE_H + SHAFT_HALF[1] + 0.013, 0], yaw)
    env.sim.forward()
    assert not env._check_success()


def test_three_piece_success_rules():
    from tasks.three_piece_assembly import P1_HH, STACK_DZ
    env = tasks.make("three_piece_assembly")
    env.rng = np.random.default_rng(0)
    env.reset()
    b = env.pos("base")
    env.set_free_pose("piece_1", b + [0.005, 0, P1_HH - 0.01])
    env.set_free_pose("piece_2", b + [0.005, 0, STACK_DZ])
    env.sim.forward()
    assert env._check_success()
    env.set_free_pose("piece_2", b + [0.005, 0, STACK_DZ + 0.025])  # resting on the ridge
    env.sim.forward()
    assert not env._check_success()
    env.set_free_pose("piece_2", b + [0.03, 0, STACK_DZ])
    env.sim.forward()
    assert not env._check_success()


def reset(name, seed=0):
    env = tasks.make(name)
    env.rng = np.random.default_rng(seed)
    env.reset()
    return env


def settle(env, steps=20):
    """Let placed objects come to rest under physics (robot held still)."""
    for _ in range(steps):
        env.sim.step()
    env.sim.forward()


def test_mug_cleanup_success_rules():
    from tasks.mug_cleanup import MUG_HH
    env = reset("mug_cleanup")
    inside = env.drawer_bottom_pos() + [0, 0, MUG_HH + 0.002]
    env.set_free_pose("mug", inside)
    settle(env)
    assert env._check_success()
    qa = env.joint_qpos["cabinet_slide"]
    env.sim.data.qpos[qa] = -0.05                      # drawer left open
    env.sim.forward()
    assert not env._check_success()
    env.sim.data.qpos[qa] = 0.0
    tilt = np.array([np.cos(0.1), np.sin(0.1), 0, 0])  # 11 deg about x: not upright
    env.set_free_pose("mug", inside, quat_wxyz=tilt)
    env.sim.forward()
    assert not env._check_success()


def test_hammer_cleanup_success_rules():
    from tasks.hammer_cleanup import HANDLE_R
    env = reset("hammer_cleanup")
    env.set_free_pose("hammer", env.drawer_bottom_pos() + [0, 0, HANDLE_R + 0.002])
    settle(env)
    assert env._check_success()
    env.set_free_pose("hammer", env.drawer_bottom_pos() + [0, 0, HANDLE_R + 0.05])  # above the band
    env.sim.forward()
    assert not env._check_success()


def test_kitchen_success_needs_the_latched_cooking_step():
    from tasks.kitchen import BREAD_HALF, POT_HALF, SERVE_XY
    from tasks.base import TABLE_TOP
    env = reset("kitchen")
    pot = np.array([*SERVE_XY, TABLE_TOP[2] + POT_HALF[2] + 0.001])
    env.set_free_pose("pot", pot)
    env.set_free_pose("bread", pot + [0, 0, POT_HALF[2] + BREAD_HALF[2] + 0.002])
    settle(env)
    assert env.pot_served() and env.bread_in_pot() and not env.stove_on()
    assert not env._check_success()          # never cooked: the latched flag is unset
    env.cooked = True
    assert env._check_success()
    env.sim.data.qpos[env.joint_qpos["button_hinge"]] = 0.1   # stove left on
    env.sim.forward()
    assert not env._check_success()


def test_kitchen_flag_latches_when_cooking():
    from tasks.kitchen import BREAD_HALF, POT_HALF
    env = reset("kitchen")
    burner = env.burner_pos()
    env.set_free_pose("pot", burner + [0, 0, POT_HALF[2] + 0.001])
    env.set_free_pose("bread", burner + [0, 0, 2 * POT_HALF[2] + BREAD_HALF[2] + 0.002])
    env.sim.data.qpos[env.joint_qpos["button_hinge"]] = 0.3   # on
    settle(env)
    assert not env.cooked
    env._update_task_state()
    assert env.cooked and env.sim.model.geom_rgba[env._flame, 3] == 1.0  # the flame shows


def test_coffee_preparation_needs_mug_and_coffee():
    from tasks.coffee import HOLDER_HH, POD_HH
    from tasks.coffee_preparation import MUG_SPOT_Y
    from tasks.mug_cleanup import MUG_HH
    env = reset("coffee_preparation")
    h = env.holder_pos()
    env.set_free_pose("pod", h + [0, 0, -HOLDER_HH + 0.006 + POD_HH + 0.0005])
    settle(env)
    assert env.coffee_done() and not env._check_success()      # no mug on the base yet
    env.set_free_pose("mug", env.machine_frame([0, MUG_SPOT_Y, 0.02 + MUG_HH + 0.002]))
    settle(env)
    assert env.mug_on_base() and env._check_success()


@pytest.mark.slow
def test_contact_sheet(tmp_path):
    from tasks.contact_sheet import contact_sheet
    out, ok = contact_sheet("threading", str(tmp_path / "t.png"))
    assert ok and os.path.getsize(out) > 10_000


@pytest.mark.slow
@pytest.mark.parametrize("name", tasks.names())
def test_replay_reproduces_observation_every_task(data, name):
    """Stored state + model_file -> the stored low-dim observation, in a fresh env."""
    Env, Expert = tasks.get(name)
    env = Env()
    env.rng = np.random.default_rng([3, 0])
    obs = env.reset()
    expert = Expert(env, np.random.default_rng([3, 1]))
    saved = []
    for t in range(60):
        if t % 15 == 0:
            saved.append((env.sim.get_state().flatten(), {k: np.array(obs[k]) for k in data.LOW_DIM_KEYS}))
        obs, _, _, _ = env.step(expert.act())
    xml = env.sim.model.get_xml()
    other = Env()
    data.reset_to(other, saved[0][0], xml)
    for state, want in saved:
        got = data.reset_to(other, state)
        for k in data.LOW_DIM_KEYS:
            np.testing.assert_allclose(got[k], want[k], atol=1e-6, rtol=0, err_msg=f"{name} {k}")


def test_push_success_radius_and_obstacle_rule():
    from tasks.push import BOX_HALF_Z, KNOCK_LIMIT, SUCCESS_RADIUS, TABLE_TOP
    z = TABLE_TOP[2] + BOX_HALF_Z
    for name in ("push1", "push2"):
        env = tasks.make(name)
        env.rng = np.random.default_rng(0)
        env.reset()
        g = env.goal_xy
        for off, want in ((SUCCESS_RADIUS - 0.002, True), (SUCCESS_RADIUS + 0.002, False)):
            env.set_free_pose("box", np.array([g[0] + off * 0.6, g[1] + off * 0.8, z]))
            env.sim.forward()
            assert env._check_success() is want, (name, off)
    # Push2: the box at the goal but the obstacle knocked by more than the limit fails
    env.set_free_pose("box", np.array([*g, z]))
    o = env.obstacle_start
    for moved, want in ((KNOCK_LIMIT - 0.005, True), (KNOCK_LIMIT + 0.005, False)):
        env.set_free_pose("obstacle", np.array([o[0] + moved, o[1], TABLE_TOP[2] + 0.026]))
        env.sim.forward()
        assert abs(env.obstacle_moved() - moved) < 1e-9 and env._check_success() is want
    # the detour passes the obstacle on the robot's side, clear of it
    path = env.path()
    assert len(path) == 4 and all(p[0] < o[0] - 0.1 for p in path[:3])


def test_square_success_is_robosuites():
    """Square's success test against robosuite's own NutAssemblySquare, the nut hand-placed at the
    same spots in both (on the peg, high on it, beside it, 2 cm off its axis)."""
    import robosuite
    from tasks.square import NUT_HH, TABLE_Z
    ours = tasks.make("square")
    ours.rng = np.random.default_rng(0)
    ours.reset()
    theirs = robosuite.make("NutAssemblySquare", robots="Panda", has_renderer=False, has_offscreen_renderer=False,
                            use_camera_obs=False)
    theirs.reset()
    peg = ours.peg_pos()
    np.testing.assert_allclose(peg, theirs.sim.data.body_xpos[theirs.peg1_body_id])
    rest = TABLE_Z + NUT_HH + 0.001
    cases = {"on the peg": ([*peg[:2], rest], True), "high on the peg": ([*peg[:2], TABLE_Z + 0.06], False),
             "beside the peg": ([peg[0] + 0.04, peg[1], rest], False), "2 cm off": ([peg[0], peg[1] + 0.02, rest], True)}
    for name, (pos, want) in cases.items():
        for env, joint in ((ours, ours.objects["square_nut"].joints[0]), (theirs, theirs.nuts[0].joints[0])):
            env.sim.data.set_joint_qpos(joint, np.array([*pos, 1, 0, 0, 0]))
            env.sim.forward()
        assert ours._check_success() is want and bool(theirs._check_success()) is want, name
