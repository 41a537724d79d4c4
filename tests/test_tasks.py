"""tasks/: each scripted expert succeeds on seeded episodes, its plan fires in order, and
the success tests reject hand-placed failures."""
import numpy as np
import pytest

import tasks


@pytest.mark.parametrize("name", tasks.names())
def test_expert_succeeds_and_plan_fires_in_order(D, name):
    env = None
    for seed in (0, 1):
        ep, env = D.run_episode(name, seed, env=env)
        assert ep["success"], f"{name} expert failed on seed {seed}"
        firsts = [int(np.argmax(v)) if v.any() else -1 for v in ep["signals"].values()]
        assert min(firsts) >= 0 and firsts == sorted(firsts), (name, firsts)
        assert ep["signals"][list(ep["signals"])[-1]][-1] == 1  # last step = task success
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
    from tasks.three_piece_assembly import P1_HH, P2_HH, STACK_DZ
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
