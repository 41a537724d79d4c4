"""The course kit (assignments/): in the full repository every assignment's autograder tests
pass; in the student copy (assignments/make_student.py) every one fails; filling one
assignment's regions back in makes exactly that assignment's tests pass."""
import importlib.util
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT

spec = importlib.util.spec_from_file_location("make_student", os.path.join(ROOT, "assignments", "make_student.py"))
make_student = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_student)
ASSIGNMENTS = sorted(make_student.titles())


def outcomes(root, tmp_path, tag):
    """{assignment: [passed?, ...]} of the autograder tests under `root` (skipped ones left out)."""
    xml = str(tmp_path / f"{tag}.xml")
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "assignments/tests",
                    f"--junitxml={xml}"], cwd=root, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    out = {}
    for case in ET.parse(xml).getroot().iter("testcase"):
        if case.find("skipped") is not None:
            continue
        n = int(re.search(r"test_a(\d\d)_", case.get("classname")).group(1))
        out.setdefault(n, []).append(case.find("failure") is None and case.find("error") is None)
    return out


def test_regions_are_well_formed_and_every_assignment_has_a_sheet_regions_and_tests():
    with pytest.raises(ValueError, match="never closed"):
        make_student.regions("x = 1\n    # BEGIN SOLUTION (assignment 2)\n    y = 2\n")
    text = "def f():\n    # BEGIN SOLUTION (assignment 2)\n    return 3\n    # END SOLUTION\n"
    assert make_student.regions(text) == [(2, 1, 3, "    ")]
    stubbed, removed = make_student.stub(text)
    assert "return 3" not in stubbed and 'raise NotImplementedError("Assignment 2:' in stubbed and removed == ["return 3"]
    assert make_student.stub(text, keep={2})[0] == "def f():\n    return 3\n"        # filled in: markers gone
    found = set()
    for rel in make_student.files():
        if rel.endswith(".py") and not rel.startswith("assignments/"):
            found |= {r[0] for r in make_student.regions(open(os.path.join(ROOT, rel)).read())}
    tests = {int(m.group(1)) for f in os.listdir(os.path.join(ROOT, "assignments", "tests"))
             if (m := re.match(r"test_a(\d\d)_", f))}
    assert len(ASSIGNMENTS) >= 6 and found == tests == set(ASSIGNMENTS)


@pytest.mark.slow
def test_the_kit_full_repo_passes_student_copy_fails_one_filled_region_passes(tmp_path):
    full = outcomes(ROOT, tmp_path, "full")
    assert sorted(full) == ASSIGNMENTS and all(all(v) for v in full.values()), full
    student = str(tmp_path / "student")
    make_student.build(student)
    for rel in make_student.files():                          # no solution region is left anywhere
        path = os.path.join(student, rel)
        assert not rel.endswith(".py") or not make_student.regions(open(path).read()), rel
    got = outcomes(student, tmp_path, "student")
    assert all(not any(v) for v in got.values()), got       # every assignment's tests fail
    for k in ASSIGNMENTS:
        filled = str(tmp_path / f"filled{k}")
        make_student.build(filled, keep={k})
        got = outcomes(filled, tmp_path, f"filled{k}")
        assert all(got[k]), (k, got[k])                       # that assignment passes ...
        assert all(not any(v) for n, v in got.items() if n != k), (k, got)   # ... and only that one
