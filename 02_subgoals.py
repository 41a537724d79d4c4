"""02 - Subgoal definitions (paper Sec. IV-A), UVD, a VIP frame embedder, subgoal variance.

Given a subgoal definition c, every state s_t of a demo gets a future state of the same
demo as its subgoal, g_c(s_t) = s_{idx[t]} (Sec. III). This chapter computes idx for
each definition of Sec. IV-A and for the dual pairs of PDS, and measures how consistent
each definition is across demos (the subgoal variance of Sec. V-B; the paper's Eq. 3 was
lost from its text, DESIGN.md section 4 reconstructs it).

Sections
  1. Definitions   goal, time-I (Eq. 8), time-II (Eq. 9), language-I, visual-I (UVD),
                   visual-II (K-means filter, Eq. 10), and the duals pds-t2/v1/v2/l1
  2. UVD           distance-to-goal curve, RBF kernel smoothing, turning points
  3. Embedders     a small conv encoder trained with the VIP objective; normalised state
  4. Labelling     all definitions -> a sidecar HDF5 next to the dataset (`label`)
  5. Variance      Eq. 3 (reconstructed) per definition and camera, table + bar plot (`variance`)
  6. Timeline      one demo's subgoal boundaries per definition, with frames (`plot`)

Run (times for 50 Coffee demos with images on a 2-core laptop CPU)
  python 02_subgoals.py label data/coffee_image.hdf5      # ~2.5 min (VIP training) -> data/coffee_image.subgoals.hdf5
  python 02_subgoals.py variance data/coffee_image.hdf5   # ~20 s: table + data/coffee_image.variance.png
  python 02_subgoals.py plot data/coffee_image.hdf5 --demo 0   # data/coffee_image.timeline_demo_0.png
  A state-only file (no frames) labels in seconds with the `state` embedder.

Imports 01_data.py; imported by 03_cvae.py and 05_train.py.
"""
import dataclasses
import importlib
import json
import os
import sys
from dataclasses import dataclass

import h5py
import numpy as np
import torch
import torch.nn as nn
from sklearn.cluster import KMeans
from tqdm import tqdm

D = importlib.import_module("01_data")


@dataclass
class Args:
    command: str = "label"
    """label | variance | plot"""
    dataset: str = ""
    """dataset path (robomimic / MimicGen layout)"""
    defs: str = "all"
    """comma-separated definition names, or all"""
    n: int = 10
    """time-I step interval (Eq. 8: n = 10)"""
    segments: int = 8
    """time-II: equal segments per demo (Eq. 9); the paper does not give K"""
    gamma: float = 0.08
    """UVD RBF kernel-regression bandwidth (UVD code default)"""
    min_interval: int = 18
    """UVD minimum subgoal interval (UVD code default)"""
    delta: int = 10
    """visual-II minimum temporal gap between selected subgoals (Eq. 10)"""
    embedder: str = "auto"
    """vip (train on agentview frames) | state (normalised object state) | auto | a weights file"""
    vip_steps: int = 1500
    """VIP training steps"""
    eps: float = 0.0
    """variance: grouping threshold in embedding space (0: the median nearest-neighbour distance)"""
    demo: int = 0
    """demo index for `plot`"""
    seed: int = 0
    """seed for K-means, VIP training and variance anchors"""
    device: str = "cpu"
    """cpu | cuda"""


SINGLE = ["goal", "time-1", "time-2", "visual-1", "visual-2", "language-1"]
DUAL = {"pds-t2": "time-2", "pds-v1": "visual-1", "pds-v2": "visual-2", "pds-l1": "language-1"}
ALIASES = {"goal-cond.": "goal", "goal-conditioned": "goal", "time-i": "time-1", "time-ii": "time-2",
           "visual-i": "visual-1", "visual-ii": "visual-2", "language-i": "language-1", "pds-i1": "pds-l1"}


def canonical(name):
    """Our spelling of a definition or policy name (the paper's are aliases)."""
    key = name.strip().lower()
    key = ALIASES.get(key, key)
    if key not in SINGLE and key not in DUAL:
        raise KeyError(f"unknown subgoal definition {name!r}; choose one of: {', '.join(SINGLE + list(DUAL))}")
    return key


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


def time_1(T, n=10):
    # Eq. (8): g(s_t) = s_{t+n}, clipped at the final state
    return np.minimum(np.arange(T) + n, T - 1)


def time_2(T, K=8):
    # Eq. (9): g(s_t) = s_m, m = min{m in M | m > t}, M = K equal-interval time points
    M = np.ceil(np.arange(1, K + 1) * T / K).astype(int) - 1
    return from_boundaries(T, M)


def language_1(T, signals, ordered=True):
    """Boundaries: for each plan step in order, the first frame (after the previous
    boundary) at which its predicate holds (MimicGen's subtask_term_signals). A file that
    did not record the plan order (HDF5 lists keys alphabetically; real MimicGen files)
    is ordered by each signal's first firing (`ordered=False`)."""
    firsts = {k: np.flatnonzero(np.asarray(v)) for k, v in signals.items()}
    order = list(signals) if ordered else sorted(firsts, key=lambda k: firsts[k][0] if len(firsts[k]) else T)
    boundaries, last = [], -1
    for k in order:
        after = firsts[k][firsts[k] > last]
        if len(after):
            last = int(after[0])
            boundaries.append(last)
    return from_boundaries(T, boundaries)


def visual_1(embeddings, gamma=0.08, min_interval=18):
    # DEVIATION (UVD paper vs code): UVD's code labels a subgoal frame with itself; the
    # contract here (DESIGN.md 4) is idx[t] > t, so a subgoal frame points to the next one.
    return from_boundaries(len(embeddings), uvd(embeddings, gamma, min_interval))


def visual_2(per_demo_emb, per_demo_subgoals, delta=10, seed=0):
    """Eq. (10): K-means over all demos' visual-I subgoal embeddings, K = mean subgoal count;
    per demo, the frame nearest each centre mu_k, all kept >= delta frames apart."""
    names = list(per_demo_emb)
    pool = np.concatenate([per_demo_emb[n][per_demo_subgoals[n]] for n in names])
    K = max(1, int(round(np.mean([len(per_demo_subgoals[n]) for n in names]))))
    K = min(K, len(pool))
    centres = KMeans(n_clusters=K, n_init=10, random_state=seed).fit(pool).cluster_centers_
    out = {}
    for n in names:
        e = per_demo_emb[n]
        T = len(e)
        dist = np.linalg.norm(e[:, None, :] - centres[None], axis=-1)      # (T, K)
        chosen = []
        for k in np.argsort(dist.min(0)):                                  # best-matched centres first
            for t in np.argsort(dist[:, k]):                               # arg min_s ||s - mu_k|| ...
                if all(abs(int(t) - c) >= delta for c in chosen):          # ... s.t. ||g_i - g_j|| >= delta
                    chosen.append(int(t))
                    break
        out[n] = from_boundaries(T, chosen)
    return out


# ============================================================================ 2. UVD
def rbf_smooth(y, gamma=0.08):
    """Nadaraya-Watson kernel regression over the frame index, K(i, j) = exp(-gamma (i-j)^2)."""
    i = np.arange(len(y), dtype=float)
    W = np.exp(-gamma * (i[:, None] - i[None, :]) ** 2)
    return W @ y / W.sum(1)


def uvd(embeddings, gamma=0.08, min_interval=18):
    """Universal Visual Decomposer (Zhang et al. 2024), as its code does it: walk back
    from the final frame; on the prefix up to the current goal, smooth the distance to the
    goal embedding and take the latest strict local maximum that leaves at least
    min_interval frames on both sides as the previous subgoal. Returns sorted frame
    indices, always ending with the final frame."""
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


# ============================================================================ 3. Embedders
class FrameEncoder(nn.Module):
    """(B, 84, 84, 3) uint8 frames -> (B, dim) embeddings: four stride-2 convs + a linear."""

    def __init__(self, dim=32):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, 32, 5, 2, 2), nn.ReLU(),      # (B, 32, 42, 42)
            nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),     # (B, 64, 21, 21)
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),     # (B, 64, 11, 11)
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),     # (B, 64, 6, 6)
            nn.Flatten(), nn.Linear(64 * 6 * 6, dim))

    def forward(self, x):
        return self.net(x.permute(0, 3, 1, 2).float() / 255.0 - 0.5)


def vip_loss(phi_0, phi_t, phi_t1, phi_g, gamma=0.98, r=-1.0):
    """VIP (Ma et al. 2023) with V(o, g) = -||phi(o) - phi(g)||:
    L = (1 - gamma) E[-V(o_0, g)] + log E[exp(-(r + gamma V(o_{t+1}, g) - V(o_t, g)))]."""
    V = lambda a, b: -torch.linalg.norm(a - b, dim=-1)                       # (B,)
    term1 = (1 - gamma) * (-V(phi_0, phi_g)).mean()
    x = -(r + gamma * V(phi_t1, phi_g) - V(phi_t, phi_g))                    # (B,)
    term2 = torch.logsumexp(x, 0) - np.log(len(x))                           # log mean exp
    return term1 + term2


def train_vip(frames, steps=1500, batch=24, dim=32, lr=3e-4, seed=0, device="cpu"):
    """Train a FrameEncoder with the VIP objective on the dataset's own agentview frames.
    Each sample: one demo, a start s, a step t in [s, e), t+1, and an end e > t (DESIGN.md 4).
    DEVIATION: VIP's official weights (ResNet-50 on Ego4D) cannot be downloaded here."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    enc = FrameEncoder(dim).to(device)
    opt = torch.optim.Adam(enc.parameters(), lr=lr)
    names = list(frames)
    for _ in tqdm(range(steps), desc="VIP embedder", unit="step"):
        picks = []
        for _ in range(batch):
            f = frames[names[rng.integers(len(names))]]
            s, e = sorted(rng.choice(len(f), 2, replace=False))
            t = rng.integers(s, e)
            picks.append((f, s, t, t + 1, e))
        ims = [torch.as_tensor(np.stack([p[0][p[k]] for p in picks])).to(device) for k in (1, 2, 3, 4)]
        phi = enc(torch.cat(ims))                                            # (4B, dim)
        loss = vip_loss(*phi.split(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
    return enc.eval()


@torch.no_grad()
def embed_frames(enc, frames, device="cpu", chunk=256):
    out = [enc(torch.as_tensor(frames[i:i + chunk]).to(device)).cpu().numpy() for i in range(0, len(frames), chunk)]
    return np.concatenate(out)


def state_features(demos):
    """Normalised low-dim state (eef position + object vector): the `state` embedder, and
    the space in which the variance groups similar states."""
    keys = ["robot0_eef_pos", "object"]
    st = D.normalization_stats(demos, keys)
    return {n: np.concatenate([(d["obs"][k] - st[k]["mean"]) / st[k]["std"] for k in keys], 1)
            for n, d in demos.items()}


def embeddings(demos, args, has_images):
    """Per-demo frame embeddings for UVD and visual-II, by the chosen embedder."""
    kind = args.embedder
    if kind == "auto":
        kind = "vip" if has_images else "state"
    if kind == "state":
        return state_features(demos), "state"
    if not has_images:
        raise D.DataError(f"embedder {kind!r} needs agentview frames; collect with --images or use --embedder state.")
    frames = {n: d["obs"]["agentview_image"] for n, d in demos.items()}
    if kind == "vip":
        enc = train_vip(frames, args.vip_steps, seed=args.seed, device=args.device)
        # kept for 03_cvae.py, whose image encoder it can initialise (Sec. IV-B: VIP features)
        torch.save(enc.state_dict(), vip_weights_path(args.dataset))
    else:
        if not os.path.exists(kind):
            raise D.DataError(f"no embedder weights at {kind}; pass vip, state, auto or a FrameEncoder state_dict file.")
        enc = FrameEncoder()
        enc.load_state_dict(torch.load(kind, map_location="cpu"))
        enc = enc.to(args.device).eval()
    return {n: embed_frames(enc, f, args.device) for n, f in frames.items()}, kind


# ============================================================================ 4. Labelling
def sidecar_path(dataset):
    return os.path.splitext(dataset)[0] + ".subgoals.hdf5"


def vip_weights_path(dataset):
    return os.path.splitext(dataset)[0] + ".vip.pt"


def fingerprint(dataset, args):
    st = os.stat(dataset)
    keys = ("n", "segments", "gamma", "min_interval", "delta", "embedder", "vip_steps", "seed")
    return json.dumps({"size": st.st_size, "mtime": int(st.st_mtime), **{k: getattr(args, k) for k in keys}})


def label_all(demos, args, has_images):
    """{definition: {demo: idx}} for every definition; duals are (T, 2): (time-I, X)."""
    emb, kind = embeddings(demos, args, has_images)
    out = {"goal": {}, "time-1": {}, "time-2": {}, "language-1": {}, "visual-1": {}}
    uvd_points = {}
    for n, d in demos.items():
        T = len(d["actions"])
        out["goal"][n] = goal(T)
        out["time-1"][n] = time_1(T, args.n)
        out["time-2"][n] = time_2(T, args.segments)
        out["language-1"][n] = language_1(T, d["signals"], ordered=d.get("plan") is not None)
        uvd_points[n] = uvd(emb[n], args.gamma, args.min_interval)
        out["visual-1"][n] = from_boundaries(T, uvd_points[n])
    out["visual-2"] = visual_2(emb, uvd_points, args.delta, args.seed)
    for dual, other in DUAL.items():
        out[dual] = {n: np.stack([out["time-1"][n], out[other][n]], 1) for n in demos}
    return out, uvd_points, kind, emb


def label(dataset, args):
    """Write every definition's indices to the sidecar; a no-op when it is up to date."""
    with D.open_dataset(dataset) as f:   # a missing or malformed dataset fails here, clearly
        has_images = "agentview_image" in f["data"][D.check_layout(f)[0]]["obs"]
    path = sidecar_path(dataset)
    fp = fingerprint(dataset, args)
    if os.path.exists(path):
        with h5py.File(path, "r") as f:
            if f.attrs.get("fingerprint") == fp:
                print(f"{path} is up to date")
                return path
    demos = D.load_demos(dataset, ["robot0_eef_pos", "object"] + (["agentview_image"] if has_images else []), "all")
    labels, uvd_points, kind, emb = label_all(demos, dataclasses.replace(args, dataset=dataset), has_images)
    tmp = path + ".partial"
    with h5py.File(tmp, "w") as f:
        f.attrs["fingerprint"] = fp
        f.attrs["embedder"] = kind
        for name, per_demo in labels.items():
            for n, idx in per_demo.items():
                f.create_dataset(f"idx/{name}/{n}", data=np.asarray(idx, np.int64))
        for n, pts in uvd_points.items():
            f.create_dataset(f"uvd_subgoals/{n}", data=np.asarray(pts, np.int64))
        for n, e in emb.items():
            f.create_dataset(f"embedding/{n}", data=np.asarray(e, np.float32))
    os.replace(tmp, path)
    print(f"wrote {path} ({len(demos)} demos, embedder {kind})")
    return path


def load_labels(dataset, name):
    """{demo: idx} for one definition from the sidecar (`label` writes it)."""
    name = canonical(name)
    path = sidecar_path(dataset)
    if not os.path.exists(path):
        raise D.DataError(f"no subgoal labels at {path}; run `python 02_subgoals.py label {dataset}`.")
    with h5py.File(path, "r") as f:
        return {n: f[f"idx/{name}/{n}"][()] for n in f[f"idx/{name}"]}


# ============================================================================ 5. Variance
def similar_state_groups(feats, eps=0.0, stride=10):
    """Eq. (3), reconstructed (DESIGN.md 4), step 1: anchors every `stride` frames of every
    demo; each anchor's group holds, from every other demo, its nearest state if that is
    within eps in embedding space. eps <= 0 picks it from the data: the median distance
    from an anchor to its nearest state in another demo. Groups of < 3 are dropped."""
    names = list(feats)
    nearest = []                                   # (anchor, [(demo, frame, distance)])
    for a in names:
        for t in range(0, len(feats[a]), stride):
            row = []
            for b in names:
                if b != a:
                    d = np.linalg.norm(feats[b] - feats[a][t], axis=1)
                    s = int(np.argmin(d))
                    row.append((b, s, float(d[s])))
            nearest.append(((a, t), row))
    if eps <= 0:
        eps = float(np.median([min(r[2] for r in row) for _, row in nearest if row]))
    groups = []
    for anchor, row in nearest:
        members = [anchor] + [(b, s) for b, s, d in row if d < eps]
        if len(members) >= 3:
            groups.append(members)
    return groups, eps


def subgoal_variance(groups, values, idx):
    """Eq. (3), reconstructed, step 2: per group, the per-element variance of the members'
    subgoals g(s) = values[demo][idx[demo][s]] about the group mean, averaged over elements;
    then averaged over groups."""
    per_group = []
    for members in groups:
        x = np.stack([values[b][idx[b][s]] for b, s in members]).reshape(len(members), -1).astype(np.float64)
        per_group.append(x.var(0).mean())
    return float(np.mean(per_group)) if per_group else float("nan")


CAMERAS = {"agentview": "agentview_image", "eye-in-hand": "robot0_eye_in_hand_image"}
PAPER_VARIANCE = {"time-1": 1540, "time-2": 447, "visual-1": 413, "visual-2": 363, "language-1": 280}  # Sec. V-B, MimicGen


def variance_values(demos):
    """The subgoal as Eq. 3 measures it, one column per view: each camera's frames, and
    "both" (the two frames side by side), which is the paper's image observation (Sec. III:
    agent-view and robot-hand-view images). A file without frames gets normalised state."""
    cols = {c: {n: d["obs"][k] for n, d in demos.items()} for c, k in CAMERAS.items()
            if k in next(iter(demos.values()))["obs"]}
    if len(cols) == 2:
        cols["both"] = {n: np.concatenate([cols["agentview"][n], cols["eye-in-hand"][n]], axis=2) for n in demos}
    return cols or {"state": state_features(demos)}


def variance(dataset, args):
    labels = {c: load_labels(dataset, c) for c in SINGLE}
    with D.open_dataset(dataset) as f:
        present = set(f["data"][D.check_layout(f)[0]]["obs"])
    keys = ["robot0_eef_pos", "object"] + [k for k in CAMERAS.values() if k in present]
    demos = D.load_demos(dataset, keys, "all")
    with h5py.File(sidecar_path(dataset), "r") as f:
        emb = {n: f[f"embedding/{n}"][()] for n in demos}   # the embedder `label` used
        kind = f.attrs["embedder"]
    cols = variance_values(demos)
    unit = "normalised state" if "state" in cols else "pixels (0-255)"
    groups, eps = similar_state_groups(emb, args.eps)
    if not groups:
        raise D.DataError(f"no group of similar states within eps={eps:.3g}; raise --eps.")
    table = {col: {c: subgoal_variance(groups, values, labels[c]) for c in SINGLE} for col, values in cols.items()}
    head = list(table)[-1]                         # "both" when there are two cameras
    print(f"subgoal variance (Eq. 3, reconstructed), {unit}, {len(groups)} groups of states within "
          f"{eps:.3g} in {kind} embedding space; rows by the {head} column")
    print(f"  {'definition':12s}" + "".join(f"{col:>13s}" for col in table) + "  paper (MimicGen)")
    for c in sorted(SINGLE, key=table[head].get, reverse=True):
        print(f"  {c:12s}" + "".join(f"{table[col][c]:13.1f}" for col in table) + f"{PAPER_VARIANCE.get(c, '-'):>18}")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.4))
    width = 0.8 / len(table)
    for j, col in enumerate(table):
        ax.bar(np.arange(len(SINGLE)) + (j - (len(table) - 1) / 2) * width, [table[col][c] for c in SINGLE],
               width, label=col)
    if "state" not in cols:
        ax.plot([SINGLE.index(c) for c in PAPER_VARIANCE], list(PAPER_VARIANCE.values()), "kx", label="paper (MimicGen)")
    ax.set_xticks(np.arange(len(SINGLE)), SINGLE)
    ax.set_ylabel(f"subgoal variance [{unit}]")
    ax.set_title(os.path.basename(dataset))
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = os.path.splitext(dataset)[0] + ".variance.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    return table


# ============================================================================ 6. Timeline
def plot_timeline(dataset, args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with D.open_dataset(dataset) as f:
        name = D.check_layout(f)[args.demo] if args.demo < len(D.check_layout(f)) else None
        if name is None:
            raise D.DataError(f"{dataset} has no demo {args.demo}.")
        has_images = "agentview_image" in f["data"][name]["obs"]
        d = D.load_demo(f, name, ["agentview_image"] if has_images else [])
    defs = SINGLE + list(DUAL)
    idx = {c: load_labels(dataset, c)[name] for c in defs}
    T = len(d["actions"])
    thumbs = sorted(set(np.unique(idx["visual-1"]).tolist()) | set(np.unique(idx["language-1"]).tolist()))
    fig = plt.figure(figsize=(12, 0.45 * len(defs) + (1.6 if has_images else 0.4)))
    top = 0.72 if has_images else 0.95
    ax = fig.add_axes([0.1, 0.08, 0.88, top - 0.1])
    for row, c in enumerate(defs):
        cols = idx[c].reshape(T, -1)
        for j, color in zip(range(cols.shape[1]), ("tab:blue", "tab:orange")):
            b = np.unique(cols[:, j])
            ax.vlines(b, row - 0.35 + 0.35 * j, row + 0.35 * (j if cols.shape[1] > 1 else 1), color=color, lw=1.2)
    ax.set_yticks(range(len(defs)), defs)
    ax.set_ylim(len(defs) - 0.5, -0.5)
    ax.set_xlim(0, T - 1)
    ax.set_xlabel("frame")
    if has_images:
        w = 0.88 / max(len(thumbs), 1)
        for k, t in enumerate(thumbs):
            a = fig.add_axes([0.1 + k * w, top + 0.02, w * 0.95, 0.95 - top - 0.02])
            a.imshow(d["obs"]["agentview_image"][t][::-1])   # flipped for display only
            a.set_title(str(t), fontsize=7)
            a.axis("off")
    fig.suptitle(f"{os.path.basename(dataset)} {name}: subgoal frames per definition "
                 f"(thumbnails at visual-I and language-I subgoals)", fontsize=9, y=0.995)
    out = os.path.splitext(dataset)[0] + f".timeline_demo_{args.demo}.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    return out


def parse(argv=None):
    p = D.build_parser(Args, __doc__.split("\n")[0], ["label", "variance", "plot"], "dataset")
    return Args(**vars(p.parse_args(argv)))


def main(args):
    if not args.dataset:
        raise D.DataError("give a dataset path, e.g. `python 02_subgoals.py label data/coffee_image.hdf5`.")
    if args.command == "label":
        if args.defs != "all":
            [canonical(c) for c in args.defs.split(",")]   # unknown names fail before any work
        return label(args.dataset, args)
    if args.command == "variance":
        return variance(args.dataset, args)
    return plot_timeline(args.dataset, args)


if __name__ == "__main__":
    try:
        main(parse())
    except (D.DataError, KeyError) as e:
        print(f"error: {e.args[0] if e.args else e}", file=sys.stderr)
        sys.exit(2)
