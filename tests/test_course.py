"""Student-version build, staleness check, authoring helpers and the checks framework.

All in-process and kernel-free (well under a second each); the grading pipeline, which
starts kernels, is tested in tests/test_grading.py.
"""
from __future__ import annotations

from pathlib import Path

import nbformat
import numpy as np
import pytest

from leo_tutorial import checks
from leo_tutorial.checks import CheckFailure, CheckResult, check, compare_on_cases, expect, for_all
from leo_tutorial.course.authoring import check as check_cell
from leo_tutorial.course.authoring import code, md, new_notebook, solution, write_notebook
from leo_tutorial.course.build import BUILD_COMMAND, build_students, is_up_to_date

REPO = Path(__file__).resolve().parents[1]


def _source_notebook(path: Path) -> Path:
    nb = new_notebook([
        md("# 01 - Test"),
        code("import math"),
        solution("""
            def double(x):
                ### BEGIN SOLUTION
                return 2 * x  # SECRET-ANSWER
                ### END SOLUTION
        """, grade_id="double"),
        check_cell("assert double(2) == 4", grade_id="check_double", points=2,
                   hidden="assert double(-3) == -6  # SECRET-HIDDEN"),
    ])
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {"m": {}}}}
    nb.cells[1].outputs = [nbformat.v4.new_output("stream", name="stdout", text="old output")]
    nb.cells[1].execution_count = 7
    nb.cells[1].metadata["execution"] = {"iopub.status.busy": "2024-01-01T00:00:00"}
    return write_notebook(nb, path)


def test_build_students_clears_solutions_hidden_tests_outputs_widgets(tmp_path):
    src = _source_notebook(tmp_path / "solutions" / "01_test.ipynb")
    written = build_students(tmp_path / "solutions", tmp_path / "notebooks")
    assert written == [tmp_path / "notebooks" / "01_test.ipynb"]
    text = written[0].read_text()
    assert "SECRET" not in text and "old output" not in text and "widget-state" not in text
    nb = nbformat.read(written[0], as_version=4)
    assert nb.cells[2].source == "def double(x):\n    # YOUR CODE HERE\n    raise NotImplementedError()"
    assert nb.cells[3].source == "assert double(2) == 4"
    assert nb.cells[1].outputs == [] and nb.cells[1].execution_count is None
    assert "execution" not in nb.cells[1].metadata and "widgets" not in nb.metadata
    grade_meta = nb.cells[3].metadata
    assert grade_meta["nbgrader"]["points"] == 2 and grade_meta["nbgrader"]["grade"] is True
    assert grade_meta["editable"] is False and grade_meta["deletable"] is False
    assert nb.cells[2].metadata["nbgrader"]["solution"] is True
    assert "SECRET-ANSWER" in src.read_text()  # the source is never modified


def test_build_is_deterministic_and_idempotent(tmp_path):
    _source_notebook(tmp_path / "solutions" / "01_test.ipynb")
    (first,) = build_students(tmp_path / "solutions", tmp_path / "a")
    (second,) = build_students(tmp_path / "solutions", tmp_path / "b")
    assert first.read_bytes() == second.read_bytes()
    mtime = first.stat().st_mtime_ns
    build_students(tmp_path / "solutions", tmp_path / "a")
    assert first.stat().st_mtime_ns == mtime  # unchanged content is not rewritten


def test_is_up_to_date_detects_stale_and_missing(tmp_path):
    sol, out = tmp_path / "solutions", tmp_path / "notebooks"
    _source_notebook(sol / "01_test.ipynb")
    _source_notebook(sol / "02_other.ipynb")
    assert is_up_to_date(sol, out) == ["01_test.ipynb", "02_other.ipynb"]
    build_students(sol, out)
    assert is_up_to_date(sol, out) == []
    nb = nbformat.read(sol / "01_test.ipynb", as_version=4)
    nb.cells[0].source = "# 01 - Changed"
    nbformat.write(nb, sol / "01_test.ipynb")
    assert is_up_to_date(sol, out) == ["01_test.ipynb"]


def test_build_rejects_bad_input(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        build_students(tmp_path / "missing", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no .ipynb"):
        build_students(tmp_path / "empty", tmp_path / "out")
    bad = new_notebook([code("### BEGIN SOLUTION\nx = 1\n### END SOLUTION")])
    (tmp_path / "bad").mkdir()
    nbformat.write(bad, tmp_path / "bad" / "01_bad.ipynb")
    with pytest.raises(ValueError, match="not marked as a solution cell"):
        build_students(tmp_path / "bad", tmp_path / "out")
    with pytest.raises(ValueError, match="used by two cells"):
        new_notebook([solution("x = 1", grade_id="x"), check_cell("x", grade_id="x")])
    with pytest.raises(ValueError, match="grade_id"):
        solution("x = 1", grade_id="has space")


def test_repo_notebooks_are_up_to_date():
    """notebooks/ must be the build of solutions/; if this fails, run the command it names."""
    if not list((REPO / "solutions").glob("*.ipynb")):
        pytest.skip("no solutions/*.ipynb yet")
    stale = is_up_to_date(REPO / "solutions", REPO / "notebooks")
    assert not stale, f"notebooks/ is out of date for {stale}: run `{BUILD_COMMAND}` and commit notebooks/"


# --------------------------------------------------------------------------- checks framework
def _ref_scale(x, k=2.0):
    return k * x


@check(points=2)
def check_scale(fn):
    compare_on_cases(fn, _ref_scale, [(10.0,), (3.0,), (0.5,), {"x": 1.0, "k": 3.0}], atol=1e-9)
    return "scales nicely"


def test_lessons_say_what_their_sources_and_result_files_say_now():
    """Every solutions/NN notebook is what its solutions/src script renders *today*: the figures the
    prose quotes from runs come from the result files through ``authoring.recorded`` when the
    lesson is authored, so a result file that changes (a run re-done, a log extended) makes the
    lesson stale here instead of leaving a number in the text that no file holds. And no
    dated changelog line ("Until 2026-12-17 ...") is left in a lesson's text."""
    import re
    import runpy

    scripts = sorted((REPO / "solutions" / "src").glob("nb*.py"))
    assert len(scripts) == len(list((REPO / "solutions").glob("[0-9][0-9]_*.ipynb")))
    stale, dated = [], []
    for script in scripts:
        text = script.read_text(encoding="utf-8")
        target = re.search(r'write_notebook\(new_notebook\(cells\), "(solutions/[^"]+)"\)', text).group(1)
        cells = runpy.run_path(str(script), run_name="render")["cells"]
        saved = nbformat.read(REPO / target, as_version=4).cells
        if [(c.cell_type, c.source) for c in cells] != [(c.cell_type, c.source) for c in saved]:
            stale.append(f"{target} (run: .venv/bin/python {script.relative_to(REPO)})")
        for cell in saved:
            if cell.cell_type == "markdown" and re.search(r"\b20\d\d-\d\d-\d\d\b", cell.source):
                dated.append(f"{target}: {re.search(r'.{0,40}20[0-9]{2}-[0-9]{2}-[0-9]{2}.{0,20}', cell.source).group(0)}")
    assert not stale, f"lessons out of date with their sources or result files: {stale}"
    assert not dated, f"dated changelog lines in lessons: {dated}"


def test_recorded_figures_name_the_file_and_key_when_missing():
    from leo_tutorial.course.authoring import recorded

    log = "results/sweeps/course_recorded/HB1_hsdqfd-20-invariant-modified_s0_e9ef8a/log.jsonl"
    assert recorded(log, "0.step", "{}") == "0"
    with pytest.raises(FileNotFoundError, match="no such result file"):
        recorded("results/none.json", "x")
    with pytest.raises(KeyError, match="'nope' is not in the file"):
        recorded(log, "-1.nope")


def test_check_passes(capsys):
    res = check_scale(_ref_scale)
    assert res == CheckResult("check_scale", True, 2, 2, res.message) and res
    assert "[passed] check_scale" in capsys.readouterr().out


def test_check_not_done_yet_prints_no_traceback(capsys):
    def scale(x, k=2.0):
        raise NotImplementedError()

    res = check_scale(scale)
    out = capsys.readouterr().out
    assert not res.passed and res.points == 0 and res.max_points == 2
    assert "not done yet" in out and "`scale`" in out and "Traceback" not in out
    with pytest.raises(NotImplementedError, match="not done yet"):
        check_scale(scale, strict=True)


def test_check_reports_smallest_failing_case_without_reference_code(capsys):
    def scale(x, k=2.0):
        return k * x if x < 2 else k * x + 1  # wrong for the big inputs only

    res = check_scale(scale)
    out = capsys.readouterr().out
    assert not res.passed
    assert "2 of 4 cases wrong, smallest: scale(x=3.0)" in out  # 3.0 is smaller than 10.0
    assert "expected: 6.0" in out and "got:      7.0" in out
    assert "_ref_scale" not in out and "k * x" not in out


def test_check_student_exception_and_strict_env(capsys, monkeypatch):
    def scale(x, k=2.0):
        return {}["missing"]

    res = check_scale(scale)
    assert "raised KeyError: 'missing'" in res.message and "Traceback" not in capsys.readouterr().out
    with pytest.raises(AssertionError, match="not right yet"):
        check_scale(scale, strict=True)
    monkeypatch.setenv(checks.STRICT_ENV, "1")
    with pytest.raises(AssertionError):
        check_scale(scale)
    assert check_scale(_ref_scale).passed  # strict mode never raises on success


def test_compare_arrays_and_properties():
    def ref(a):
        return np.asarray(a, dtype=float) / 2

    with pytest.raises(CheckFailure, match=r"expected shape \(3,\), got shape \(2,\)"):
        compare_on_cases(lambda a: ref(a)[:2], ref, [np.arange(3)])
    with pytest.raises(CheckFailure, match="1 of 3 entries differ, first at index \\(2,\\)"):
        compare_on_cases(lambda a: ref(a) + np.array([0, 0, 1]), ref, [np.arange(3)])
    assert compare_on_cases(ref, ref, [np.arange(3), np.ones((2, 2))]) == 2

    def norm(v):
        v = np.asarray(v, float)
        return v / np.linalg.norm(v) if v[0] else v  # forgets to normalise when v[0] == 0

    with pytest.raises(CheckFailure, match=r"should return a unit vector.*2 of 3 cases.*norm\(v=\[0, 3\]\)"):
        for_all(norm, [[1, 0], [0, 3], [0, 30]], lambda args, out: bool(np.isclose(np.linalg.norm(out), 1)),
                "return a unit vector")
    with pytest.raises(CheckFailure, match="nope"):
        expect(False, "nope")
    with pytest.raises(ValueError, match="cases is empty"):
        compare_on_cases(ref, ref, [])


def test_checks_package_lazy_modules():
    import leo_tutorial.checks as checks

    with pytest.raises(AttributeError, match="nb99"):
        checks.nb99  # noqa: B018
    assert checks.check is check
