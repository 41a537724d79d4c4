"""Table I from the result records: `python -m paper.table1 [--where ...] [--readme docs/results.md]`.

A row per task, observation, scale and settings, as "success mean ± std over seeds" with the
paper's marks (bold best, "(worst)"), and the expert's success per row; under each task's rows the
paper's own (PAPER_TABLE1, MimicGen data, its marks over the same columns). An average row per
modality, scale and protocol (mean ± std over tasks, as the paper's), over the tasks that every
column has, else n/a. Then the claims C1, C2 and C4 for each average row (paper/claims.py), and how far
along the language plan the rollouts got (`reach_table`, for the records that count it). A table never
pools: one task's cells of one protocol on two datasets are refused until `--where dataset=` picks one
(`one_dataset`). Written to
results/table.md and a heat-map, results/table.png (with --where: table_<hash>.*, its rows only). The evaluation itself (the records'
meaning, their summaries) is 06_eval.py's, imported here as `ev`.

Imports common/artifacts.py, common/cli.py, paper/claims.py and 06_eval.py; imported by 08_multitask.py and
paper/diagnosis.py (into_markdown).
"""
import importlib
import os
from dataclasses import dataclass

import numpy as np

from common import artifacts, cli
from paper import claims

ev = importlib.import_module("06_eval")


@dataclass
class Table:
    """`table`: Table I (Markdown + heat-map PNG) and the fluctuation summary from the stored records."""
    results: str = "results"
    """results folder"""
    where: str = ""
    """only the rows whose settings match, e.g. sources=calibrated,scale=course (docs/results.md's Table I);
    alternatives joined by |, k!=v for "not v"; dataset=<fingerprint's first digits> (or dataset!=...) picks a
    task's data where records of one protocol were made on more than one dataset (the table refuses to pool them)"""
    readme: str = ""
    """also put the table into this Markdown file, between `<!-- table1 where=<--where> -->` and `<!-- /table1 -->`"""


# Table I of the paper (MimicGen D0 data, 1000 demos, 5 seeds x 100 rollouts): (mean, std) per policy,
# in subgoals.POLICIES order (goal, time-1, time-2, visual-1, visual-2, language-1, pds-t2, pds-v1, pds-v2, pds-l1)
PAPER_TABLE1 = {
    ("coffee", "state"): [(0.92, 0.02), (0.93, 0.03), (0.9, 0.02), (0.91, 0.03), (0.95, 0.02), (0.93, 0.02), (0.9, 0.03), (0.97, 0.01), (0.95, 0.02), (0.93, 0.04)],
    ("coffee", "image"): [(0.84, 0.02), (0.88, 0.04), (0.87, 0.03), (0.96, 0.02), (0.93, 0.02), (0.9, 0.03), (0.81, 0.04), (0.86, 0.05), (0.91, 0.05), (0.97, 0.01)],
    ("coffee_preparation", "state"): [(0.42, 0.03), (0.43, 0.06), (0.39, 0.03), (0.22, 0.02), (0.46, 0.08), (0.37, 0.03), (0.39, 0.03), (0.37, 0.04), (0.46, 0.08), (0.49, 0.07)],
    ("coffee_preparation", "image"): [(0.37, 0.06), (0.81, 0.04), (0.63, 0.04), (0.63, 0.03), (0.68, 0.04), (0.76, 0.06), (0.66, 0.03), (0.86, 0.02), (0.85, 0.04), (0.87, 0.04)],
    ("hammer_cleanup", "state"): [(0.95, 0.02), (1.0, 0.0), (1.0, 0.01), (1.0, 0.0), (1.0, 0.0), (1.0, 0.01), (0.99, 0.02), (0.99, 0.01), (1.0, 0.0), (0.99, 0.01)],
    ("hammer_cleanup", "image"): [(0.99, 0.01), (1.0, 0.01), (0.94, 0.02), (0.97, 0.02), (0.89, 0.03), (1.0, 0.01), (0.99, 0.01), (1.0, 0.02), (0.97, 0.01), (0.97, 0.03)],
    ("kitchen", "state"): [(0.97, 0.01), (1.0, 0.01), (0.99, 0.01), (1.0, 0.0), (1.0, 0.0), (0.99, 0.01), (1.0, 0.01), (1.0, 0.0), (1.0, 0.0), (1.0, 0.0)],
    ("kitchen", "image"): [(0.8, 0.06), (0.71, 0.06), (0.99, 0.01), (0.84, 0.03), (0.97, 0.01), (0.99, 0.01), (0.97, 0.02), (0.98, 0.01), (0.96, 0.02), (1.0, 0.0)],
    ("mug_cleanup", "state"): [(0.3, 0.02), (0.63, 0.04), (0.47, 0.05), (0.58, 0.05), (0.64, 0.04), (0.41, 0.03), (0.47, 0.05), (0.7, 0.06), (0.69, 0.04), (0.63, 0.03)],
    ("mug_cleanup", "image"): [(0.44, 0.03), (0.51, 0.03), (0.16, 0.02), (0.34, 0.04), (0.41, 0.03), (0.34, 0.03), (0.48, 0.06), (0.43, 0.03), (0.48, 0.03), (0.4, 0.02)],
    ("threading", "state"): [(0.6, 0.06), (0.71, 0.05), (0.74, 0.05), (0.65, 0.05), (0.7, 0.02), (0.66, 0.03), (0.74, 0.05), (0.67, 0.05), (0.68, 0.03), (0.86, 0.04)],
    ("threading", "image"): [(0.68, 0.02), (0.83, 0.05), (0.72, 0.04), (0.77, 0.03), (0.69, 0.05), (0.62, 0.05), (0.48, 0.08), (0.65, 0.02), (0.82, 0.03), (0.89, 0.03)],
    ("three_piece_assembly", "state"): [(0.33, 0.04), (0.55, 0.04), (0.57, 0.05), (0.53, 0.07), (0.59, 0.04), (0.54, 0.04), (0.5, 0.05), (0.53, 0.07), (0.49, 0.03), (0.54, 0.06)],
    ("three_piece_assembly", "image"): [(0.25, 0.03), (0.26, 0.02), (0.24, 0.01), (0.38, 0.02), (0.32, 0.03), (0.29, 0.03), (0.39, 0.04), (0.37, 0.06), (0.31, 0.05), (0.34, 0.04)],
    ("average", "state"): [(0.64, 0.08), (0.75, 0.05), (0.72, 0.05), (0.7, 0.07), (0.74, 0.04), (0.7, 0.07), (0.71, 0.06), (0.75, 0.06), (0.75, 0.05), (0.78, 0.05)],
    ("average", "image"): [(0.62, 0.07), (0.72, 0.06), (0.65, 0.1), (0.7, 0.06), (0.7, 0.06), (0.7, 0.08), (0.68, 0.05), (0.74, 0.06), (0.76, 0.06), (0.78, 0.08)],
}


def paper_row(task, obs, cols, order):
    """The paper's cells of (task, obs) for columns `cols` (its cells are in `order`, 02's POLICIES), with its
    bold/worst marks over these columns; None where the paper has no such row."""
    cells = PAPER_TABLE1.get((task, obs))
    return None if cells is None else (f"| *{task}, the paper's* | {obs} | "
                                       + claims.marked([cells[order.index(p)] for p in cols]) + " | |")


def table(args):
    """Table I from the records: a row per task, obs, scale and settings (success mean ± std over
    seeds), the expert's success per row, and an average row per modality, scale and protocol
    (mean ± std over tasks, as the paper's), over the tasks that every column has."""
    cells = ev.load_cells(args.results)
    if not cells:
        raise ev.UserError(f"no results in {args.results}/cells; run `python 06_eval.py --policy pds-l1` first.")
    groups, protocol, settings = {}, {}, {}
    for c in cells:   # a row per task, obs, scale and settings: records of other settings never mix
        outcome = {k: v for k, v in c.get("outcome", {}).items() if k != "policy"}
        row = (c["task"], c["obs"], c["scale"], cli.digest(outcome, 6))
        groups.setdefault(row, {}).setdefault(c["policy"], []).append(c)
        # the settings but the task's own (its name, its dataset): rows that average together
        settings[row] = {**{k: v for k, v in outcome.items() if k not in ("task", "dataset_fingerprint")},
                         "data": c.get("data", "scripted")}    # how the data were made (records before it: scripted)
        if "sources" in c:   # whose sources generated the data; records made before they were named have none
            settings[row]["sources"] = c["sources"]   # (theirs: the fixed operator's, or the scripted expert's on two tasks)
        protocol[row] = cli.digest(settings[row], 6)
    wanted = parse_where(getattr(args, "where", ""))
    keep = {row for row in groups if matches(where_fields(row, settings[row], groups[row]), wanted)}
    if not keep:
        raise ev.UserError(f"no records in {args.results}/cells match --where {args.where}; drop it to see every row.")
    one_dataset(groups, keep, protocol, args)
    groups, settings = ({r: d[r] for r in keep} for d in (groups, settings))
    tags = claims.variant_tags(settings)
    name = lambda t, o, sc, v: (f"{t}{'' if sc == 'course' else ' (' + sc + ')'}{tags.get((t, o, sc, v), '')}"
                                + (" (scripted sources)" if t in ev.mimicgen.SCRIPTED_SOURCES   # datagen/mimicgen.py
                                   and settings[(t, o, sc, v)]["data"] == "generated"
                                   and "sources" not in settings[(t, o, sc, v)] else ""))
    cols = [p for p in ev.subgoals.POLICIES if any(p in g for g in groups.values())]
    lines = ["| task | obs | " + " | ".join(cols) + " | expert |", "|---|---|" + "---|" * (len(cols) + 1)]
    rows = sorted(groups)
    seeds = {row: max([len(v) for v in groups[row].values()] + [rec.get("args", {}).get("seeds", 0) for v in
                                                                  groups[row].values() for rec in v]) for row in rows}
    # a complete cell's seeds: as many as its records were asked for (--seeds), or as its row's fullest cell
    grid = np.full((len(rows), len(cols)), np.nan)
    for r, row in enumerate(rows):
        per = groups[row]
        stats = [ev.summarise(per[p])[:2] if p in per else (np.nan, 0.0) for p in cols]
        grid[r] = [m for m, _ in stats]
        expert = ev.expert_success([o for recs in per.values() for rec in recs for o in rec["rollouts"]])
        # a cell still being evaluated (fewer seeds than the row's others) says so
        notes = [f" ({len(per[p])} seed{'s' * (len(per[p]) != 1)})" if p in per and len(per[p]) < seeds[row] else ""
                 for p in cols]
        lines.append(f"| {name(*row)} | {row[1]} | " + claims.marked(stats, notes) + f" | {expert:.2f} |")
        if r == len(rows) - 1 or rows[r + 1][:2] != row[:2]:   # the paper's row under the task's last one
            lines += [x for x in [paper_row(row[0], row[1], cols, ev.subgoals.POLICIES)] if x]
    averages = sorted({(row[1], row[2], protocol[row]) for row in rows})
    avg_tags = claims.variant_tags({("average", r[1], r[2], protocol[r]): settings[r] for r in rows})   # named as rows are
    said = ["Claims (paper/claims.py), for each average row (C4 on all of its rows' rollouts):"]
    for obs, scale, proto in averages:
        members = [r for r, row in enumerate(rows) if (row[1], row[2], protocol[row]) == (obs, scale, proto)]
        present = [j for j in range(len(cols)) if np.isfinite(grid[members, j]).any()]
        common = [r for r in members if np.isfinite(grid[r, present]).all()]   # tasks every column has
        tag = avg_tags.get(("average", obs, scale, proto), "")
        label = f"average ({scale}{tag}, {len(common)} of {len(members)} tasks)"
        stats = [(grid[common, j].mean(), grid[common, j].std()) if common and j in present else (np.nan, 0.0)
                 for j in range(len(cols))]
        lines.append(f"| {label} | {obs} | " + (claims.marked(stats) if common else " | ".join(["n/a"] * len(cols))) + " | |")
        what = f"{obs}, {scale}{tag}, {len(common)} task{'s' * (len(common) != 1)}"
        said += claims.success_claims(what, {cols[j]: [groups[rows[r]][cols[j]] for r in common] for j in present})
        said.append(f"- C4 ({obs}, {scale}{tag}, all {len(members)} tasks): " + claims.fluctuation_summary(
            [rec for r in members for recs in groups[rows[r]].values() for rec in recs]))
    lines += [x for x in (paper_row("average", o, cols, ev.subgoals.POLICIES) for o in sorted({r[1] for r in rows})) if x]
    text = "\n".join(lines) + "\n\n" + "\n".join(said) + "\n" + reach_table(groups, rows, cols, name)
    os.makedirs(args.results, exist_ok=True)
    named = {k + "!" * negated: vs for k, (negated, vs) in wanted.items()}   # the file's name, as before "!=" was
    stem = os.path.join(args.results, "table" + (f"_{cli.digest(named, 6)}" if wanted else ""))
    with open(stem + ".md", "w") as f:
        f.write((f"Rows where {args.where}\n\n" if wanted else "") + text)
    artifacts.heatmap(grid, cols, [f"{name(*row)} {row[1]}" for row in rows], stem + ".png",
                      "success rate (Table I layout)" + (f": {args.where}" if wanted else ""))
    if getattr(args, "readme", ""):
        into_markdown(args.readme, f"<!-- table1 where={args.where} -->", text)
    print(text)
    return text


def parse_where(where):
    """--where k=v,k2=v2|v3,k3!=v4 -> {k: (False, [v]), k2: (False, [v2, v3]), k3: (True, [v4])}: each key
    must match one of its alternatives (with !=: none of them)."""
    wanted = {}
    for w in (x for x in where.split(",") if x):
        if "=" not in w:
            raise ev.UserError(f"--where {where}: {w!r} is not key=value; write e.g. sources=calibrated,dataset=d812a0.")
        k, v = w.split("=", 1)
        wanted[k.rstrip("!")] = (k.endswith("!"), v.split("|"))
    return wanted


def dataset_of(cells):
    """A row's data fingerprint (one per row: it is part of the row's key)."""
    return next(iter(cells.values()))[0]["outcome"].get("dataset_fingerprint", "")


def where_fields(row, settings, cells):
    """What --where can match a row on: its obs, scale and settings, and `dataset`, its data's fingerprint."""
    return {"obs": row[1], "scale": row[2], **settings, "dataset": dataset_of(cells)}


def matches(fields, wanted):
    """Every key of `wanted` matches one of its alternatives (none, for k!=v); a dataset by its
    fingerprint's first digits."""
    def hit(k, v):
        return str(fields.get(k)).startswith(v) if k == "dataset" else str(fields.get(k)) == v
    return all(any(hit(k, v) for v in vs) != negated for k, (negated, vs) in wanted.items())


def one_dataset(groups, keep, protocol, args):
    """A table never pools: a task's cells of one protocol (obs, scale, settings) recorded on more than one
    dataset (a file remade elsewhere, or with other content) are refused among the kept rows, naming the
    datasets and how to pick one (--where dataset=<fingerprint>, alternatives joined by |); where --where
    did pick, it says which datasets it left out."""
    def by(rows):
        out = {}
        for row in rows:
            out.setdefault((row[0], row[1], row[2], protocol[row]), []).append(row)
        return out

    def fp(row):
        return dataset_of(groups[row])

    def name(rows):
        return ", ".join(f"{fp(r)[:6]} ({sum(map(len, groups[r].values()))} records)" for r in sorted(rows, key=fp))
    every, kept = by(groups), by(keep)
    clashes = [f"{t} {o} {sc} (settings {p}): {name(rows)}" for (t, o, sc, p), rows in sorted(kept.items()) if len(rows) > 1]
    if clashes:
        first = min(kept[next(k for k in sorted(kept) if len(kept[k]) > 1)], key=fp)
        raise ev.UserError(f"{args.results}/cells holds one protocol's cells on more than one dataset ({'; '.join(clashes)}), "
                           f"and a table never pools them: pick one per task with --where dataset=<fingerprint> "
                           f"(alternatives joined by |, e.g. dataset={fp(first)[:6]}).")
    for k, rows in sorted(kept.items()):
        if len(every[k]) > len(rows):
            print(f"note: {k[0]} {k[1]} {k[2]} (settings {k[3]}) also has records on "
                  f"{name([r for r in every[k] if r not in rows])}; --where {args.where} left them out")


def reach_table(groups, rows, cols, name):
    """How far along the language plan the rollouts got: per cell, the share of its rollouts whose
    furthest plan step (06_eval.furthest_step) was at least k, for k = 1..K, as "a/b/.../K" in percent.
    Only the cells whose every record holds it (records since it was added); "" when none do."""
    out = []
    for row in rows:
        per = groups[row]
        have = {p: v for p, v in per.items() if all("plan" in rec for rec in v)}
        if not have:
            continue
        plan = next(iter(have.values()))[0]["plan"]
        cells = []
        for p in cols:
            reached = [o["reached"] for rec in have.get(p, []) for o in rec["rollouts"]]
            cells.append("/".join(f"{100 * np.mean(np.array(reached) >= k):.0f}" for k in range(1, len(plan) + 1))
                         if reached else "-")
        out.append(f"| {name(*row)} ({len(plan)} steps) | {row[1]} | " + " | ".join(cells) + " |")
    if not out:
        return ""
    head = ["", "How far the rollouts got: % of a cell's rollouts that reached plan step 1, 2, ..., K "
            "(its signal on at some step; cells recorded since this count was kept)", "",
            "| task | obs | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    return "\n".join(head + out) + "\n"


def into_markdown(path, start, text, end="<!-- /table1 -->", flag="--readme"):
    """Put `text` between the line `start` and the next `end` of a Markdown file (docs/results.md's Table I
    is this command's output, not a copy made by hand); the file must hold both lines. flag: the
    option that named the file, for the error messages."""
    if not os.path.isfile(path):
        raise artifacts.UserError(f"{flag} {path} is not a file; pass the Markdown file (e.g. docs/results.md) that holds "
                                  f"the '{start}' line.")
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().split("\n")
    except UnicodeDecodeError:
        raise artifacts.UserError(f"{flag} {path} is not a text file; pass the Markdown file (e.g. docs/results.md).") from None
    if start not in lines or end not in lines[lines.index(start):]:
        raise artifacts.UserError(f"{path} has no '{start}' line followed by '{end}'; add the two lines where the table goes.")
    i = lines.index(start)
    j = lines.index(end, i)
    artifacts.write_text(path, "\n".join(lines[:i + 1] + [text.rstrip("\n")] + lines[j:]))


if __name__ == "__main__":
    cli.run(table, Table)
