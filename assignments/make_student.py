"""Write the student copy of this repository: every solution region becomes a stub.

The chapters mark the bodies a student writes, as nbgrader marks its solution cells: the
instructor's code sits between a line `# BEGIN SOLUTION (assignment N)` and a line
`# END SOLUTION`, N being the assignment's number (its sheet: assignments/0N_<topic>.md).

`python assignments/make_student.py --out DIR` copies the repository's files (those git
tracks, plus new ones it does not ignore) to DIR, with each region replaced by

    raise NotImplementedError("Assignment N: <its title> (see assignments/0N_<topic>.md)")

so every file still imports and the rest of the pipeline stays as it is. The repository's
own test suite (tests/) is left out, since it exercises the solutions; the autograder
tests in assignments/tests/ go along unless `--hidden-tests` (then only the instructor
has them, see assignments/README.md). The copy is checked: no line of any solution
appears anywhere in it.
"""
import dataclasses
import glob
import os
import re
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from common import cli  # noqa: E402
from tasks import UserError  # noqa: E402

BEGIN = re.compile(r"^(\s*)# BEGIN SOLUTION \(assignment (\d+)\)\s*$")
END = re.compile(r"^\s*# END SOLUTION\s*$")
LEFT_OUT = ("tests/", ".ci/")       # the instructor's suite; CI


@dataclasses.dataclass
class Args:
    """Write the student copy (every solution region a stub) to --out."""
    out: str
    """folder to write (must not exist yet)"""
    hidden_tests: bool = False
    """leave assignments/tests/ out too (the instructor grades with them)"""


def titles():
    """{assignment number: (title, its sheet)} from the assignment sheets' first lines."""
    out = {}
    for sheet in sorted(glob.glob(os.path.join(ROOT, "assignments", "[0-9][0-9]_*.md"))):
        n = int(os.path.basename(sheet)[:2])
        with open(sheet) as f:
            out[n] = (f.readline().lstrip("# ").strip(), os.path.relpath(sheet, ROOT))
    return out


def regions(text):
    """[(assignment, first line, last line, indent)] of a file's solution regions (0-based, inclusive)."""
    found, open_ = [], None
    for i, line in enumerate(text.splitlines()):
        m = BEGIN.match(line)
        if m:
            if open_ is not None:
                raise ValueError(f"line {i + 1}: a solution region opens inside another")
            open_ = (int(m.group(2)), i, m.group(1))
        elif END.match(line):
            if open_ is None:
                raise ValueError(f"line {i + 1}: END SOLUTION without BEGIN")
            found.append((open_[0], open_[1], i, open_[2]))
            open_ = None
    if open_ is not None:
        raise ValueError(f"line {open_[1] + 1}: a solution region is never closed")
    return found


def stub(text, keep=()):
    """The text with every region of an assignment not in `keep` replaced by a stub; the
    solution lines removed, as a list (for the check)."""
    lines, names, removed = text.splitlines(keepends=True), titles(), []
    for n, a, b, indent in reversed(regions(text)):
        if n in keep:
            del lines[b], lines[a]              # a filled-in region: the markers go, the code stays
            continue
        title, sheet = names.get(n, (f"assignment {n}", "assignments/README.md"))
        removed += [ln.strip() for ln in lines[a + 1:b]]
        lines[a:b + 1] = [f'{indent}raise NotImplementedError("Assignment {n}: {title} (see {sheet})")\n']
    return "".join(lines), removed


def files():
    """The repository's files: tracked, plus untracked ones git does not ignore."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()
    return sorted(f for f in out if os.path.isfile(os.path.join(ROOT, f)) and not f.startswith(LEFT_OUT))


def build(out, hidden_tests=False, keep=()):
    """Write the student copy to `out`; `keep`: assignments whose solutions stay (a filled-in
    region, as the kit's check makes it). Returns {file: number of regions stubbed}."""
    if os.path.exists(out):
        raise UserError(f"{out} exists; pass a new --out folder (the student copy is written from scratch).")
    real = os.path.realpath(out)
    if os.path.commonpath([real, os.path.realpath(ROOT)]) == os.path.realpath(ROOT):
        raise UserError(f"{out} is inside the repository ({ROOT}); pass a folder outside it (a copy inside would be "
                        f"copied into the next one, and the repository's tests would collect the stubs).")
    stubbed, removed, texts = {}, [], {}
    for rel in files():
        if hidden_tests and rel.startswith("assignments/tests/"):
            continue
        src, dst = os.path.join(ROOT, rel), os.path.join(out, rel)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        if rel.endswith(".py"):
            with open(src) as f:
                text = f.read()
            new, gone = stub(text, keep)
            if gone or new != text:
                stubbed[rel] = len(regions(text)) - sum(r[0] in keep for r in regions(text))
            removed += gone
            with open(dst, "w") as f:
                f.write(new)
            texts[rel] = new
        else:
            shutil.copy2(src, dst)
            try:
                texts[rel] = open(dst).read()
            except UnicodeDecodeError:
                pass                            # a figure
    # a solution's own lines (not those the unmarked code also has) must appear nowhere in the copy
    public = {ln.strip() for rel, text in texts.items() if rel.endswith(".py") for ln in text.splitlines()}
    own = {ln for ln in removed if len(ln) > 12 and not ln.startswith("#") and ln not in public}
    leaks = [(line, rel) for line in sorted(own) for rel, text in texts.items() if line in text]
    if leaks:
        shutil.rmtree(out)
        raise RuntimeError(f"a solution line also appears elsewhere, e.g. {leaks[0][0]!r} in {leaks[0][1]}; "
                           f"the student copy was not written.")
    return stubbed


def main(args):
    stubbed = build(args.out, args.hidden_tests)
    print(f"wrote the student copy to {args.out}: {sum(stubbed.values())} solution regions stubbed in "
          f"{', '.join(sorted(stubbed))}" + ("; autograder tests left out" if args.hidden_tests else ""))


if __name__ == "__main__":
    cli.run(main, Args)
