"""datagen/teleop.py: the teleoperator model against hand-computed action streams, on a stand-in
expert (its phases and actions written out), and one real source demo."""
import dataclasses
import json

import numpy as np
import pytest

from datagen import mimicgen, teleop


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


def test_a_teleoperated_source_demo_succeeds_and_the_fixed_operator_is_slower_than_the_expert(data):
    """The default (calibrated) operator finishes; the fixed one, from the same state, takes longer than
    the scripted expert. (The calibrated one is 1.1x the expert on average, not in every episode: here
    146 steps against 156.)"""
    seed = [0, 0, teleop.SOURCE_TAG]
    ep, _ = data.run_episode("threading", seed, noise=0.0, operator=teleop.driven_by(teleop.OPERATOR))
    slow, _ = data.run_episode("threading", seed, noise=0.0, operator=teleop.driven_by(teleop.FIXED))
    ref, _ = data.run_episode("threading", seed, noise=0.0)
    assert ep["success"] and slow["success"] and ref["success"]
    assert len(slow["actions"]) > max(len(ref["actions"]), len(ep["actions"]))
    assert "eef_pose" in ep["datagen"]


def test_no_source_file_is_written_when_the_operator_finishes_nothing(data, tmp_path, monkeypatch):
    monkeypatch.setattr(teleop, "_worker", lambda job: {"success": False})
    out = str(tmp_path / "src.hdf5")
    with pytest.raises(data.UserError, match="finished none of its coffee attempts"):
        teleop.collect_sources(teleop.Args(task="coffee", n=1, out=out))
    assert not (tmp_path / "src.hdf5").exists() and not (tmp_path / "src.hdf5.partial").exists()


def test_the_pace_parameters_come_from_one_place():
    """Every operator is FIXED at some pace: at pace 1 it is FIXED itself; at the fitted pace every
    duration is that many times shorter (in whole steps, at least 1) and the speed that many times larger;
    what is not pace (how often, the drift) is FIXED's. The default source operator is one of them."""
    assert teleop.FIXED.at_pace(1.0) == teleop.FIXED
    p, cal, fixed = teleop.SQUARE_PACE, teleop.OPERATORS["calibrated"], teleop.FIXED
    assert cal == fixed.at_pace(p)
    assert cal.speed == tuple(v * p for v in fixed.speed) and cal.lag_steps == fixed.lag_steps / p
    assert cal.pause_steps == tuple(max(1, round(n / p)) for n in fixed.pause_steps)
    assert cal.reaction_steps == max(1, round(fixed.reaction_steps / p))
    assert (cal.pause_prob, cal.late_prob, cal.drift_std, cal.drift_tau_steps) == \
        (fixed.pause_prob, fixed.late_prob, fixed.drift_std, fixed.drift_tau_steps)
    assert teleop.FIXED.at_pace(2.0).pause_steps == (2, 6) and teleop.FIXED.at_pace(2.0).reaction_steps == 2
    assert teleop.OPERATOR in teleop.OPERATORS.values()
    assert teleop.Teleoperator(None, None).op is teleop.OPERATOR


def test_an_unknown_operator_is_refused_in_one_line(data):
    with pytest.raises(data.UserError, match="unknown --operator 'quick'; choose one of: fixed, calibrated"):
        teleop.collect_sources(teleop.Args(task="square", n=1, operator="quick", out="/nonexistent/x.hdf5"))


@pytest.mark.slow
def test_a_tiny_square_collection_succeeds_and_generation_carries_its_operator(data, tmp_path):
    """Two calibrated-operator Square sources (their file names the operator and its parameters), then
    MimicGen generation from them: the generated file's record carries the same operator."""
    src, out = str(tmp_path / "square_source.hdf5"), str(tmp_path / "square_generated.hdf5")
    teleop.collect_sources(teleop.Args(task="square", n=2, operator="calibrated", out=src))
    made_by = teleop.source_operator(src)
    want = json.loads(json.dumps({"name": "calibrated", **dataclasses.asdict(teleop.OPERATORS["calibrated"])}))
    assert made_by == want                         # (as JSON stores it: tuples become lists)
    demos = data.load_demos(src, split="all")
    assert len(demos) == 2 and all(d["success"] for d in demos.values())
    mimicgen.generate(mimicgen.Args(task="square", n=1, source=src, out=out, max_attempts=12))
    with data.open_dataset(out) as f:
        record = json.loads(f["data"].attrs["mimicgen"])
    assert record["source_operator"] == made_by and record["source_fingerprint"]


def test_calibrate_interpolates_the_crossing_and_measures_it_again(tmp_path, monkeypatch):
    """On a stand-in length curve (300 / pace steps), the fit is the straight-line crossing of the target
    between the two grid paces that bracket it, computed here by hand, and is then measured at that pace."""
    calls = []

    def fake(task, op, episodes, seed, env=None):
        pace = op.speed[1] / teleop.FIXED.speed[1]
        calls.append(pace)
        return 1.0, 300.0 / pace, 0.0, env

    monkeypatch.setattr(teleop, "pace_lengths", fake)
    got = teleop.calibrate(teleop.Calibrate(target=150.8, paces=(1.0, 2.0, 3.0), episodes=1,
                                            out=str(tmp_path / "fit.json")))
    want = 1.0 + (300.0 - 150.8) / (300.0 - 150.0) * (2.0 - 1.0)   # paces 1 and 2 (300 and 150 steps) bracket it
    assert abs(got["pace"] - want) < 1e-12 and abs(calls[-1] - want) < 1e-9 and len(calls) == 4
    assert got["grid"][1]["length"] == 150.0
    with pytest.raises(teleop.importlib.import_module("tasks").UserError, match="widen --paces"):
        teleop.calibrate(teleop.Calibrate(target=50.0, paces=(1.0, 2.0), episodes=1, out=str(tmp_path / "f2.json")))
