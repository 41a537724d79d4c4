"""Episodes in worker processes: in attempt order whatever the worker count, and resumable.

01_data.py's `collect`, datagen/mimicgen.py's `generate` and datagen/teleop.py's source demos all make a dataset
the same way: attempt i (its seed made from i alone) runs in one of `workers` processes, the
results are taken in attempt order, successes are counted until enough have succeeded, and the
episodes stream into the file's writer. Each finished attempt is also kept in a journal beside
the output (artifacts.Journal), so that a run that is killed resumes with the attempts it
finished. An image dataset takes about 40 minutes per task on one core here, and a session can
end at any time. The resumed file is the same, byte for byte (tests/test_data.py).

Imports common/artifacts.py and common/trial_goals.py (the code digest); imported by 01_data.py.
"""
import functools
import multiprocessing as mp
import sys

from tqdm import tqdm

from common import artifacts, trial_goals

# The files an episode's making runs through (the task files are in every digest): a journal made by other
# code is not resumed from
MAKING = ("01_data.py", "datagen/poses.py", "datagen/mimicgen.py", "datagen/teleop.py")


def _plain(worker, item):
    return worker(item[1])


def attempts(worker, job, n, workers=1, max_attempts=None, keep_failures=False, desc="collect", tally=None,
             journal=None):
    """Yield the episodes of worker(job(0)), worker(job(1)), ... (in `workers` processes) until
    `n` have succeeded, failures too if `keep_failures`. Attempt i depends on i alone and results
    are taken in order, so the episodes are the same whatever the worker count. `tally` (a
    dict) gets the attempt and success counts. journal: (folder, key): each finished attempt is
    kept there (artifacts.Journal), so a killed run resumes with the same episodes (write_new clears it)."""
    max_attempts, kept, started, finished = max_attempts or 3 * n + 10, 0, 0, 0
    if journal:   # the key: the job, and the code an episode's making runs through
        code = trial_goals.code_digest([], (job(0), job(1)), files=MAKING)
        journal = artifacts.Journal(journal[0], {"worker": f"{worker.__module__}.{worker.__name__}", "code": code,
                                                 "key": journal[1]})
        if journal.found:
            print(f"resuming: {journal.found} finished attempts in {journal.folder}")
    run = functools.partial(journal.run if journal else _plain, worker)
    bar = tqdm(total=n, desc=desc, unit="demo")
    pool, done = mp.get_context("spawn").Pool(workers) if workers > 1 else None, False
    try:
        while kept < n and started < max_attempts:
            batch = [(started + i, job(started + i)) for i in range(min(max(2 * workers, 1), max_attempts - started))]
            started += len(batch)
            for ep in (pool.imap(run, batch) if pool else map(run, batch)):
                finished += 1
                kept += bool(ep["success"])
                bar.set_postfix(episodes=finished, success_rate=f"{kept / finished:.2f}", refresh=False)
                bar.update(bool(ep["success"]))
                if tally is not None:
                    tally.update(attempts=finished, successes=kept)
                if ep["success"] or keep_failures:
                    yield ep
                if kept >= n:         # before the next item: map would run one more attempt to look at it
                    break
        done = True
    finally:   # done: the batch in flight finishes (terminate() can kill a worker mid-write, locking the pipe)
        bar.close()
        if pool:
            (pool.close if done else pool.terminate)(), pool.join()
    if kept < n:
        print(f"warning: only {kept} of {n} demos succeeded in {finished} episodes", file=sys.stderr)
