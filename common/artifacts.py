"""Shared artifacts: the files one run writes and another builds on (datasets, subgoal
sidecars, VIP weights, checkpoints, result records), kept safe.

- `locked(path)`: one writer at a time. An exclusive fcntl lock on `<path>.lock`; a second
  writer of the same file waits, saying whom it waits for, and then sees what the first one
  wrote (so it can find the work done rather than redo or corrupt it).
- `fingerprint(path)`: the file's content hash. A sidecar, a checkpoint and a record carry
  the fingerprint of the dataset they were built from, so a replaced dataset makes them
  stale whatever its size or modification time. For an HDF5 file it hashes what the file holds
  (every array's values, dtype and shape, every attribute but the three that say where the file
  came from), not its bytes: the same episodes written by another writer, with other chunks or
  compression, get the same fingerprint.
- `set_aside(path, why)`: a corrupted or retired file is moved, never deleted, to
  `<path>.<why>-<time>`, and the caller says where it went; `read(path, reader, what)` does
  it for a file its reader cannot read, and names the file in a one-line error.
- `write_once(path, write, overwrite)`: make a file that must not be there yet (a dataset);
  with overwrite, `retire` moves the old one and what was built beside it aside first.
- `append_log` / `rewind_log`: a CSV log of a run, one row per logged step; a resumed run
  rewinds it to its checkpoint's step, so no row appears twice.
- `write_json` / `read_json` / `commit`: a result record, written atomically, and the
  commit of the code that made it.
- `pyplot()` / `save_figure(fig, path)` / `heatmap(...)`: figures go to files (matplotlib's Agg
  backend); `heatmap` draws Table I's grid of rates, `plot_losses` a run's training curves.

Imported by 01_data.py and later chapters; imports tasks' UserError, h5py (to fingerprint a dataset), numpy, torch (to save) and
matplotlib (on its Agg backend, to draw).
"""
import contextlib
import csv
import errno
import fcntl
import glob
import hashlib
import json
import os
import pickle
import re
import shutil
import signal
import importlib.metadata as md
import subprocess
import sys
import time

import h5py
import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")                  # figures go to files: no display needed
import matplotlib.pyplot as plt  # noqa: E402

from tasks import UserError

_HASHES = {}   # (path, size, mtime_ns) -> hash: a file is read once per process while unchanged


@contextlib.contextmanager
def locked(path):
    """Hold an exclusive lock on `path` for the block. Not re-entrant: a process must not
    lock the same path twice (flock locks belong to an open file, so it would wait on itself)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".lock", "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            who = f.read().strip() or "another process"
            print(f"waiting for {who}, which is writing {path}", file=sys.stderr, flush=True)
            fcntl.flock(f, fcntl.LOCK_EX)
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}")
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextlib.contextmanager
def interrupt_flag():
    """Ctrl-C (SIGINT) or a scheduler's SIGTERM inside the block appends the signal's name to the yielded list
    instead of ending the process (a training loop finishes its step and writes a checkpoint); the previous
    handlers come back afterwards."""
    stop, old = [], {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, lambda num, _: stop.append(signal.Signals(num).name))
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


# Attributes that record where a file came from rather than what a chapter reads from it: a demo's MJCF
# (`model_file`, which holds the install path of robosuite's meshes), a generated file's generation record
# (`mimicgen`, the source's fingerprint among it) and an image file's frames record (`frames_from`)
PROVENANCE = ("model_file", "mimicgen", "frames_from")


def fingerprint(path):
    """The file's content hash, first 16 hex digits: `content_hash` for an HDF5 file, else sha256 of its bytes."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        _HASHES[key] = content_hash(path) if h5py.is_hdf5(path) else bytes_hash(path)
    return _HASHES[key]


def bytes_hash(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def content_hash(path):
    """sha256 over an HDF5 file's objects in sorted path order: each one's path, then a dataset's dtype
    (little-endian), shape and values (strings as text, whatever their storage), then its attributes but
    PROVENANCE, by name, as JSON. Chunking, compression, object order and the writing library do not enter."""
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        names = [""]
        f.visit(names.append)
        for name in sorted(names):
            obj = f[name] if name else f
            h.update(f"\0{name}\0".encode())
            if isinstance(obj, h5py.Dataset):
                a = np.asarray(obj[()])
                if a.dtype.kind in "SUO":    # fixed- or variable-length strings: their text
                    h.update(json.dumps([list(a.shape), plain(a)]).encode())
                else:
                    a = np.ascontiguousarray(a, a.dtype.newbyteorder("<"))
                    h.update(f"{a.dtype.str}{a.shape}".encode())
                    h.update(a.tobytes())
            for k in sorted(obj.attrs):
                if k not in PROVENANCE:
                    h.update(json.dumps([k, plain(obj.attrs[k])]).encode())
    return h.hexdigest()[:16]


def plain(v):
    """An HDF5 value as JSON's: text for bytes, lists for arrays, Python numbers for numpy's."""
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()] if v.dtype.kind in "SUO" else v.tolist()
    if isinstance(v, list):
        return [plain(x) for x in v]
    return v.item() if isinstance(v, np.generic) else v


def set_aside(path, why):
    """Move `path` to `<path>.<why>-<YYYYmmdd-HHMMSS>` and return the new name."""
    new = f"{path}.{why}-{time.strftime('%Y%m%d-%H%M%S')}"
    while os.path.exists(new):
        new += "x"
    os.replace(path, new)
    return new


def write_once(path, write, overwrite=False, exist_ok=False):
    """write() makes `path`, under its lock (a second writer waits). If the file exists by then:
    keep it (exist_ok: another process made it meanwhile; returns False), refuse, or (overwrite)
    first move it and what was built beside it (`<stem>.*`: labels, VIP weights, plots) aside."""
    with locked(path):
        if os.path.exists(path) and exist_ok:
            return False
        if os.path.exists(path) and not overwrite:
            raise UserError(f"{path} exists; pass --overwrite to replace it (the labels and VIP weights built on "
                            f"it are moved aside, runs and records built on it become stale), or another --out.")
        if os.path.exists(path):
            retire(path)
        write()
        return True


# What the project builds beside a dataset <stem>.hdf5, by the exact name after <stem>: 02's subgoal labels and
# plots, encoders/vip.py's frames, weights and features, encoders/bc_encoder.py's weights and features, paper/fig4.py's inversion
# decoder, 08's features through a mixture's shared encoder (its manifest's stem starts with "multi").
BESIDE = re.compile(r"\.(subgoals\.hdf5|frames\.hdf5|vip\.pt|features\.hdf5|bc\.pt|bc\.features\.hdf5|variance\.png"
                    r"|timeline_demo_\d+\.png|inverse\.pt|multi\w*(\.bc)?\.features\.hdf5)")


HEADROOM = 1 << 20   # bytes an HDF5 file's closing writes (headers, B-trees) may still need


def room_for(path, nbytes):
    """Raise ENOSPC (an OSError, as the disk would) unless `path`'s disk has `nbytes` + HEADROOM free. HDF5
    meeting a full disk mid-file cannot be recovered from (h5py prints its errors and the process segfaults
    on closing), so each writer checks before each item: raw sizes, an upper bound for compressed frames."""
    free = shutil.disk_usage(os.path.dirname(os.path.abspath(path))).free
    if free < nbytes + HEADROOM:
        raise OSError(errno.ENOSPC, f"No space left on device ({free >> 10} KiB free, about "
                                    f"{(nbytes + HEADROOM) >> 10} KiB needed)", path)


def no_space(e):
    """Whether an exception (or one it came from: h5py wraps HDF5's errors) is a full disk or quota."""
    while e is not None:
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if "No space left" in str(e) or "errno = 28" in str(e):     # HDF5's message for ENOSPC
            return True
        e = e.__cause__ or e.__context__
    return False


def retire(path):
    """Move a file that is being replaced, and what the project built beside it (BESIDE), aside, never deleted;
    a user's own files that share the stem (`t.v2.hdf5`, `t.notes.txt`) stay. Checkpoints and result records
    carry the old file's fingerprint: they are stale now."""
    stem = os.path.splitext(path)[0]
    for p in sorted({path, *glob.glob(glob.escape(stem) + ".*")}):
        if os.path.exists(p) and (p == path or BESIDE.fullmatch(p[len(stem):])):
            print(f"moved {p} aside to {set_aside(p, 'retired')}")


def read(path, reader, what):
    """reader(path), or None if there is no file. A file the reader cannot read is moved
    aside and named in a UserError; a rerun rebuilds it."""
    if not os.path.exists(path):
        return None
    try:
        return reader(path)
    except Exception as e:  # truncated, half-written or foreign: the reader's own error says which
        raise UserError(f"{path} is not a readable {what} ({type(e).__name__}): moved aside to "
                        f"{set_aside(path, 'corrupt')}; rerun to rebuild it.")


def append_log(csv_path, row):
    new = not os.path.exists(csv_path)
    with open(csv_path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def rewind_log(csv_path, start):
    """Keep only the rows before step `start` (a resumed run logs the rest again)."""
    if os.path.exists(csv_path):
        with open(csv_path) as f:
            rows = [r for r in csv.DictReader(f) if int(r["step"]) < start]
        os.remove(csv_path)
        for r in rows:
            append_log(csv_path, r)


class Journal:
    """The finished items of a long job, one file each (`<folder>/<i>.pkl`, written atomically), so that a
    job killed midway resumes where it stopped. Item i must depend on i alone. `key` names the job:
    a journal of another key (other settings, other code) is discarded when the job starts."""

    def __init__(self, folder, key):
        self.folder, stamp, text = folder, os.path.join(folder, "key.json"), json.dumps(key, sort_keys=True)
        if os.path.isdir(folder) and not (os.path.exists(stamp) and open(stamp).read() == text):
            shutil.rmtree(folder)                              # another job's items
        os.makedirs(folder, exist_ok=True)
        if not os.path.exists(stamp):
            with open(stamp + ".partial", "w") as f:
                f.write(text)
            os.replace(stamp + ".partial", stamp)
        self.found = self.count()

    def run(self, worker, item):
        """worker(job) for item (i, job), or item i's stored result (a worker process may call this)."""
        i, job = item
        path = os.path.join(self.folder, f"{i:06d}.pkl")
        if os.path.exists(path):
            with open(path, "rb") as f:
                return pickle.load(f)
        out = worker(job)
        try:
            with open(path + ".partial", "wb") as f:
                pickle.dump(out, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(path + ".partial", path)
        finally:                                   # a full disk: no half item left behind
            if os.path.exists(path + ".partial"):
                os.remove(path + ".partial")
        return out

    def count(self):
        """How many items are finished (kept for a rerun)."""
        return len(glob.glob(os.path.join(self.folder, "*.pkl")))


def torch_save(path, obj):
    """torch.save, atomically (a crash leaves the old file or none, never half of one)."""
    torch.save(obj, path + ".partial")
    os.replace(path + ".partial", path)


def copy_file(src, dst):
    """Copy a file atomically (a crash leaves no half copy at dst)."""
    shutil.copyfile(src, dst + ".partial")
    os.replace(dst + ".partial", dst)


def write_text(path, text):
    """Write a text file atomically (a crash leaves the old file or none)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".partial", "w") as f:
        f.write(text)
    os.replace(path + ".partial", path)


def write_json(path, obj):
    """Write atomically; returns the record as a reader will load it (tuples become lists)."""
    text = json.dumps(obj)
    write_text(path, text)
    return json.loads(text)


def read_json(path):
    with open(path) as f:
        return json.load(f)


def commit():
    """The short hash of the repository's HEAD ("unknown" outside a git checkout)."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def machine(threads=None):
    """What a record ran on: the CPU's model name and its family / model / stepping (one name, "AMD EPYC", has
    covered three generations here), its core count, torch's thread count (`threads`, else torch's own
    setting) and the simulator's and learner's versions. The same clone makes other bytes on another CPU
    type (docs/data.md), so a record says which."""
    if threads is None:
        threads = torch.get_num_threads()
    info = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                k, _, v = line.partition(":")
                info.setdefault(k.strip(), v.strip())
    except OSError:
        pass
    cpu = {"cpu": info.get("model name", "unknown"),
           "cpu_id": " ".join(f"{k} {info[k]}" for k in ("cpu family", "model", "stepping") if k in info) or "unknown"}
    versions = {}
    for name in ("torch", "mujoco", "robosuite"):
        try:
            versions[name] = md.version(name)
        except md.PackageNotFoundError:
            versions[name] = "missing"
    return {**cpu, "cores": os.cpu_count(), "threads": threads, **versions}


def pyplot():
    """matplotlib's pyplot on the Agg backend: figures go to files, no display needed."""
    return plt


def save_figure(fig, path, dpi=110, say=True):
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    if say:
        print(f"wrote {path}")
    return path


def heatmap(grid, cols, rows, path, title):
    """A rows x cols grid of rates in [0, 1] as a labelled heat-map PNG (NaN cells left blank)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(1.1 * len(cols) + 2, 0.5 * len(rows) + 1.5))
    ax.imshow(grid, cmap="viridis", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    for (r, c), v in np.ndenumerate(grid):
        if np.isfinite(v):
            ax.text(c, r, f"{v:.2f}", ha="center", va="center", color="w" if v < 0.6 else "k", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path, 120, say=False)


def plot_losses(csv_path, png_path):
    """A run's losses.csv as one panel per term (the validation NLLs, one per latent, share a panel)."""
    plt = pyplot()
    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    cols = [c for c in rows[0] if c not in ("step", "beta", "time_s") and any(r[c] for r in rows)]   # no valid split: no valid_nll
    panels = [[c] for c in cols if not c.startswith("valid_nll")] + ([[c for c in cols if c.startswith("valid_nll")]]
                                                                     if any(c.startswith("valid_nll") for c in cols) else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.8))
    step = [int(r["step"]) for r in rows]
    for ax, panel in zip(np.atleast_1d(axes), panels):
        for c in panel:                          # the validation NLL with each latent, in one panel
            y = np.array([float(r[c]) if r[c] else np.nan for r in rows])
            ax.plot(step, y, label=c.replace("valid_nll_", "") if len(panel) > 1 else None)
        if np.nanmin(y) > 0 and np.nanmax(y) > 100 * np.nanmin(y):
            ax.set_yscale("log")                 # the reconstruction term falls by orders of magnitude
        ax.set(title="valid_nll" if len(panel) > 1 else panel[0], xlabel="step")
        if len(panel) > 1:
            ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, png_path, 100, say=False)
