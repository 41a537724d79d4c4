"""The one-off migration from byte keys to content keys: `python -m common.rekey [--data data] [--results results]`.

A record's key hashes its dataset's fingerprint (common/records.py). That fingerprint was once the sha256 of
the file's bytes; it is now the hash of the file's content (`artifacts.content_hash`), so that a file remade
with the same episodes by another writer keeps its key. This rewrites the records made under the old
definition, where their dataset is still here:

- every HDF5 file under --data is hashed both ways; a record whose `dataset_fingerprint` is one file's byte
  hash gets that file's content hash, its key (`cli.digest` of the outcome) and file name follow, and the
  record keeps the old value as `dataset_bytes` (the name docs written before the change give the file);
- the diagnosis' lengths.json and goal_gap.json, which name files by fingerprint, are rewritten the same way;
- a record whose dataset is not here keeps its key, and the run lists them (per dataset fingerprint), so a
  note can say which could not be re-keyed. Run again, it finds nothing left to do.

Imports common/artifacts.py, common/cli.py, common/hdf5.py and common/records.py; imported by nothing (a command of its own).
"""
import glob
import json
import os
from dataclasses import dataclass

from common import artifacts, cli, hdf5, records


@dataclass
class Args:
    """Re-key the records whose datasets are here (module docstring)."""
    data: str = "data"
    """folder searched (recursively) for the datasets the records were made on"""
    results: str = "results"
    """results folder: every cells/ folder under it is rewritten, and results/diagnosis' lengths.json and goal_gap.json"""
    dry_run: bool = False
    """say what would change, change nothing"""


def old_to_new(data):
    """{byte hash: content hash} of every HDF5 file under `data` (a subgoal sidecar too: some records name one)."""
    out, paths = {}, []
    for root, _, files in os.walk(data):   # links not followed: a link back up would loop
        paths += [os.path.join(root, f) for f in files if f.endswith(".hdf5")]
    for path in sorted(paths):
        try:
            old, new = artifacts.bytes_hash(path), artifacts.content_hash(path)
        except Exception as e:   # an unreadable or damaged file (common/hdf5.py's test): its records stay as they are
            if not hdf5.hdf5_error(e):
                raise
            print(f"skipped {path}: {e}")
            continue
        if old != new:
            out[old] = new
    return out


def rekey_record(path, rec, table, dry_run):
    """(old fingerprint, new path or None) of one record `rec` read from `path`; None where its dataset is
    not in `table`."""
    outcome = rec.get("outcome")
    old = (outcome or {}).get("dataset_fingerprint")
    if old not in table:
        return old, None
    if rec.get("key") != cli.digest(outcome):
        raise artifacts.UserError(f"{path}: its key {rec.get('key')} is not the hash of its outcome; move it away and rerun.")
    outcome = {**outcome, "dataset_fingerprint": table[old]}
    key = cli.digest(outcome)
    new = os.path.join(os.path.dirname(path), os.path.basename(path).replace(f"__{rec['key']}__", f"__{key}__"))
    if new == path or os.path.exists(new):
        raise artifacts.UserError(f"{path}: its re-keyed name {new} is taken; move one of them away and rerun.")
    if not dry_run:
        artifacts.write_json(new, {**rec, "outcome": outcome, "key": key, "dataset_bytes": old})
        os.remove(path)
    return old, new


# A re-keyed fingerprint's field -> where its byte hash is kept
OLD_NAMES = {"fingerprint": "bytes_fingerprint", "source_fingerprint": "source_bytes_fingerprint",
             "dataset_fingerprint": "dataset_bytes"}


def rekey_named(path, table, dry_run):
    """lengths.json ({"<file>@<6 digits>": {"fingerprint", "source_fingerprint", ...}}) and goal_gap.json
    ({"dataset_fingerprint", ...}): the fingerprints they hold, re-keyed; returns how many changed."""
    rec = artifacts.read(path, artifacts.read_json, "record") if os.path.exists(path) else None
    if not isinstance(rec, dict):
        return 0
    n = 0

    def swap(entry):
        nonlocal n
        out = dict(entry)
        for k, kept_as in OLD_NAMES.items():
            if out.get(k) in table:
                out[kept_as] = out[k]
                out[k], n = table[out[k]], n + 1
        return out
    if "dataset_fingerprint" in rec:
        new = swap(rec)
    else:
        new = {}
        for name, entry in rec.items():
            entry = swap(entry) if isinstance(entry, dict) else entry
            if isinstance(entry, dict) and "@" in name and "fingerprint" in entry:
                name = f"{name.rsplit('@', 1)[0]}@{entry['fingerprint'][:6]}"
            new[name] = entry
    if n and not dry_run:
        artifacts.write_json(path, new)
    return n


def main(args):
    table = old_to_new(args.data)
    print(f"{len(table)} datasets under {args.data}: " + ", ".join(f"{o[:6]} -> {n[:6]}" for o, n in table.items()))
    moved, left = 0, {}
    for folder in sorted(glob.glob(os.path.join(args.results, "**", "cells"), recursive=True)):
        for path in sorted(glob.glob(os.path.join(folder, "*.json"))):
            rec = records.read_record(path)
            if rec is None:   # a damaged one is moved aside and named
                continue
            old, new = rekey_record(path, rec, table, args.dry_run)
            if new:
                moved += 1
            else:
                left.setdefault(str(old), []).append(os.path.relpath(path, args.results))
    named = sum(rekey_named(os.path.join(args.results, "diagnosis", f), table, args.dry_run)
                for f in ("lengths.json", "goal_gap.json"))
    print(f"{'would re-key' if args.dry_run else 're-keyed'} {moved} records and {named} fingerprints in the diagnosis' "
          f"lengths.json / goal_gap.json; {sum(map(len, left.values()))} records keep their keys (their datasets are not "
          f"under {args.data}, or are keyed by content already):")
    for fp, paths in sorted(left.items(), key=lambda kv: -len(kv[1])):
        folders = sorted({os.path.dirname(p) for p in paths})
        print(f"  {fp[:8]}: {len(paths)} records in {', '.join(folders)}")
    return moved, left


if __name__ == "__main__":
    cli.run(main, Args)
