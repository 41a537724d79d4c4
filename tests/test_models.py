"""03_cvae.py, 04_policy.py, 05_train.py: densities against torch.distributions, the
cyclical schedule against its formula, the planner's modes, a tiny joint training run,
bit-for-bit resume after a crash, and checkpoints loading in a fresh process."""
import importlib
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.distributions as td

from common import cli
from encoders import bc_encoder

from conftest import ROOT

cvae = importlib.import_module("03_cvae")
gmm_rnn = importlib.import_module("04_policy")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")


def mixture(logits, mu, scale):
    return td.MixtureSameFamily(td.Categorical(logits=logits), td.Independent(td.Normal(mu, scale), 1))


def test_gmm_kl_single_sample_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    B, K, Z = 3, 4, 5
    q_mu, q_logvar = torch.randn(B, Z, generator=g), torch.randn(B, Z, generator=g) * 0.3
    logits, p_mu, p_logvar = torch.randn(B, K, generator=g), torch.randn(B, K, Z, generator=g), torch.randn(B, K, Z, generator=g) * 0.3
    q = td.Independent(td.Normal(q_mu, torch.exp(0.5 * q_logvar)), 1)
    p = mixture(logits, p_mu, torch.exp(0.5 * p_logvar))
    # per sample: the estimate is exactly log q(z) - log p(z)
    z = q.sample((7,), )                                                     # (7, B, Z)
    ours = torch.stack([cvae.kl_single_sample(zi, q_mu, q_logvar, logits, p_mu, p_logvar) for zi in z])
    torch.testing.assert_close(ours, q.log_prob(z) - p.log_prob(z), rtol=1e-5, atol=1e-5)
    # in expectation: our estimator over many samples vs an independent Monte Carlo estimate
    n = 40_000
    z1 = q_mu + torch.exp(0.5 * q_logvar) * torch.randn(n, B, Z, generator=g)
    ours_mc = cvae.kl_single_sample(z1.flatten(0, 1), q_mu.repeat(n, 1), q_logvar.repeat(n, 1), logits.repeat(n, 1),
                                 p_mu.repeat(n, 1, 1), p_logvar.repeat(n, 1, 1)).view(n, B).mean(0)
    z2 = q.sample((n,))
    ref = (q.log_prob(z2) - p.log_prob(z2)).mean(0)
    assert torch.all(ref > 0)
    torch.testing.assert_close(ours_mc, ref, rtol=0.03, atol=0.05)


def test_policy_gmm_log_likelihood_matches_torch_distributions():
    torch.manual_seed(0)
    head = gmm_rnn.GMMHead(16, act_dim=7, modes=5, min_std=1e-4)
    h, a = torch.randn(4, 3, 16), torch.rand(4, 3, 7) * 2 - 1
    logits, mu, std = head(h)
    assert torch.all(mu.abs() < 1) and torch.all(std >= 1e-4)
    ref = mixture(logits, mu, std).log_prob(a)
    torch.testing.assert_close(gmm_rnn.gmm_log_prob(a, logits, mu, std), ref, rtol=1e-6, atol=1e-6)


def test_cyclical_beta_formula():
    # T = 100, M = 4 -> period 25; R = 0.5 -> beta ramps over 12.5 steps then stays at max
    got = [cvae.cyclical_beta(s, 100, 4, 0.5, 2.0) for s in (0, 6, 12, 13, 24, 25, 30, 99)]
    want = [0.0, 2 * 6 / 12.5, 2 * 12 / 12.5, 2.0, 2.0, 0.0, 2 * 5 / 12.5, 2.0]
    np.testing.assert_allclose(got, want)


def test_planner_dual_latent_and_prior_mode():
    torch.manual_seed(0)
    net = cvae.Planner(obs_dim=6, n_sub=2, cfg=cvae.Args(latent=8, modes=3, hidden=(16, 16)))
    s, g, sub = torch.randn(5, 6), torch.randn(5, 6), torch.randn(5, 2, 6)
    l, loss, info, recon = net(s, g, sub, beta=0.5)
    assert l.shape == (5, 8) and recon.shape == (5, 2, 6)                    # one latent, both subgoals
    torch.testing.assert_close(loss, info["recon"] + 0.5 * info["kl"])
    l_plan, dec = net.plan(s, g)
    logits, mu, _ = net.prior(net.condition(s, g))
    torch.testing.assert_close(l_plan, mu[torch.arange(5), logits.argmax(-1)])   # top mode's mean
    torch.testing.assert_close(dec, net.decode(l_plan, net.condition(s, g)))
    l_s, _ = net.plan(s, g, sample=True)                                     # the sampling option
    assert l_s.shape == l_plan.shape and not torch.allclose(l_s, l_plan)


def test_the_latent_the_policy_trains_on():
    """--train-latent: posterior (the policy's gradient reaches q), detached (it does not), prior
    (a sample of p(l | s_t, g): it does not depend on the subgoal, and its gradient reaches the
    prior); mode is the prior's top-mode mean, what a rollout acts on by default."""
    torch.manual_seed(0)
    net = cvae.Planner(obs_dim=6, n_sub=1, cfg=cvae.Args(latent=4, modes=3, hidden=(16,)))
    s, g, sub = torch.randn(64, 6), torch.randn(64, 6), torch.randn(64, 1, 6)
    grads = {}
    for latent in ("posterior", "detached", "prior", "mode"):
        net.zero_grad()
        torch.manual_seed(1)
        l, _, _, _ = net(s, g, sub, 1.0, latent)
        if l.requires_grad:
            l.pow(2).sum().backward()                           # a stand-in for the policy's loss
        grads[latent] = {k: sum(p.grad.abs().sum().item() for p in getattr(net, k).parameters() if p.grad is not None)
                         for k in ("posterior", "prior")}
        if latent in ("prior", "mode"):                         # the subgoal does not enter
            other = torch.randn(64, 1, 6)
            torch.manual_seed(1)
            l2, _, _, _ = net(s, g, other, 1.0, latent)
            torch.testing.assert_close(l, l2)
    assert grads["posterior"]["posterior"] > 0 and grads["posterior"]["prior"] == 0
    assert grads["detached"] == {"posterior": 0, "prior": 0}
    assert grads["prior"]["posterior"] == 0 and grads["prior"]["prior"] > 0
    logits, mu, _ = net.prior(net.condition(s, g))
    torch.testing.assert_close(net(s, g, sub, 1.0, "mode")[0], mu[torch.arange(64), logits.argmax(-1)])
    # a prior sample is a draw of the mixture: its mean and variance match torch.distributions'
    one = lambda x, n=20000: x[:1].expand(n, *x.shape[1:])
    torch.manual_seed(2)
    l = net(one(s), one(g), one(sub), 1.0, "prior")[0].detach()
    lg, mu1, lv = [x[0].detach() for x in net.prior(net.condition(s[:1], g[:1]))]
    mix = torch.distributions.MixtureSameFamily(torch.distributions.Categorical(logits=lg),
                                                torch.distributions.Independent(torch.distributions.Normal(mu1, torch.exp(0.5 * lv)), 1))
    se = (mix.variance / len(l)).sqrt()
    assert ((l.mean(0) - mix.mean).abs() < 5 * se).all()
    torch.testing.assert_close(l.var(0), mix.variance, rtol=0.1, atol=0)
    with pytest.raises(ValueError, match="policy_latent"):
        net(s, g, sub, 1.0, "postrior")


def test_image_modality_joint_loss_has_every_term():
    """Both cameras reach the planner (s_t, g, subgoals: (B, T, [n_sub,] C, 84, 84, 3)); the GAN
    term is on, and the VIP term applies to the time-I policy only (Sec. IV-B)."""
    torch.manual_seed(0)
    B, L = 2, 3
    frames = lambda *shape: torch.randint(0, 256, (*shape, 84, 84, 3), dtype=torch.uint8)
    for policy, n_sub, want in [("pds-l1", 2, {"recon", "kl", "gan", "policy_nll"}),
                                ("time-1", 1, {"recon", "kl", "gan", "vip", "policy_nll"})]:
        args = cli.override(training.Args(policy=policy, obs="image", image_encoder="joint"), {
            "planner": {"latent": 8, "modes": 3, "hidden": (16,), "gan_weight": 0.1},
            "policy_net": {"image_hidden": 16, "layers": 1, "modes": 2}})
        models = training.build_models(args, {"obs_dim": 20, "proprio_dim": 9})
        batch = {"s": frames(B, L, 2), "g": frames(B, L, 2), "sub": frames(B, L, n_sub, 2),
                 "actions": torch.rand(B, L, 7) * 2 - 1, "pad_mask": torch.ones(B, L, dtype=torch.bool), "vip": frames(4, B),
                 "obs": {"proprio": torch.randn(B, L, 9), "agentview_image": frames(B, L), "robot0_eye_in_hand_image": frames(B, L)}}
        loss, terms, d_loss = training.joint_loss(models, batch, 1.0, args)
        assert set(terms) == want, policy
        loss.backward()
        d_loss.backward()
        assert models["planner"].encoder.frame.net[0].weight.grad.abs().sum() > 0    # the shared encoder learns
        _, _, _, recon = models["planner"](batch["s"][:, 0], batch["g"][:, 0], batch["sub"][:, 0], 1.0)
        assert recon.shape == (B, n_sub, 2, 84, 84, 3)                                # both cameras decoded


def test_loss_guard_names_term_and_step(tmp_path):
    with pytest.raises(training.TrainingError, match=r"'kl' is nan at step 7"):
        training.check_terms({"recon": torch.tensor(1.0), "kl": torch.tensor(float("nan"))}, 7, str(tmp_path / "c.pt"))
    with pytest.raises(training.TrainingError, match=r"'recon' is 1e\+09 at step 3"):
        training.check_terms({"recon": torch.tensor(1e9)}, 3, str(tmp_path / "c.pt"))


def run_train(*extra, env=None):
    return subprocess.run([sys.executable, "05_train.py", *extra], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})})


def params(path):
    ck = torch.load(path, weights_only=True)   # plain state_dicts: no pickled classes
    return {f"{m}.{k}": v for m, sd in ck["models"].items() for k, v in sd.items()}, ck


@pytest.mark.slow
def test_tiny_training_resume_after_kill_and_fresh_process_load(coffee_file, tmp_path):
    path, _ = coffee_file
    common = ["--task", "coffee", "--policy", "pds-l1", "--dataset", path, "--steps", "30",
              "--ckpt-every", "10", "--log-every", "5", "--lr", "3e-3"]
    a = run_train(*common, "--run", str(tmp_path / "a"))
    assert a.returncode == 0, a.stderr[-2000:]
    # the loss falls
    import csv
    rows = list(csv.DictReader(open(tmp_path / "a" / "losses.csv")))
    assert float(rows[-1]["policy_nll"]) < float(rows[0]["policy_nll"]) - 1.0
    assert float(rows[-1]["recon"]) < float(rows[0]["recon"])
    assert (tmp_path / "a" / "losses.png").exists()
    # the validation NLL with the posterior's latent and with the two a rollout can act on
    valid = ("valid_nll_posterior", "valid_nll_mode", "valid_nll_sample")
    assert all(float(rows[-1][c]) < float(rows[0][c]) for c in valid)
    assert len({rows[-1][c] for c in valid}) == 3
    # a crash at step 25 (the last checkpoint is step 20), then --resume
    b = run_train(*common, "--run", str(tmp_path / "b"), env={"PDS_TEST_CRASH_AT": "25"})   # 05's crash_if_asked
    assert b.returncode != 0
    assert params(tmp_path / "b" / "checkpoint.pt")[1]["step"] == 20
    b2 = run_train(*common, "--run", str(tmp_path / "b"), "--resume")
    assert b2.returncode == 0, b2.stderr[-2000:]
    pa, ca = params(tmp_path / "a" / "checkpoint.pt")
    pb, cb = params(tmp_path / "b" / "checkpoint.pt")
    assert ca["step"] == cb["step"] == 30
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k                                  # bit for bit
    rows_b = list(csv.DictReader(open(tmp_path / "b" / "losses.csv")))
    assert [r["step"] for r in rows_b] == [r["step"] for r in rows]          # no duplicated log rows
    # rerunning without --resume on a finished run is a no-op; on an unfinished one, a clear error
    assert "complete" in run_train(*common, "--run", str(tmp_path / "a")).stdout
    # a fresh process loads the checkpoint and acts exactly as this one does
    code = ("import importlib, torch, numpy as np, sys; training = importlib.import_module('05_train');"
            "ag = importlib.import_module('06_eval').Agent(sys.argv[1]); import h5py;"
            "f = h5py.File(sys.argv[2]); o = {k: f['data/demo_0/obs'][k][5] for k in f['data/demo_0/obs']};"
            "g = {k: f['data/demo_0/obs'][k][-1] for k in f['data/demo_0/obs']};"
            "ag.reset(g); torch.manual_seed(0); print(repr(ag.act(o).tolist()))")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "a" / "checkpoint.pt"), path],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    import h5py
    with h5py.File(path) as f:
        o = {k: f["data/demo_0/obs"][k][5] for k in f["data/demo_0/obs"]}
        g = {k: f["data/demo_0/obs"][k][-1] for k in f["data/demo_0/obs"]}
    ag = evaluation.Agent(str(tmp_path / "a" / "checkpoint.pt"))
    ag.reset(g)
    torch.manual_seed(0)
    act = ag.act(o)
    assert act.shape == (7,) and np.all(np.abs(act) <= 1)
    np.testing.assert_allclose(eval(out.stdout.strip().splitlines()[-1]), act, atol=1e-6)


@pytest.mark.slow
def test_unknown_policy_and_missing_checkpoint_errors(tmp_path):
    r = run_train("--policy", "time-3", "--run", str(tmp_path / "x"))
    assert r.returncode == 2 and "unknown subgoal definition 'time-3'" in r.stderr
    with pytest.raises(Exception, match="no checkpoint at"):
        evaluation.Agent(str(tmp_path / "nothing.pt"))
    assert training.resolve(training.Args(policy="PDS-l1", task="Coffee_D0")) == training.Args(policy="pds-l1", task="coffee")


def synthetic_image_file(data, path, L=24):
    """Two demos of random frames and low-dim obs in the robomimic layout (a Coffee env_args)."""
    rng = np.random.default_rng(0)
    eps = []
    for i in range(2):
        obs = {"robot0_eef_pos": rng.normal(size=(L, 3)), "robot0_eef_quat": rng.normal(size=(L, 4)),
               "robot0_gripper_qpos": rng.normal(size=(L, 2)), "object": rng.normal(size=(L, 5)),
               **{k: rng.integers(0, 256, (L, 84, 84, 3), dtype=np.uint8) for k in data.IMAGE_KEYS}}
        eps.append({"obs": obs, "actions": rng.uniform(-1, 1, (L, 7)), "states": np.zeros((L, 3)),
                    "rewards": np.zeros(L), "dones": np.eye(1, L, L - 1)[0], "model_file": "",
                    "signals": {"a": (np.arange(L) >= 10).astype(int)}, "plan": [["a", "do a"]], "success": True})
    data.write_dataset(path, eps, {"env_name": "Coffee_D0"}, valid_frac=0.5)
    return eps


@pytest.mark.slow
def test_image_run_starts_from_the_vip_encoder_and_acts(data, tmp_path):
    """Synthetic frames: 02 labels with a (3-step) VIP embedder and keeps its weights; a
    2-step image run of 05 (the joint encoders, the paper's) initialises the planner's shared
    encoder from them; the checkpoint acts on an image observation."""
    subgoals = importlib.import_module("02_subgoals")
    path = str(tmp_path / "img.hdf5")
    eps = synthetic_image_file(data, path)
    subgoals.label(path, subgoals.Args(vip_steps=3))
    vip = subgoals.vip.load_weights(subgoals.vip.weights_path(path))[0]
    run = str(tmp_path / "run")
    joint = dict(task="coffee", obs="image", image_encoder="joint", policy="pds-l1", dataset=path, steps=2, log_every=1,
                 subgoals={"vip_steps": 3})
    training.train(training.at_scale("course", run=run, **joint))
    w0 = vip["net.0.weight"]
    first = lambda r: torch.load(os.path.join(r, "checkpoint.pt"), weights_only=True)["models"]["planner"]["encoder.frame.net.0.weight"]
    assert (first(run) - w0).abs().max() < 0.01                          # two Adam steps away from VIP's
    fresh = cvae.Planner(10, 1, cvae.Args(), image=True, embed_dim=32).encoder.frame.net[0].weight
    assert (fresh - w0).abs().max() > 0.05                               # ... not from a fresh init
    # --resume on a run that has no checkpoint yet (how 06 and 07 make runs) starts from VIP too
    run_r = str(tmp_path / "run_resume")
    training.train(training.at_scale("course", run=run_r, resume=True, **joint))
    torch.testing.assert_close(first(run_r), first(run))
    ag = evaluation.Agent(os.path.join(run, "checkpoint.pt"))
    o = {k: v[3] for k, v in eps[0]["obs"].items()}
    ag.reset({k: v[-1] for k, v in eps[0]["obs"].items()})
    a = ag.act(o)
    assert a.shape == (7,) and ag.subgoal.shape == (1, 2, 2, 84, 84, 3)     # (B, n_sub, cameras, ...)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["bc", "frozen"])
def test_frozen_features_equal_the_encoder_on_fresh_frames_and_a_run_acts_on_them(data, tmp_path, kind):
    """The course image mode, with either frozen encoder (frozen: VIP's, the course's; bc: pretrained
    by behaviour cloning): the cached features of every frame are the encoder applied to that
    frame alone, camera by camera; a 3-step run trains on them with a state-sized batch, keeps the
    encoder in its checkpoint, and its Agent encodes a fresh observation's frames to the cached row;
    the goal baseline works the same way."""
    subgoals, vip = importlib.import_module("02_subgoals"), importlib.import_module("encoders.vip")
    path = str(tmp_path / "img.hdf5")
    eps = synthetic_image_file(data, path)
    frozen = dict(task="coffee", obs="image", dataset=path, steps=3, log_every=1, subgoals={"vip_steps": 3},
                  bc={"updates": 3}, image_encoder=kind)
    args = training.at_scale("course", policy="pds-l1", run=str(tmp_path / "pds"), **frozen)
    assert training.at_scale("course", obs="image").image_encoder == "frozen" and training.mode(args) == "features"
    ckpt = training.train(args)
    made = bc_encoder.weights_path(path) if kind == "bc" else vip.weights_path(path)
    weights = torch.load(made, weights_only=True)["encoder"]                 # what training made beside the data
    torch.testing.assert_close(bc_encoder.frozen_weights(args, path), weights)   # and reads back, not retrains
    enc = subgoals.FrameEncoder(32)
    enc.load_state_dict(weights)
    cache = vip.features(path, weights, path=bc_encoder.features_cache(args, path))
    assert os.path.exists(bc_encoder.features_cache(args, path))
    with torch.no_grad():   # the demo's frames one at a time, each camera on its own
        for n, ep in zip(sorted(cache), eps):
            one = lambda k, t: enc(torch.as_tensor(ep["obs"][k][t:t + 1]))[0].numpy()
            ref = np.stack([np.concatenate([one(k, t) for k in data.IMAGE_KEYS]) for t in (0, 7, 23)])
            np.testing.assert_allclose(cache[n][[0, 7, 23]], ref, rtol=1e-4, atol=1e-5)
    ck = torch.load(ckpt, weights_only=True)
    for k, w in weights.items():
        torch.testing.assert_close(ck["models"]["frames"][f"frame.{k}"], w)   # the encoder the features came from
    assert ck["dims"]["obs_dim"] == 2 * 32                                   # both cameras' features
    ag = evaluation.Agent(ckpt)
    assert ag.mode == "features" and not ag.image
    o = {k: v[7] for k, v in eps[0]["obs"].items()}
    x, pol_obs = ag.inputs(o)
    st = ag.stats[vip.FEATURES]
    np.testing.assert_allclose(x.numpy(), (cache[sorted(cache)[0]][7] - st["mean"]) / st["std"], rtol=1e-4, atol=1e-4)
    assert pol_obs.shape == (2 * 32 + 9,)                                    # features, then proprio (eef pos, quat, gripper)
    ag.reset({k: v[-1] for k, v in eps[0]["obs"].items()})
    assert ag.act(o).shape == (7,) and ag.subgoal.shape == (1, 2, 64)        # decoded subgoal features
    goal = evaluation.Agent(training.train(training.at_scale("course", policy="goal", run=str(tmp_path / "goal"), **frozen)))
    goal.reset({k: v[-1] for k, v in eps[0]["obs"].items()})
    assert goal.act(o).shape == (7,)


def test_lstm_step_equals_nn_lstm_and_act_follows_the_training_distribution():
    torch.manual_seed(0)
    rnn = torch.nn.LSTM(6, 8, 2, batch_first=True)
    x = torch.randn(3, 4, 6)
    ref, (h_ref, c_ref) = rnn(x)
    state, outs = None, []
    with torch.no_grad():
        for t in range(4):
            h, state = gmm_rnn.lstm_step(rnn, x[:, t], state)
            outs.append(h)
    torch.testing.assert_close(torch.stack(outs, 1), ref.detach(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(state[0], h_ref.detach(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(state[1], c_ref.detach(), rtol=1e-5, atol=1e-6)
    # act() over 12 steps: the LSTM restarts at step 10, so step 11 sees only steps 10-11
    pol = gmm_rnn.Policy(obs_dim=4, cond_dim=2, cfg=gmm_rnn.Args(hidden=8, layers=2, modes=3, seq_len=10))
    obs, cond = torch.randn(12, 4), torch.randn(12, 2)
    for t in range(12):
        a = pol.act(obs[t], cond[t])
    (logits, mu, _), _ = pol.distribution(obs[None, 10:], cond[None, 10:])
    assert min(np.abs(a - m.numpy()).max() for m in mu[0, -1].detach()) < 1e-3   # one of the last step's modes


@pytest.mark.slow
def test_planner_and_policy_chapters_run_standalone(coffee_file):
    subgoals = importlib.import_module("02_subgoals")
    path, _ = coffee_file
    subgoals.label(path, subgoals.Args(vip_steps=20))     # the chapters read whatever labels the sidecar holds
    r = subprocess.run([sys.executable, "03_cvae.py", path, "--steps", "5", "--batch", "32"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "subgoal MSE" in r.stdout, r.stderr[-1500:]
    r = subprocess.run([sys.executable, "04_policy.py", path, "--steps", "3", "--hidden", "32"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "action NLL" in r.stdout, r.stderr[-1500:]
    r = subprocess.run([sys.executable, "03_cvae.py"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "labelled dataset" in r.stderr


@pytest.mark.slow
def test_fig4_inversion_decoder_and_panels(data, tmp_path, monkeypatch):
    """Fig. 4(a)'s parts on synthetic frames: the inversion decoder learns (its error on the training
    frames falls), reads only the agentview half of a features vector, and a row shows the labelled
    real subgoal frame, its inversion and the planner's decoded prediction for each subgoal."""
    fig4, vip = importlib.import_module("paper.fig4"), importlib.import_module("encoders.vip")
    path = str(tmp_path / "img.hdf5")
    eps = synthetic_image_file(data, path)
    run = str(tmp_path / "pds")
    ckpt = training.train(training.at_scale("course", task="coffee", obs="image", policy="pds-l1", dataset=path, run=run,
                                            steps=2, subgoals={"vip_steps": 3}, bc={"updates": 3}))
    agent = evaluation.Agent(ckpt)
    weights = agent.models["frames"].frame.state_dict()
    f = np.arange(64.0)
    np.testing.assert_array_equal(fig4.agentview(f), np.arange(32.0))          # [agentview 32 | eye-in-hand 32]
    feats = vip.features(path, weights)
    frames = np.concatenate([ep["obs"]["agentview_image"] for ep in eps])
    X = fig4.agentview(np.concatenate([feats[n] for n in sorted(feats, key=data.demo_sort_key)]))
    def err(got):   # on the frames it was fitted to; a features vector's eye-in-hand half must not matter
        dec = fig4.inverse_fn(got)
        np.testing.assert_array_equal(dec(np.concatenate([X[0], X[0]])), dec(np.concatenate([X[0], 0 * X[0]])))
        return np.mean([(dec(np.concatenate([x, x])) - fr / 255.0) ** 2 for x, fr in zip(X[:4], frames[:4])])
    short, longer = fig4.train_inverse(frames[:4], X[:4], 1), fig4.train_inverse(frames[:4], X[:4], 80)
    assert err(longer) < 0.9 * err(short)
    decode = fig4.inverse(path, weights, 2)
    assert os.path.exists(str(tmp_path / "img.inverse.pt"))
    demo = {**data.load_demos(path, data.LOW_DIM_KEYS + data.IMAGE_KEYS, "all")["demo_0"], "name": "demo_0"}
    row = fig4.panels(agent, demo, 5, decode)
    idx = importlib.import_module("02_subgoals").load_labels(path, ["time-1", "language-1"])["demo_0"][5]
    assert [t for t, _ in row][::3] == [f"time-1: real g(s_t) = frame {idx[0]}", f"language-1: real g(s_t) = frame {idx[1]}"]
    np.testing.assert_array_equal(row[0][1], eps[0]["obs"]["agentview_image"][idx[0]] / 255.0)
    assert all(im.shape == (84, 84, 3) and 0 <= im.min() and im.max() <= 1 for _, im in row)
    monkeypatch.setattr(fig4, "checkpoint", lambda task, policy, threads=0: ckpt)
    out = fig4.figure(fig4.Args(policies="pds-l1", inverse_steps=2, out=str(tmp_path / "fig.png")))
    assert os.path.getsize(out) > 0
