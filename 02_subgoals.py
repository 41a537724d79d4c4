"""02 - Subgoal definitions (paper Sec. IV-A), UVD on VIP frame embeddings, subgoal variance.

Given a subgoal definition c, every state s_t of a demo gets a future state of the same
demo as its subgoal, g_c(s_t) = s_{idx[t]} (Sec. III). This chapter computes idx for each
definition of Sec. IV-A, and how consistent each is across demos (the subgoal variance of
Sec. V-B; its Eq. 3 was lost from the paper's text, docs/subgoals.md reconstructs it).
The visual definitions are chosen on agentview frames for every dataset, a state-only
one included (encoders/vip.py renders its frames from the stored states), as the paper's are.

Sections
  1. Definitions   goal, time-I (Eq. 8), time-II (Eq. 9), language-I, visual-I (UVD), visual-II
                   (Eq. 10); `parts`: what each of the ten policies conditions on
  2. UVD           distance-to-goal curve, RBF kernel smoothing, turning points
  3. Embeddings    VIP on frames (encoders/vip.py), or the normalised state when asked
  4. Labelling     definitions -> a sidecar HDF5 next to the dataset (`label`; its file: common/sidecar.py);
                   our rules for K and delta
  5. Variance      Eq. 3 (reconstructed) per definition and camera, table + bar plot (`variance`)
  6. Timeline      one demo's subgoal boundaries per definition, with frames (`plot`)

Run (100 Coffee demos, state-only, a 2-core laptop CPU)
  python 02_subgoals.py label data/coffee.hdf5      # ~4 min (frames rendered, VIP trained) -> data/coffee.subgoals.hdf5
  python 02_subgoals.py variance data/coffee.hdf5   # ~20 s: table + data/coffee.variance.png
  python 02_subgoals.py plot data/coffee.hdf5 --demo 0   # data/coffee.timeline_demo_0.png

Imports 01_data.py and encoders/vip.py; imported by 03_cvae.py and later chapters.
"""
import importlib
import os
from dataclasses import dataclass, field
from typing import Annotated

import h5py
import numpy as np
import tyro
from sklearn.cluster import KMeans

from common import artifacts, cli
from common.sidecar import load_labels, sidecar_info, sidecar_path, write_sidecar  # noqa: F401 (the labels' file)
from encoders import vip

data = importlib.import_module("01_data")


@dataclass
class Args:
    """The subgoal definitions' parameters, each the paper's (or its source's) default, once.
    05_train.py nests this as `--subgoals.*`."""
    n: cli.Count = 10
    """time-I step interval (Eq. 8: n = 10)"""
    segments: cli.Natural = 0
    """time-II: K equal segments per demo (Eq. 9); 0: our rule, one more than the most subgoals per demo of
    visual-I or language-I (the paper gives no K, only that time-II has the most subgoals, Sec. V-D)"""
    uvd_gamma: cli.Positive = 0.08
    """UVD RBF kernel-regression bandwidth (UVD code default)"""
    min_interval: cli.Count = 18
    """UVD minimum subgoal interval (UVD code default)"""
    delta: cli.Natural = 0
    """visual-II minimum temporal gap between selected subgoals (Eq. 10); 0: our rule, half the median gap
    between consecutive visual-I subgoals (the paper gives no value)"""
    embedder: str = "auto"
    """vip or auto (VIP on agentview frames; a state-only file's frames are rendered from its states) |
    state (normalised eef + object state, not the paper's) | a FrameEncoder weights file"""
    vip_steps: cli.Count = 1500
    """VIP embedder training steps (ours: the official weights cannot be downloaded)"""
    vip_batch: cli.Count = 24
    """VIP embedder: (start, t, t+1, end) tuples per step"""
    vip_dim: cli.Count = 32
    """VIP embedding size (also the image planner's shared encoder, which starts from it)"""
    vip_lr: cli.Positive = 3e-4
    """VIP embedder Adam learning rate"""
    vip_gamma: cli.NonNegative = 0.98
    """VIP discount gamma (Ma et al. 2023)"""
    workers: cli.Count = 2
    """processes that render a state-only file's frames (the labels do not depend on it)"""
    seed: cli.Natural = 0
    """seed of visual-II's K-means and of the VIP embedder's training (not the policy's training seed)"""


@dataclass
class Label:
    """`label`: every definition's subgoal indices -> a sidecar HDF5 beside the dataset."""
    dataset: cli.DatasetPath
    """dataset path (robomimic / MimicGen layout); a state-only file labels in seconds"""
    subgoals: Annotated[Args, tyro.conf.OmitArgPrefixes] = field(default_factory=Args)   # --n, not --subgoals.n
    device: str = "cpu"
    """cpu | cuda"""


@dataclass
class Variance:
    """`variance`: the subgoal variance of each definition (Eq. 3, reconstructed), table + bar plot."""
    dataset: cli.DatasetPath
    eps: cli.NonNegative = 0.0
    """grouping threshold in embedding space (0: the median nearest-neighbour distance)"""


@dataclass
class Plot:
    """`plot`: one demo's subgoal frames per definition, as a timeline PNG."""
    dataset: cli.DatasetPath
    demo: cli.Natural = 0
    """demo index"""


SINGLE = ["goal", "time-1", "time-2", "visual-1", "visual-2", "language-1"]
DUAL = {"pds-t2": "time-2", "pds-v1": "visual-1", "pds-v2": "visual-2", "pds-l1": "language-1"}
POLICIES = SINGLE + list(DUAL)        # the ten policies of Table I, in its column order
# not in Table I: robomimic's BC-RNN-GMM at our sizes, the goal policy with its goal input removed (a
# diagnosis baseline, docs/diagnosis.md: if it fails too, the data or the task is the obstacle)
BASELINES = ["bc-rnn"]
ALIASES = {"goal-cond.": "goal", "goal-conditioned": "goal", "time-i": "time-1", "time-ii": "time-2",
           "visual-i": "visual-1", "visual-ii": "visual-2", "language-i": "language-1", "pds-i1": "pds-l1"}


def canonical(name):
    """Our spelling of a definition or policy name (the paper's are aliases), made once, at the CLI."""
    key = ALIASES.get(name.strip().lower(), name.strip().lower())
    if key not in POLICIES + BASELINES:
        raise data.UserError(f"unknown subgoal definition {name!r}; choose one of: {', '.join(POLICIES + BASELINES)}.")
    return key


def parts(policy):
    """The subgoal definitions a policy conditions on, in the planner's order: [] for the
    goal-conditioned baseline (no planner: it reads g) and for BC-RNN (no planner, no goal), [c] for a
    single definition, and [time-I, X] for a dual one (PDS: one latent, both reconstructed)."""
    if policy not in POLICIES + BASELINES:
        raise data.UserError(f"unknown policy {policy!r}; choose one of: {', '.join(POLICIES + BASELINES)} "
                        f"(the command line also takes the paper's spellings).")
    return [] if policy in ("goal", "bc-rnn") else ["time-1", DUAL[policy]] if policy in DUAL else [policy]


# ============================================================================ 1. Definitions
def from_boundaries(T, boundaries):
    """idx[t] = first boundary > t (the final frame always closes the list); idx[T-1] = T-1."""
    b = np.unique(np.clip(np.append(np.asarray(boundaries, int), T - 1), 0, T - 1))
    idx = b[np.searchsorted(b, np.arange(T), side="right").clip(max=len(b) - 1)]
    idx[T - 1] = T - 1
    return idx


def goal(T):
    """Goal-conditioned baseline: every state's 'subgoal' is the final state."""
    return np.full(T, T - 1)


def time_1(T, n):
    # Eq. (8): g(s_t) = s_{t+n}, clipped at the final state
    # BEGIN SOLUTION (assignment 1)
    return np.minimum(np.arange(T) + n, T - 1)
    # END SOLUTION


def time_2(T, K):
    # Eq. (9): g(s_t) = s_m, m = min{m in M | m > t}, M = K equal-interval time points
    # BEGIN SOLUTION (assignment 1)
    M = np.ceil(np.arange(1, K + 1) * T / K).astype(int) - 1
    return from_boundaries(T, M)
    # END SOLUTION


def language_1(T, signals, ordered=True):
    """Boundaries: for each plan step in order, the first frame (after the previous
    boundary) at which its predicate holds (MimicGen's subtask_term_signals). A file that
    did not record the plan order (HDF5 lists keys alphabetically; real MimicGen files)
    is ordered by each signal's first firing (`ordered=False`)."""
    # BEGIN SOLUTION (assignment 1)
    firsts = {k: np.flatnonzero(np.asarray(v)) for k, v in signals.items()}
    order = list(signals) if ordered else sorted(firsts, key=lambda k: firsts[k][0] if len(firsts[k]) else T)
    boundaries, last = [], -1
    for k in order:
        after = firsts[k][firsts[k] > last]
        if len(after):
            last = int(after[0])
            boundaries.append(last)
    return from_boundaries(T, boundaries)
    # END SOLUTION


def visual_1(embeddings, gamma, min_interval):
    # DEVIATION (UVD paper vs code): UVD's code labels a subgoal frame with itself; the
    # contract here (docs/subgoals.md) is idx[t] > t, so a subgoal frame points to the next one.
    return from_boundaries(len(embeddings), uvd(embeddings, gamma, min_interval))


def visual_2(per_demo_emb, per_demo_subgoals, delta, seed=0):
    """Eq. (10): K-means over all demos' visual-I subgoal embeddings, K = mean subgoal count;
    per demo, the frame nearest each centre mu_k, all kept >= delta frames apart."""
    names = list(per_demo_emb)
    pool = np.concatenate([per_demo_emb[n][per_demo_subgoals[n]] for n in names])
    K = min(max(1, int(round(np.mean([len(per_demo_subgoals[n]) for n in names])))), len(pool))
    centres = KMeans(n_clusters=K, n_init=10, random_state=seed).fit(pool).cluster_centers_
    out = {}
    for n in names:
        dist = np.linalg.norm(per_demo_emb[n][:, None, :] - centres[None], axis=-1)   # (T, K)
        chosen = []
        for k in np.argsort(dist.min(0)):                                  # best-matched centres first
            for t in np.argsort(dist[:, k]):                               # arg min_s ||s - mu_k|| ...
                if all(abs(int(t) - c) >= delta for c in chosen):          # ... s.t. ||g_i - g_j|| >= delta
                    chosen.append(int(t))
                    break
        out[n] = from_boundaries(len(dist), chosen)
    return out


# ============================================================================ 2. UVD
def rbf_smooth(y, gamma):
    """Nadaraya-Watson kernel regression over the frame index, K(i, j) = exp(-gamma (i-j)^2)."""
    # BEGIN SOLUTION (assignment 2)
    i = np.arange(len(y), dtype=float)
    W = np.exp(-gamma * (i[:, None] - i[None, :]) ** 2)
    return W @ y / W.sum(1)
    # END SOLUTION


def uvd(embeddings, gamma, min_interval):
    """Universal Visual Decomposer (Zhang et al. 2024), as its code does it: walk back from
    the final frame; on the prefix up to the current goal, smooth the distance to the goal
    embedding; the latest strict local maximum with more than min_interval frames on both
    sides is the previous subgoal. Returns sorted frame indices, ending with the last frame."""
    # BEGIN SOLUTION (assignment 2)
    e = np.asarray(embeddings, dtype=float)
    g = len(e) - 1
    subgoals = [g]
    while g > min_interval:
        d = rbf_smooth(np.linalg.norm(e[: g + 1] - e[g], axis=1), gamma)
        peaks = np.flatnonzero((d[1:-1] > d[:-2]) & (d[1:-1] > d[2:])) + 1   # strict local maxima
        peaks = peaks[(g - peaks > min_interval) & (peaks > min_interval)]
        if len(peaks) == 0:
            break
        g = int(peaks[-1])
        subgoals.append(g)
    return sorted(subgoals)
    # END SOLUTION


# ============================================================================ 3. Embeddings
FrameEncoder, vip_loss = vip.FrameEncoder, vip.vip_loss        # the encoder and its objective live in encoders/vip.py


def embeddings(demos, dataset, cfg, device="cpu"):
    """Per-demo embeddings for UVD and visual-II: VIP on the agentview frames (rendered from
    the stored states where a file has none), or, only when asked, the normalised state."""
    kind = "vip" if cfg.embedder == "auto" else cfg.embedder
    if kind == "state":
        # DEVIATION: the paper's visual subgoals are chosen on frames; this one on eef + object state
        return data.state_features(demos), "state"
    frames = vip.frames(dataset, list(demos), cfg.workers)
    if kind == "vip":
        enc = vip.encoder(dataset, frames, cfg, device)     # trained once per dataset and settings
    else:
        enc = FrameEncoder(cfg.vip_dim)
        enc.load_state_dict(vip.load_weights(kind)[0])
        enc = enc.to(device).eval()
    return {n: vip.embed_frames(enc, f, device) for n, f in frames.items()}, kind


# ============================================================================ 4. Labelling
VISUAL = ("visual-1", "visual-2")       # the definitions that need the frame embedder


def segments_rule(visual_1, language_1):
    """time-II's K when --segments is 0. DEVIATION (our rule, the paper gives no K): one more
    than the larger mean subgoal count per demo of visual-I and language-I, so that time-II
    has the most subgoals of the long-horizon definitions, as Sec. V-D says it has."""
    count = lambda idx: np.mean([len(np.unique(v)) for v in idx.values()])
    return int(np.ceil(max(count(visual_1), count(language_1)))) + 1


def delta_rule(uvd_points, min_interval):
    """visual-II's delta when --delta is 0. DEVIATION (our rule, the paper gives no value):
    half the median frame gap between consecutive visual-I subgoals, so two chosen frames
    are never closer than half a typical visual-I segment."""
    gaps = np.concatenate([np.diff(p) for p in uvd_points.values()])
    return max(1, int(round(0.5 * np.median(gaps)))) if len(gaps) else min_interval


def needs_embedder(defs, cfg):
    return any(c in VISUAL for c in defs) or ("time-2" in defs and cfg.segments == 0)


def fingerprint(dataset, cfg):
    """What the labels depend on: the dataset's content and every parameter of cfg but the worker count."""
    return {"dataset": artifacts.fingerprint(dataset), **{k: v for k, v in vars(cfg).items() if k != "workers"}}


def label_all(demos, dataset, cfg, defs=SINGLE, device="cpu"):
    """{definition: {demo: idx}} for the single definitions `defs` (a dual policy stacks two,
    see `parts`), plus the UVD subgoals, the embedder's name, the embeddings and the K and
    delta used. The embedder runs only if a definition in `defs` needs it."""
    out, uvd_points, emb, kind = {c: {} for c in ("goal", "time-1", "language-1")}, {}, {}, "none"
    for n, d in demos.items():
        T = len(d["actions"])
        out["goal"][n], out["time-1"][n] = goal(T), time_1(T, cfg.n)
        out["language-1"][n] = language_1(T, d["signals"], ordered=d.get("plan") is not None)
    if any(not d["signals"] for d in demos.values()):
        del out["language-1"]         # no plan signals: no language-I labels (never goal's, under its name)
    K, delta = cfg.segments, cfg.delta
    if needs_embedder(defs, cfg):
        emb, kind = embeddings(demos, dataset, cfg, device)
        out["visual-1"] = {}
        for n, d in demos.items():
            uvd_points[n] = uvd(emb[n], cfg.uvd_gamma, cfg.min_interval)
            out["visual-1"][n] = from_boundaries(len(d["actions"]), uvd_points[n])
        K = K or segments_rule(out["visual-1"], out["language-1"])
        delta = delta or delta_rule(uvd_points, cfg.min_interval)
        out["visual-2"] = visual_2(emb, uvd_points, delta, cfg.seed)
    if K:
        out["time-2"] = {n: time_2(len(d["actions"]), K) for n, d in demos.items()}
    return out, {"uvd_points": uvd_points, "embedder": kind, "embedding": emb, "segments": K, "delta": delta}


def label(dataset, cfg, device="cpu", defs=SINGLE):
    """The indices of `defs` (cfg: this chapter's Args) -> the sidecar; relabels only if
    stale or if a definition asked for is not there yet (the frame embedder then runs)."""
    with data.open_dataset(dataset):   # a missing or malformed dataset fails here, clearly
        pass
    path, fp = sidecar_path(dataset), fingerprint(dataset, cfg)
    up_to_date = lambda old: old is not None and old[0] == fp and set(defs) <= set(old[1])
    if up_to_date(sidecar_info(path)):  # read before locking: the file is replaced whole (common/sidecar.py), so a
        print(f"{path} is up to date")  # policy whose labels are there never waits on another's labelling (renders)
        return path
    with artifacts.locked(path):       # a second labeller waits, then finds the labels up to date
        old = sidecar_info(path)
        if up_to_date(old):
            print(f"{path} is up to date")
            return path
        if old is not None and old[0] != fp:
            print(f"{path} was made from another dataset or other parameters: labelling again")
        want = sorted(set(defs) | (set(old[1]) if old is not None and old[0] == fp else set()))
        demos = data.load_demos(dataset, ["robot0_eef_pos", "object"], "all")
        check_inputs(dataset, demos, defs, cfg)
        write_sidecar(path, fp, *label_all(demos, dataset, cfg, want, device))
    return path


def check_inputs(dataset, demos, defs, cfg):
    """A definition that needs what the dataset lacks is refused in one sentence naming it: language-I the
    plan's signals (datagen_info/subtask_term_signals), the frame embedder one stored state per action to
    render frames from (when the file stores no frames)."""
    lacking = [n for n, d in demos.items() if not d["signals"]]
    needs = "language-I labels" if "language-1" in defs else "time-II's rule for K (--segments 0)"
    if lacking and ("language-1" in defs or ("time-2" in defs and cfg.segments == 0)):
        raise data.UserError(f"{dataset}: {lacking[0]} (and {len(lacking) - 1} more demos) has no "
                             f"datagen_info/subtask_term_signals, which {needs} need; collect or generate the "
                             f"dataset with this project, or choose a policy without language-I (time-II: pass --segments).")
    if needs_embedder(defs, cfg) and cfg.embedder != "state" and not vip.has_frames(dataset):
        short = [f"{n} ({len(d['states'])} states, {len(d['actions'])} actions)" for n, d in demos.items()
                 if len(d["states"]) != len(d["actions"])]
        if short:
            raise data.UserError(f"{dataset}: {short[0]} has not one state per action, so its frames cannot be "
                                 f"rendered for the visual subgoals; remake the dataset, or choose a policy "
                                 f"without visual-I/II.")


# ============================================================================ 5. Variance
def similar_state_groups(feats, eps=0.0, stride=10):
    """Eq. (3), reconstructed (docs/subgoals.md), step 1: anchors every `stride` frames of every
    demo; each anchor's group holds, from every other demo, its nearest state if that is
    within eps in embedding space. eps <= 0 picks it from the data: the median distance
    from an anchor to its nearest state in another demo. Groups of < 3 are dropped."""
    nearest = []                                   # (anchor, [(demo, frame, distance)])
    for a in feats:
        for t in range(0, len(feats[a]), stride):
            d = {b: np.linalg.norm(f - feats[a][t], axis=1) for b, f in feats.items() if b != a}
            nearest.append(((a, t), [(b, int(v.argmin()), float(v.min())) for b, v in d.items()]))
    if eps <= 0:
        eps = float(np.median([min(r[2] for r in row) for _, row in nearest if row]))
    groups = [[anchor] + [(b, s) for b, s, d in row if d < eps] for anchor, row in nearest]
    return [g for g in groups if len(g) >= 3], eps


def subgoal_variance(groups, values, idx):
    """Eq. (3), reconstructed, step 2: per group, the per-element variance of the members'
    subgoals g(s) = values[demo][idx[demo][s]] about the group mean, averaged over elements;
    then averaged over groups."""
    per_group = [np.stack([values[b][idx[b][s]] for b, s in members]).reshape(len(members), -1)
                 .astype(np.float64).var(0).mean() for members in groups]
    return float(np.mean(per_group)) if per_group else float("nan")


CAMERAS = {"agentview": "agentview_image", "eye-in-hand": "robot0_eye_in_hand_image"}
PAPER_VARIANCE = {"time-1": 1540, "time-2": 447, "visual-1": 413, "visual-2": 363, "language-1": 280}  # Sec. V-B, MimicGen


def variance_values(demos, dataset):
    """The subgoal as Eq. 3 measures it, one column per view: each camera's frames, and
    "both" (the two frames side by side), which is the paper's image observation (Sec. III:
    agent-view and robot-hand-view images). A file without frames gets normalised state and,
    where labelling rendered them (encoders/vip.py), its agentview frames rendered from the stored states."""
    cols = {c: {n: d["obs"][k] for n, d in demos.items()} for c, k in CAMERAS.items()
            if k in next(iter(demos.values()))["obs"]}
    if len(cols) == 2:
        cols["both"] = {n: np.concatenate([cols["agentview"][n], cols["eye-in-hand"][n]], axis=2) for n in demos}
    if cols:
        return cols
    rendered = os.path.exists(vip.frames_path(dataset))
    return {"state": data.state_features(demos), **({"agentview": vip.frames(dataset, list(demos))} if rendered else {})}


def variance(dataset, eps=0.0):
    """Eq. 3 (reconstructed) for every single definition and view: printed, drawn, returned."""
    labels = {c: {n: idx[:, 0] for n, idx in load_labels(dataset, [c]).items()} for c in SINGLE}
    with data.open_dataset(dataset) as f:
        present = set(f["data"][data.check_layout(f)[0]]["obs"])
    demos = data.load_demos(dataset, ["robot0_eef_pos", "object"] + [k for k in CAMERAS.values() if k in present], "all")
    with h5py.File(sidecar_path(dataset), "r") as f:   # the embedding `label` used
        emb, kind = {n: f[f"embedding/{n}"][()] for n in demos}, f.attrs["embedder"]
    cols = variance_values(demos, dataset)
    unit = ("pixels (0-255)" + ("; agentview rendered from the states" if "agentview" in cols else "")
            if list(cols) != ["state"] else "normalised state") + ("; state column in normalised state" if len(cols) > 1 and "state" in cols else "")
    groups, eps = similar_state_groups(emb, eps)
    if not groups:
        raise data.UserError(f"no group of similar states within eps={eps:.3g}; raise --eps.")
    table = {col: {c: subgoal_variance(groups, values, labels[c]) for c in SINGLE} for col, values in cols.items()}
    head = list(table)[-1]                         # "both" when there are two cameras, else the agentview frames
    print(f"subgoal variance (Eq. 3, reconstructed), {unit}, {len(groups)} groups of states within "
          f"{eps:.3g} in {kind} embedding space; rows by the {head} column")
    print(f"  {'definition':12s}" + "".join(f"{col:>13s}" for col in table) + "  paper (MimicGen)")
    for c in sorted(SINGLE, key=table[head].get, reverse=True):
        print(f"  {c:12s}" + "".join(f"{table[col][c]:13.4g}" for col in table) + f"{PAPER_VARIANCE.get(c, '-'):>18}")
    plt = artifacts.pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.4))
    width = 0.8 / len(table)
    for j, (col, row) in enumerate(table.items()):
        ax.bar(np.arange(len(SINGLE)) + (j - (len(table) - 1) / 2) * width, [row[c] for c in SINGLE], width, label=col)
    if list(cols) != ["state"]:       # the paper's numbers are in pixels
        ax.plot([SINGLE.index(c) for c in PAPER_VARIANCE], list(PAPER_VARIANCE.values()), "kx", label="paper (MimicGen)")
    ax.set(xticks=np.arange(len(SINGLE)), xticklabels=SINGLE, ylabel="subgoal variance [" + ("normalised state" if list(cols) == ["state"] else "pixels (0-255)") + "]",
           title=os.path.basename(dataset))
    ax.legend(fontsize=8)
    fig.tight_layout()
    artifacts.save_figure(fig, os.path.splitext(dataset)[0] + ".variance.png", 110)
    return table


# ============================================================================ 6. Timeline
def plot_timeline(dataset, demo=0):
    """One demo's subgoal frames per definition (a dual's two in two colours), with thumbnails."""
    plt = artifacts.pyplot()
    with data.open_dataset(dataset) as f:
        failed = set(data.masks(f).get("failed", []))
        names = [n for n in data.check_layout(f) if n not in failed]   # the labelled ones
        if demo >= len(names):
            raise data.UserError(f"{dataset} has no demo {demo} (it has {len(names)}).")
        name, has_images = names[demo], "agentview_image" in f["data"][names[demo]]["obs"]
        d = data.load_demo(f, name, ["agentview_image"] if has_images else [])
    rows = {**{c: [c] for c in SINGLE}, **{p: parts(p) for p in DUAL}}   # a row per definition, duals as pairs
    idx = {c: load_labels(dataset, defs)[name] for c, defs in rows.items()}
    thumbs = sorted(set(np.unique(idx["visual-1"]).tolist()) | set(np.unique(idx["language-1"]).tolist()))
    fig = plt.figure(figsize=(12, 0.45 * len(rows) + (1.6 if has_images else 0.4)))
    top = 0.72 if has_images else 0.95
    ax = fig.add_axes([0.1, 0.08, 0.88, top - 0.1])
    for row, cols in enumerate(idx.values()):
        for j, color in zip(range(cols.shape[1]), ("tab:blue", "tab:orange")):
            ax.vlines(np.unique(cols[:, j]), row - 0.35 + 0.35 * j, row + 0.35 * (j if cols.shape[1] > 1 else 1),
                      color=color, lw=1.2)
    ax.set(yticks=range(len(rows)), yticklabels=list(rows), ylim=(len(rows) - 0.5, -0.5),
           xlim=(0, len(d["actions"]) - 1), xlabel="frame")
    if has_images:
        w = 0.88 / max(len(thumbs), 1)
        for k, t in enumerate(thumbs):
            a = fig.add_axes([0.1 + k * w, top + 0.02, w * 0.95, 0.95 - top - 0.02])
            a.imshow(d["obs"]["agentview_image"][t][::-1])   # flipped for display only
            a.set_title(str(t), fontsize=7)
            a.axis("off")
    fig.suptitle(f"{os.path.basename(dataset)} {name}: subgoal frames per definition "
                 f"(thumbnails at visual-I and language-I subgoals)", fontsize=9, y=0.995)
    return artifacts.save_figure(fig, os.path.splitext(dataset)[0] + f".timeline_demo_{demo}.png", 110)


def main(args):
    if isinstance(args, Label):
        return label(args.dataset, args.subgoals, args.device)
    return variance(args.dataset, args.eps) if isinstance(args, Variance) else plot_timeline(args.dataset, args.demo)


if __name__ == "__main__":
    cli.run(main, {"label": Label, "variance": Variance, "plot": Plot}, default="label")
