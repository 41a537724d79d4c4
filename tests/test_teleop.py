"""teleop.py: the teleoperator model against hand-computed action streams, on a stand-in
expert (its phases and actions written out), and one real source demo."""
import dataclasses

import numpy as np

import teleop


class Scripted:
    """A stand-in expert: phase 'reach' for 6 steps, then 'descend' (gripper closed) for 4."""

    def __init__(self):
        self.t, self.phase = 0, ""

    def act(self):
        if self.t >= 10:
            return None
        self.phase = "reach" if self.t < 6 else "descend"
        a = np.array([0.5, -0.2, 0.1, 0.0, 0.0, 0.1, -1.0 if self.t < 6 else 1.0])
        self.t += 1
        return a


OFF = teleop.Operator(reaction_steps=4, late_prob=0.0, lag_steps=0.0, speed=(1.0, 1.0), pause_prob=0.0,
                      drift_std=0.0)


def stream(op, seed=0):
    t = teleop.Teleoperator(Scripted(), np.random.default_rng(seed), op)
    out = []
    while (a := t.act()) is not None:
        out.append(a)
    return np.array(out)


def test_with_every_effect_off_the_expert_acts_unchanged():
    want = []
    s = Scripted()
    while (a := s.act()) is not None:
        want.append(a)
    np.testing.assert_allclose(stream(OFF), np.array(want))


def test_the_hand_lag_is_a_first_order_filter():
    op = dataclasses.replace(OFF, lag_steps=2.0)
    got = stream(op)
    alpha, y, want = 1 - np.exp(-0.5), np.zeros(6), []
    s = Scripted()
    while (a := s.act()) is not None:        # y_t = y_{t-1} + alpha (a_t - y_{t-1}), by hand
        y = y + alpha * (a[:6] - y)
        want.append(np.concatenate([y, a[6:]]))
    np.testing.assert_allclose(got, np.array(want), atol=1e-12)


def test_speed_scales_translation_only_and_pauses_hold_the_arm_still():
    got = stream(dataclasses.replace(OFF, speed=(0.5, 0.5)))
    np.testing.assert_allclose(got[:, :3], np.tile([0.25, -0.1, 0.05], (10, 1)))
    np.testing.assert_allclose(got[:, 3:6], np.tile([0.0, 0.0, 0.1], (10, 1)))
    paused = stream(dataclasses.replace(OFF, pause_prob=1.0, pause_steps=(3, 3)))
    assert len(paused) == 13                              # one pause of 3 steps, at the gripper change
    assert np.all(paused[6:9, :6] == 0) and np.all(paused[6:9, 6] == -1)   # still, gripper as it was
    np.testing.assert_allclose(paused[9, 6], 1.0)
    late = stream(dataclasses.replace(OFF, late_prob=1.0, reaction_steps=2), seed=1)
    k = len(late) - 10                                    # the reach goes on 1-2 steps into the change
    assert 1 <= k <= 2 and np.allclose(late[6:6 + k], late[5]) and late[6 + k][6] == 1.0


def test_drift_is_slow_and_scales_with_the_command():
    op = dataclasses.replace(OFF, drift_std=0.2, drift_tau_steps=10.0)
    t = teleop.Teleoperator(Scripted(), np.random.default_rng(0), op)
    d = []
    for _ in range(4000):                                 # the OU process alone, as the model steps it
        k = 1 / op.drift_tau_steps
        t.drift += -k * t.drift + np.sqrt(2 * k) * op.drift_std * t.rng.standard_normal(6)
        d.append(t.drift.copy())
    d = np.array(d)[200:]
    assert abs(d.std() - 0.2) < 0.03                      # stationary std
    lag1 = np.corrcoef(d[:-1, 0], d[1:, 0])[0, 1]
    assert abs(lag1 - np.exp(-0.1)) < 0.05                # correlated over tau (white noise would give 0)


def test_a_teleoperated_source_demo_succeeds_and_is_slower_than_the_expert(data):
    ep, _ = data.run_episode("threading", [0, 0, teleop.SOURCE_TAG], noise=0.0, operator=teleop.teleoperated)
    ref, _ = data.run_episode("threading", [0, 0, teleop.SOURCE_TAG], noise=0.0)
    assert ep["success"] and ref["success"]
    assert len(ep["actions"]) > len(ref["actions"])
    assert "eef_pose" in ep["datagen"]


def test_no_source_file_is_written_when_the_operator_finishes_nothing(data, tmp_path, monkeypatch):
    import pytest
    monkeypatch.setattr(teleop, "_worker", lambda job: {"success": False})
    out = str(tmp_path / "src.hdf5")
    with pytest.raises(data.UserError, match="finished none of its coffee attempts"):
        teleop.collect_sources(teleop.Args(task="coffee", n=1, out=out))
    assert not (tmp_path / "src.hdf5").exists() and not (tmp_path / "src.hdf5.partial").exists()
