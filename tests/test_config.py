"""One source of truth: each paper default lives once, in its chapter's Args; a flag set on
the command line reaches the model that is built; user errors are one line, bugs keep
their traceback."""
import ast
import dataclasses
import glob
import importlib
import json
import os
import subprocess
import sys

import pytest
import torch

from common import cli, records, scales
from conftest import ROOT

subgoals = importlib.import_module("02_subgoals")
cvae = importlib.import_module("03_cvae")
gmm_rnn = importlib.import_module("04_policy")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")
multitask = importlib.import_module("08_multitask")

# The paper's (or its sources') defaults, by the chapter whose Args owns them. The names
# in ALIASES are what the same number was called elsewhere before it had one home.
PAPER_DEFAULTS = {
    "02_subgoals.py": {"n": 10, "uvd_gamma": 0.08, "min_interval": 18,
                       "vip_steps": 1500, "vip_batch": 24, "vip_dim": 32, "vip_lr": 3e-4, "vip_gamma": 0.98},
    "03_cvae.py": {"latent": 64, "modes": 10, "hidden": (300, 400), "beta": 1.0, "cycles": 4, "ratio": 0.5,
                   "sigma": 0.1, "gan_weight": 1.0, "vip_weight": 1.0},
    "04_policy.py": {"hidden": 400, "image_hidden": 1000, "layers": 2, "modes": 5, "seq_len": 10,
                     "min_std": 1e-4, "eval_std": 1e-4, "image_feat": 64},
}
ALIASES = {"n": ["n"], "segments": ["segments", "K"], "uvd_gamma": ["gamma", "uvd_gamma"],
           "min_interval": ["min_interval"], "delta": ["delta"], "vip_steps": ["vip_steps", "steps"],
           "vip_batch": ["vip_batch", "batch"], "vip_dim": ["vip_dim", "dim", "embed_dim"], "vip_lr": ["vip_lr", "lr"],
           "vip_gamma": ["vip_gamma", "gamma"], "latent": ["latent"], "modes": ["modes", "gmm_modes", "n_modes"],
           "hidden": ["hidden", "planner_hidden"], "beta": ["beta", "beta_max"], "cycles": ["cycles", "M"],
           "ratio": ["ratio", "R"], "sigma": ["sigma"], "gan_weight": ["gan_weight"], "vip_weight": ["vip_weight"],
           "image_hidden": ["image_hidden"], "layers": ["layers", "num_layers"], "seq_len": ["seq_len"],
           "min_std": ["min_std", "MIN_STD"], "eval_std": ["eval_std", "LOW_NOISE_STD"], "image_feat": ["image_feat", "feat"]}


def literal(node):
    try:
        v = ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return None
    return tuple(v) if isinstance(v, list) else v


def same(a, b):
    return type(a) is not bool and type(b) is not bool and a == b


def places(files):
    """Every (file, line, name, value) where a number is bound to a name: defaults of
    function parameters, keyword arguments, literal positional arguments of the project's
    own functions (by parameter name), dict entries, assignments and class fields."""
    trees = {f: ast.parse(open(f).read()) for f in files}
    params = {}                                      # function or class name -> parameter names
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, ast.FunctionDef) and item.name == "__init__":
                        params[node.name] = [a.arg for a in item.args.args[1:]]
            elif isinstance(node, ast.FunctionDef) and node.name != "__init__":
                params.setdefault(node.name, [a.arg for a in node.args.args if a.arg != "self"])
    out = []
    for f, tree in trees.items():
        name = os.path.relpath(f, ROOT)
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.Lambda)):
                a = node.args
                pos = a.posonlyargs + a.args
                for arg, d in zip(pos[len(pos) - len(a.defaults):], a.defaults):
                    out.append((name, d.lineno, arg.arg, literal(d)))
                for arg, d in zip(a.kwonlyargs, a.kw_defaults):
                    if d is not None:
                        out.append((name, d.lineno, arg.arg, literal(d)))
            elif isinstance(node, ast.Call):
                for kw in node.keywords:
                    if kw.arg:
                        out.append((name, kw.value.lineno, kw.arg, literal(kw.value)))
                fn = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", None)
                for p, v in zip(params.get(fn, []), node.args):
                    if isinstance(v, ast.Constant):
                        out.append((name, v.lineno, p, literal(v)))
            elif isinstance(node, ast.Dict):
                for k, v in zip(node.keys, node.values):
                    if isinstance(k, ast.Constant) and isinstance(k.value, str):
                        out.append((name, v.lineno, k.value, literal(v)))
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
                out.append((name, node.lineno, node.target.id, literal(node.value)))
            elif isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        out.append((name, node.lineno, t.id, literal(node.value)))
    return out


def test_each_paper_default_is_defined_in_exactly_one_place():
    for chapter, defaults in PAPER_DEFAULTS.items():
        mod = importlib.import_module(chapter[:-3])
        got = {f.name: f.default for f in dataclasses.fields(mod.Args)}
        for k, v in defaults.items():
            assert same(tuple(got[k]) if isinstance(got[k], list) else got[k], v), (chapter, k, got[k], v)
    files = sorted(glob.glob(os.path.join(ROOT, "0*.py")) + [os.path.join(ROOT, "encoders/vip.py")] + glob.glob(os.path.join(ROOT, "tasks", "*.py"))
                   + glob.glob(os.path.join(ROOT, "bench", "*.py")))
    found = places(files)
    copies = []
    prefix = {"03_cvae.py": "planner.", "04_policy.py": "policy_net."}
    for chapter, defaults in PAPER_DEFAULTS.items():
        for k, v in defaults.items():
            where = [(f, line) for f, line, name, value in found if name in ALIASES[k] and same(value, v)]
            if prefix.get(chapter, "-") + k in scales.TABLE:   # a size of both scales: its one place is the table
                assert scales.PAPER[prefix[chapter] + k] == v and not where, (chapter, k, where)
                continue
            assert [f for f, _ in where].count(chapter) >= 1, (chapter, k)
            if len(where) != 1:             # the one place is the chapter's Args field
                copies.append(f"{k} = {v} in {where}")
    assert not copies, "paper defaults with a second copy:\n" + "\n".join(copies)


def test_the_checker_finds_a_second_copy():
    """The scan above would see the hard-coded numbers it exists to catch."""
    src = ("def time_1(T, n=10): pass\n"
           "spec = {'modes': 10}\n"
           "def cyclical_beta(step, total, cycles, ratio, beta_max): pass\n"
           "cyclical_beta(1, 2, 4, 0.5, 1.0)\n")
    path = os.path.join(ROOT, "tests", "_fake_chapter.py")
    try:
        with open(path, "w") as f:
            f.write(src)
        found = [(name, value) for _, _, name, value in places([path])]
    finally:
        os.remove(path)
    for want in [("n", 10), ("modes", 10), ("cycles", 4), ("ratio", 0.5), ("beta_max", 1.0)]:
        assert want in found, want


def test_one_scale_table_gives_both_scales_and_the_defaults_agree():
    paper, course = training.at_scale("paper"), training.at_scale("course")
    # the course is every cell's default, as on the command line; the paper's sizes are the model chapters' own
    assert course == training.Args() and training.Args().scale == scales.DEFAULT == "course"
    assert evaluation.Args() == evaluation.at_scale("course") and multitask.Args() == multitask.at_scale("course")
    assert paper.planner == cvae.Args() and paper.policy_net == gmm_rnn.Args() and paper.subgoals == subgoals.Args()
    assert (paper.steps, paper.demos, paper.batch, paper.lr) == (100_000, 1000, 100, 1e-4)
    # 06's and 08's rows: Sec. V-D's 5 x 100 rollouts, Sec. V-E's 300 rounds per task
    assert (evaluation.at_scale("paper").seeds, evaluation.at_scale("paper").rollouts) == (5, 100)
    assert (evaluation.Args().seeds, evaluation.Args().rollouts) == (3, 20)
    assert (multitask.at_scale("paper").seeds, multitask.at_scale("paper").rollouts, multitask.Args().rollouts) == (3, 100, 10)
    assert multitask.at_scale("paper").image_encoder == multitask.Args().image_encoder == "frozen"
    changed = {f.name for f in dataclasses.fields(training.Args) if getattr(paper, f.name) != getattr(course, f.name)}
    assert changed == {"scale", "steps", "lr", "demos", "batch", "image_encoder", "planner", "policy_net"}
    assert (paper.image_encoder, course.image_encoder) == ("joint", "frozen")
    assert course.planner == dataclasses.replace(cvae.Args(), hidden=(256, 256), gan_weight=0.0)
    assert course.policy_net == dataclasses.replace(gmm_rnn.Args(), hidden=256, image_hidden=400)
    # a flag overrides the scale: the command line starts from at_scale, then parses
    assert scales.from_argv(training.Args, ["--scale", "paper"]).steps == 100_000
    assert scales.from_argv(training.Args, []).steps == 5000 and scales.from_argv(evaluation.Sweep, ["--scale=paper"]).seeds == 5
    with pytest.raises(training.UserError, match="unknown scale 'huge'"):
        training.at_scale("huge")


def test_the_lab_scale_is_the_course_with_the_papers_demos_and_four_times_the_steps():
    lab, course = training.at_scale("lab"), training.at_scale("course")
    assert (lab.demos, lab.steps) == (training.at_scale("paper").demos, 4 * course.steps) == (1000, 20_000)
    assert dataclasses.replace(lab, demos=course.demos, steps=course.steps, scale="course") == course
    assert dataclasses.replace(evaluation.at_scale("lab"), demos=course.demos, steps=course.steps, scale="course") == evaluation.Args()
    # its own data file and run folder, so a lab cell never reads the course's 100 demos or checkpoint
    paths = training.with_paths(dataclasses.replace(lab, task="hammer_cleanup", threads=1))
    assert paths.dataset == os.path.join("data", "hammer_cleanup_lab.hdf5")
    assert paths.run == os.path.join("runs", "hammer_cleanup", "state", "lab", lab.policy)


def run(script, *args, code=None):
    cmd = [sys.executable, script, *args] if code is None else [sys.executable, "-c", code, *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"})


@pytest.mark.slow
def test_a_chapter_flag_on_the_command_line_reaches_the_built_model(coffee_file, tmp_path):
    path, _ = coffee_file
    common = ["--dataset", path, "--steps", "2", "--log-every", "1"]
    r = run("05_train.py", *common, "--run", str(tmp_path / "a"), "--planner.modes", "5", "--policy-net.modes", "3",
            "--planner.latent", "16", "--subgoals.n", "4")
    assert r.returncode == 0, r.stderr[-2000:]
    ck = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)
    assert ck["args"]["planner"]["modes"] == 5 and ck["args"]["policy_net"]["modes"] == 3
    # the prior's last layer: K (1 + 2 Z) outputs; the GMM head's: K (1 + 2 A)
    prior_out = [v for k, v in ck["models"]["planner"].items() if k.startswith("prior.net") and k.endswith("weight")][-1]
    assert prior_out.shape[0] == 5 * (1 + 2 * 16)
    assert ck["models"]["policy"]["head.out.weight"].shape[0] == 3 * (1 + 2 * 7)
    agent = evaluation.Agent(str(tmp_path / "a" / "checkpoint.pt"))                      # rebuilt from the stored config
    assert agent.models["planner"].prior.K == 5 and agent.models["policy"].head.K == 3
    assert agent.args.subgoals.n == 4
    # the labels the run trained on are time-I with n = 4 (Eq. 8): the sidecar was relabelled
    idx = subgoals.load_labels(path, ["time-1"])
    assert all((v[:-4, 0] == range(4, len(v))).all() for v in idx.values())
    # 06 takes the same flags and trains the cell it evaluates with them
    r = run("06_eval.py", *common, "--run", str(tmp_path / "b"), "--planner.modes", "5", "--seeds", "1",
            "--rollouts", "1", "--horizon", "3", "--workers", "1", "--results", str(tmp_path / "res"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "success" in r.stdout
    assert evaluation.Agent(str(tmp_path / "b" / "checkpoint.pt")).models["planner"].prior.K == 5
    # leave the shared file's labels at the defaults (the definitions without the frame embedder: the
    # others are relabelled by whichever test needs them, and VIP's 1500 steps are not paid here)
    subgoals.label(path, subgoals.Args(), defs=["goal", "time-1", "language-1"])


@pytest.mark.slow
def test_unknown_names_exit_2_with_one_line():
    for script, args, says in [("05_train.py", ["--policy", "visual-3"], "unknown subgoal definition 'visual-3'"),
                               ("06_eval.py", ["--task", "espresso"], "unknown task 'espresso'"),
                               ("06_eval.py", ["sweep", "--policies", "pds-x"], "unknown subgoal definition 'pds-x'"),
                               ("05_train.py", ["--scale", "huge"], "unknown scale 'huge'"),
                               ("02_subgoals.py", ["label", "/nonexistent.hdf5"], "no dataset at /nonexistent.hdf5")]:
        r = run(script, *args)
        assert r.returncode == 2, (script, args, r.stderr[-1500:])
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], (script, lines)


@pytest.mark.slow
def test_a_bug_inside_training_keeps_its_traceback(coffee_file, tmp_path):
    """A KeyError in the planner's loss is a bug, not a user's mistake: the traceback shows."""
    path, _ = coffee_file
    code = ("import importlib, runpy, sys\n"
            "cvae = importlib.import_module('03_cvae')\n"
            "def broken(*a): return {}['kl']\n"
            "cvae.kl_single_sample = broken\n"
            "sys.argv = ['05_train.py'] + sys.argv[1:]\n"
            "runpy.run_path('05_train.py', run_name='__main__')\n")
    r = run(None, "--dataset", path, "--steps", "2", "--run", str(tmp_path / "r"),
            code=code)
    assert r.returncode == 1
    assert "Traceback (most recent call last)" in r.stderr and "KeyError: 'kl'" in r.stderr
    assert "in broken" in r.stderr and "error: 'kl'" not in r.stderr


def test_the_repository_cites_only_its_own_design_notes():
    """Code and README cite docs/*.md files that exist; nothing outside docs/ cites a file
    a student who clones the repository does not have."""
    import re
    files = [f for f in glob.glob(os.path.join(ROOT, "**", "*.*"), recursive=True)
             if f.endswith((".py", ".md")) and os.sep + "docs" + os.sep not in f and os.sep + "." not in f]
    cited = set()
    for f in files:
        text = open(f, encoding="utf-8").read()
        assert "DESIGN" + ".md" not in text, f        # the working contract outside the repository
        cited |= set(re.findall(r"docs/([\w-]+\.md)", text))
    assert {"subgoals.md", "evaluation.md", "data.md", "scales.md", "names.md"} <= cited
    for name in cited:
        assert os.path.exists(os.path.join(ROOT, "docs", name)), name


def test_the_main_commands_key_is_the_committed_records():
    """The code computes the committed main-command records' key from the command line's defaults: a change to
    the configuration, its scales or the key's rules that would orphan those records fails here."""
    path = glob.glob(os.path.join(ROOT, "results", "cells", "coffee__state__pds-l1__course__9903207f__seed0.json"))
    assert path, "the committed main-command record is missing"
    rec = json.load(open(path[0]))
    args = evaluation.resolve_counts(training.resolve(scales.from_argv(evaluation.Args, [
        "--policy", "pds-l1", "--workers", str(rec["args"]["workers"]), "--threads", str(rec["args"]["threads"])])))
    args = dataclasses.replace(args, policy="pds-l1", workers=rec["args"]["workers"], threads=rec["args"]["threads"])
    outcome = {k: v for k, v in cli.outcome(args, ("seeds",)).items() if not (k in records.LATER and v == records.LATER[k])}
    outcome = json.loads(json.dumps({**outcome, "dataset_fingerprint": rec["outcome"]["dataset_fingerprint"]}))
    assert outcome == rec["outcome"] and cli.digest(outcome) == rec["key"] == "9903207f"
