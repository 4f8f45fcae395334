"""The student notebooks run up to their exercises in a fresh kernel (quick mode): the only errors
are the unfinished exercises' NotImplementedError, and each exercise's check says "not done yet".
(A file of its own so that `pytest -n 2 --dist loadfile` runs it beside the solutions' run.)"""
import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.slow  # the slow tier (tests/conftest.py, README: Contributing)


ROOT = Path(__file__).resolve().parents[1]
STUDENTS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


@pytest.mark.parametrize("path", STUDENTS, ids=lambda p: p.name)
def test_student_version_runs_to_its_exercises(path, tmp_path):
    """A fresh student notebook runs; the only errors are the unfinished exercises'."""
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3", allow_errors=True,
                            resources={"metadata": {"path": str(tmp_path)}})
    old = dict(os.environ)
    os.environ.update(LEO_QUICK="1", MPLBACKEND="agg")
    try:
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(old)
    errors = [(i, o.get("ename")) for i, c in enumerate(nb.cells) if c.cell_type == "code"
              for o in c.get("outputs", []) if o.get("output_type") == "error"]
    bad = [(i, e) for i, e in errors if e != "NotImplementedError"]
    assert not bad, f"{path.name}: unexpected errors in cells {bad}"
    exercises = [c for c in nb.cells if c.get("metadata", {}).get("nbgrader", {}).get("solution")]
    if not exercises:
        return
    texts = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    html = json.dumps([o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])])
    assert "not done yet" in (texts + html).lower()
