"""The paper's claims, checked on Table I's records (paper Sec. V-D).

Table I supports three claims that this reproduction tests (docs/evaluation.md, "Claims"):

- C1: every subgoal-conditioned policy beats the goal-conditioned one on average;
- C2: PDS-l1 has the best average;
- C4: single-subgoal policies fluctuate more than dual ones (the paper: 49 % more).

A claim is *held* or *not held* by its point estimates, and the statement gives the deciding
margin with its uncertainty, so a reader sees when "held" is within the noise:

- an average is over the tasks every column has (the average row of `python -m paper.table1`):
  mean over tasks of each task's success rate;
- seed std: the std over seeds of the task-averaged rate (seed k of every task together),
  the spread the paper's +- shows;
- binomial error of an average of T task rates p_t, each from n_t rollouts:
  sqrt(sum_t p_t (1 - p_t) / n_t) / T; for a margin between two policies, the two errors in
  quadrature. "(less than twice its error: not resolved)" is added when the deciding margin
  is under twice that error.
- fluctuation rates: mean over rollouts of fluctuating steps per 100 steps, with their
  standard errors (std / sqrt(n)), combined the same way for C4's margin.

Table I's cells are marked by the paper's rule (`mark_extremes`, `marked`): the best bold, the
worst marked, each only where it differs from every other cell by more than its own std.

Rows of one task whose settings differ (another --train-latent, say) are named by what
differs (`variant_tags`), so that they are never averaged or compared unawares.

Imported by 06_eval.py (`table`); imports 02_subgoals.py (policy names and parts).
"""
import importlib
import json

import numpy as np

subgoals = importlib.import_module("02_subgoals")


def rate(record):
    """One seed's success rate."""
    return float(np.mean([r["success"] for r in record["rollouts"]]))


def average(per_task):
    """per_task: for each task, its seed records. Returns (mean over tasks, seed std, binomial error)."""
    p = np.array([np.mean([rate(rec) for rec in recs]) for recs in per_task])
    n = np.array([sum(len(rec["rollouts"]) for rec in recs) for recs in per_task])
    ordered = [sorted(recs, key=lambda r: r.get("seed", 0)) for recs in per_task]
    by_seed = [np.mean([rate(recs[k]) for recs in ordered]) for k in range(min(map(len, ordered)))]
    return float(p.mean()), float(np.std(by_seed)), float(np.sqrt(np.sum(p * (1 - p) / n)) / len(p))


def _fmt(name, m, s, b):
    return f"{name} {m:.2f} ± {s:.2f} (seeds) ± {b:.2f} (binomial)"


def _margin(d, err):
    return f"margin {d:+.2f} ± {err:.2f}" + (" (less than twice its error: not resolved)" if abs(d) < 2 * err else "")


def success_claims(label, columns):
    """C1 and C2 for one average row: `columns` maps each policy to its per-task seed records (the
    tasks every column has). Returns Markdown lines."""
    stats = {p: average(per_task) for p, per_task in columns.items() if per_task}
    lines = []
    if "goal" in stats and len(stats) > 1:
        g = stats["goal"]
        others = {p: s for p, s in stats.items() if p != "goal"}
        weakest = min(others, key=lambda p: others[p][0])
        d, err = others[weakest][0] - g[0], np.hypot(others[weakest][2], g[2])
        below = [p for p, s in others.items() if s[0] <= g[0]]
        verdict = "held" if not below else f"not held ({', '.join(below)} at or below goal)"
        lines.append(f"- C1 ({label}), every subgoal policy beats goal-conditioned: **{verdict}**. "
                     f"{_fmt('goal', *g)}; weakest subgoal policy {_fmt(weakest, *others[weakest])}; "
                     f"{_margin(d, err)} ({len(others)} subgoal policies).")
    else:
        lines.append(f"- C1 ({label}): needs goal and at least one subgoal policy.")
    lines.append(best_claim(stats, "pds-l1", f"C2 ({label})", "PDS-l1 has the best average"))
    return lines


def best_claim(stats, policy, tag, claim):
    """One Markdown line: does `policy` have the highest mean among `stats` ({policy: average(...)})?
    The margin is to the best other policy, the two binomial errors in quadrature."""
    if policy not in stats or len(stats) < 2:
        return f"- {tag}: needs {policy} and another policy."
    rest = {p: s for p, s in stats.items() if p != policy}
    best = max(rest, key=lambda p: rest[p][0])
    d, err = stats[policy][0] - rest[best][0], np.hypot(stats[policy][2], rest[best][2])
    verdict = "held" if d > 0 else f"not held ({best} is higher)" if d < 0 else "not held (a tie)"
    return (f"- {tag}, {claim}: **{verdict}**. {_fmt(policy, *stats[policy])}; "
            f"best other {_fmt(best, *rest[best])}; {_margin(d, err)}.")


def fluctuation_rates(cells):
    """Per-rollout fluctuating steps per 100 steps, for single-subgoal and for dual (pds-*) policies."""
    per = lambda cs: np.array([r["fluctuations"] / max(r["steps"] - 1, 1) * 100 for c in cs for r in c["rollouts"]])
    return (per([c for c in cells if len(subgoals.parts(c["policy"])) == 1]),
            per([c for c in cells if len(subgoals.parts(c["policy"])) == 2]))


def fluctuation_summary(cells):
    """C4: mean fluctuating steps per 100 rollout steps, single-subgoal vs dual (PDS) policies."""
    single, dual = fluctuation_rates(cells)
    if not len(single) or not len(dual):
        return "Fluctuation: needs both single-subgoal and dual (pds-*) results."
    s, d = single.mean(), dual.mean()
    se = lambda x: x.std() / np.sqrt(len(x))
    pct = (s / d - 1) * 100 if d > 0 else float("nan")
    more = f"{pct:.0f}% more than" if pct >= 0 else f"{-pct:.0f}% less than" if d > 0 else "vs"
    verdict = "held" if s > d else "not held"
    err = np.hypot(se(single), se(dual))
    return (f"Fluctuation (steps per 100 whose subgoal progress drops > eta): single {s:.2f} ± {se(single):.2f}, "
            f"dual {d:.2f} ± {se(dual):.2f} (standard errors; {len(single)} and {len(dual)} rollouts); "
            f"single-subgoal policies fluctuate {more} dual (paper: 49% more). "
            f"C4, single fluctuate more than dual: **{verdict}**, {_margin(s - d, err)}.")


def variant_tags(settings, most=3):
    """For rows of one task, obs and scale with different settings: ' [k=v, ...]' naming the
    settings that differ between them (their hash where more than `most` differ)."""
    tags = {}
    for row in settings:
        peers = [r for r in settings if r[:3] == row[:3]]
        if len(peers) < 2:
            continue
        keys = sorted({k for r in peers for k in settings[r]} - {"dataset_fingerprint"})
        differ = [k for k in keys if len({json.dumps(settings[r].get(k)) for r in peers}) > 1]
        if 0 < len(differ) <= most:
            tags[row] = " [" + ", ".join(f"{k}={settings[row].get(k, 'not recorded')}" for k in differ) + "]"
        else:
            tags[row] = f" [{row[3]}]"
    return tags


def mark_extremes(means, stds):
    """Table I's rule: the best is bold, the worst marked, only where it differs from every
    other cell by more than its own std. Returns (best index or None, worst index or None)."""
    m = np.asarray(means, float)
    if len(m) < 2:
        return None, None
    order = np.argsort(m)
    best, worst = order[-1], order[0]
    return (int(best) if m[best] - m[order[-2]] > stds[best] else None,
            int(worst) if m[order[1]] - m[worst] > stds[worst] else None)


def marked(stats, notes=None):
    """A row's cells (mean ± std), the best bold and the worst marked by Table I's rule; `notes`, one
    string per cell (e.g. " (2 seeds)"), follow their cells."""
    have = [j for j, (m, _) in enumerate(stats) if np.isfinite(m)]
    b, w = mark_extremes([stats[j][0] for j in have], [stats[j][1] for j in have])
    text = lambda m, s: "-" if not np.isfinite(m) else f"{m:.2f} ± {s:.2f}"
    notes = notes or [""] * len(stats)
    return " | ".join((f"**{text(m, s)}**" if b is not None and j == have[b] else
                       f"{text(m, s)} (worst)" if w is not None and j == have[w] else text(m, s)) + notes[j]
                      for j, (m, s) in enumerate(stats))
