"""The course notebooks: solutions run (quick mode), student versions are up to date and carry no
widget state. (The student versions run up to their exercises in test_student_notebooks.py.)"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from leo_tutorial.course.build import is_up_to_date

pytestmark = pytest.mark.slow  # the slow tier (tests/conftest.py, README: Contributing)


ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = sorted((ROOT / "solutions").glob("[0-9][0-9]_*.ipynb"))
STUDENTS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
QUICK_ENV = {**os.environ, "LEO_QUICK": "1", "MPLBACKEND": "agg", "PYTHONWARNINGS": "ignore"}


def test_student_versions_are_up_to_date():
    stale = is_up_to_date(ROOT / "solutions", ROOT / "notebooks")
    assert not stale, f"notebooks/ is out of date for {stale}: run `leo build-students` and commit"


def test_every_solution_has_a_student_version():
    assert [p.name for p in SOLUTIONS] == [p.name for p in STUDENTS]
    assert len(SOLUTIONS) >= 3


@pytest.mark.parametrize("path", SOLUTIONS + STUDENTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_saved_without_widget_state(path):
    nb = json.loads(path.read_text())
    assert "widgets" not in nb.get("metadata", {}), f"{path.name} carries widget state; clear it before saving"


def test_solutions_run_under_nbval_lax():
    """Every solution notebook runs top to bottom in a fresh kernel (quick mode)."""
    cmd = [sys.executable, "-m", "pytest", "--nbval-lax", "-p", "no:cacheprovider", "-q", "-o", "addopts=",
           "--nbval-cell-timeout=600", *map(str, SOLUTIONS)]
    res = subprocess.run(cmd, cwd=ROOT, env=QUICK_ENV, capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-2000:]
