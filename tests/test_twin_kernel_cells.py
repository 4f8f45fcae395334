"""Which cells the twins' second kernel runs (:mod:`leo_tutorial.course.twin_kernel`), read from the cells alone.

No kernel starts here: the grading through both kernels is ``tests/test_grading_twin_kernel.py``.
"""
from __future__ import annotations

from pathlib import Path

import nbformat

from leo_tutorial.course import judge, twins
from leo_tutorial.course.grade import course_exercises, prepare, twin_checks
from leo_tutorial.course.twin_kernel import ANCHOR, cell_names, needed_cells, twin_notebook

REPO = Path(__file__).resolve().parents[1]


def test_a_cell_binds_and_needs_what_it_reads_from_earlier_cells():
    binds, needs = cell_names("x = x + 1\nfor i in range(3):\n    y = i\n"
                              "def f(a):\n    return np.sum(a) + y + z\n%matplotlib inline\nobj.attr = 3\n")
    assert binds == {"x", "i", "y", "f", "obj"}
    assert needs == {"x", "np", "z", "obj", "get_ipython"}  # y, i: its own; range, sum: builtins
    assert cell_names("def broken(:\n") is None


def test_the_closure_follows_names_and_stops_at_the_check_cell():
    cells = {0: ({"np"}, set()), 1: ({"big"}, {"train"}), 2: ({"helper"}, {"np"}), 3: ({"f"}, {"helper"}),
             5: ({"later"}, set())}
    assert needed_cells(cells, {"f"}, before=4) == {0, 2, 3}
    assert needed_cells(cells, {"later"}, before=4) == set()


def test_notebook_01_runs_its_imports_and_the_two_answers_not_the_env_steps():
    course = course_exercises(REPO / "solutions")
    judges = judge.load_judges(REPO / "solutions" / "judges.py")
    found = twins.load_twins(REPO / "solutions" / "judges.py", {e.column for nb in course for e in course[nb]})
    mine, given, aliases = twin_checks(REPO / "solutions", course, found, judges)["01_block_world"]
    nb, where = prepare(REPO / "solutions" / "01_block_world.ipynb", course["01_block_world"])
    probes = [{"key": e.grade_id, "after": where[e.grade_id], "code": "probe"} for e in course["01_block_world"]
              if e.column in mine]
    by_id = {e.grade_id: judges[e.column] for e in course["01_block_world"] if e.column in judges}
    out, placed = twin_notebook(nb, where, probes, by_id, given, {n for t in mine.values() for n in t}, aliases)
    sources = [c.source for c in out.cells]
    assert sources[0] == ANCHOR and sources[1].startswith("import numpy as np")
    assert [s.split("(")[0] for s in sources[2:]] == ["def pixel_to_world", "def world_to_pixel"]
    assert not any("world_to_pixel(cube" in s for s in sources)  # the given cell that uses the camera's twin
    assert [(p["key"], p["after"], p["always"]) for p in placed] == [("check_pixel_to_world", 2, True),
                                                                      ("check_world_to_pixel", 3, True)]
    assert isinstance(nbformat.writes(out), str)
