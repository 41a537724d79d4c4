"""tasks/lean_control.py computes robosuite's controller substeps itself: the simulation must not
change by a single bit. Envs step side by side, one through robosuite's own path (`lean=False`),
the others through the lean one: its plain numpy substep (`lean="python"`) and its compiled kernel
(`lean=True`, the default)."""
import numpy as np
import pytest

import tasks
from tasks import lean_control


PATHS = (False, "python", True)     # robosuite's, the numpy substep, the compiled one


def _pair(task, paths=(False, True)):
    Env, _ = tasks.get(task)
    envs = [Env(use_camera_obs=False, lean=lean) for lean in paths]
    for e in envs:
        e.rng = np.random.default_rng(7)
        e.reset()
    return envs


@pytest.mark.parametrize("task", ["coffee", "kitchen"])
@pytest.mark.parametrize("lean", PATHS[1:])
def test_random_actions_bitwise_equal(task, lean):
    """Saturating random actions with gripper changes: state, controls and observations equal."""
    envs = _pair(task, (False, lean))
    rng = np.random.default_rng(1)
    for t in range(40):
        a = np.concatenate([rng.uniform(-1.2, 1.2, 6), [1.0 if (t // 8) % 2 else -1.0]])
        (o0, r0, d0, _), (o1, r1, d1, _) = (e.step(a) for e in envs)
        assert np.array_equal(envs[0].sim.get_state().flatten(), envs[1].sim.get_state().flatten()), t
        assert np.array_equal(envs[0].sim.data.ctrl, envs[1].sim.data.ctrl), t
        assert all(np.array_equal(o0[k], o1[k]) for k in o0), t
        assert (r0, d0) == (r1, d1)
    assert envs[1]._lean_ids is not None and envs[0]._lean_ids is None   # the lean path ran, the other did not
    # the controller state robosuite reads at the next goal is the same too
    a0, a1 = (e.robots[0].composite_controller.part_controllers["right"] for e in envs)
    for k in ("ref_pos", "ref_ori_mat", "ref_pos_vel", "ref_ori_vel", "J_full", "joint_pos", "joint_vel",
              "mass_matrix", "torques", "origin_pos", "origin_ori"):
        assert np.array_equal(getattr(a0, k), getattr(a1, k)), k


def _equal(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b


@pytest.mark.parametrize("task", [pytest.param(t, marks=() if t == "coffee" else pytest.mark.slow) for t in tasks.names()])
def test_a_whole_expert_episode_is_robosuites_bit_for_bit_on_every_path(task, data):
    """Every task's scripted expert, once per path: the same states, observations, rewards, success, plan
    signals and datagen_info (the recorded controller targets), step for step."""
    envs = _pair(task, PATHS)
    eps = [data.run_episode(task, 0, env=e)[0] for e in envs]
    assert eps[0]["success"], task
    for lean, ep in zip(PATHS[1:], eps[1:]):
        for k in ("states", "actions", "rewards", "obs", "signals", "datagen", "success"):
            assert _equal(eps[0][k], ep[k]), (task, lean, k)
    assert envs[2].lean is True and envs[1].lean == "python"


def test_scripted_demo_bitwise_equal(data):
    """A whole scripted Coffee demo (grasps, contacts, the lid hinge) records the same states either way."""
    (e0, e1) = _pair("coffee")
    ep0, _ = data.run_episode("coffee", 3, env=e0)
    ep1, _ = data.run_episode("coffee", 3, env=e1)
    assert ep0["success"] and len(ep0["states"]) == len(ep1["states"])
    assert np.array_equal(ep0["states"], ep1["states"]) and np.array_equal(ep0["actions"], ep1["actions"])


def test_the_compiled_path_skips_only_the_robots_history():
    """The deliberate difference: on the compiled path the goal's substep does not record the robot's
    proprioceptive history (robosuite's energy integrals read it, nothing here does); the numpy path does,
    as robosuite does. The state and the controls are equal all the same."""
    envs = _pair("coffee", PATHS)
    rng = np.random.default_rng(3)
    acts = rng.uniform(-1, 1, (6, 7))
    for a in acts:
        for e in envs:
            e.step(a)
    assert len({e.sim.get_state().flatten().tobytes() for e in envs}) == 1
    (r0, r1, r2) = (e.robots[0] for e in envs)
    assert np.array_equal(r0.recent_actions.current, acts[-1]) and np.array_equal(r1.recent_actions.current, acts[-1])
    assert np.array_equal(r0.recent_ee_acc["right"].current, r1.recent_ee_acc["right"].current)
    # the first step went through robosuite (the lean ids are made there); none after it was recorded
    assert np.array_equal(r2.recent_actions.current, acts[0])


def test_other_configurations_fall_back():
    """A controller setup lean_control was not written for goes through robosuite."""
    env = _pair("coffee")[1]
    env.step(np.zeros(7))
    assert lean_control.supported(env)
    arm = env.robots[0].composite_controller.part_controllers["right"]
    arm.uncoupling = False
    assert not lean_control.supported(env)
    env.step(np.zeros(7))
    assert env._lean_ids is None


def test_the_environment_variable_picks_the_default_path(monkeypatch):
    """PDS_LEAN sets the path of an env made without `lean` (bench/cell_timings.py's --lean, for its workers);
    an unknown name is refused with the names it takes."""
    Env, _ = tasks.get("coffee")
    monkeypatch.delenv("PDS_LEAN", raising=False)
    assert Env(use_camera_obs=False).lean is True
    for name, lean in (("python", "python"), ("robosuite", False), ("compiled", True)):
        monkeypatch.setenv("PDS_LEAN", name)
        assert Env(use_camera_obs=False).lean == lean and Env(use_camera_obs=False, lean=True).lean is True
    monkeypatch.setenv("PDS_LEAN", "fast")
    with pytest.raises(ValueError, match="PDS_LEAN='fast' names no substep path"):
        Env(use_camera_obs=False)
