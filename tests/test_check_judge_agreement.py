"""A check's "passed" is the grader's verdict: the check and the judge agree on every answer of the contract tests.

Every answer of the sets in tests/test_contracts_nb01_03.py, nb04_06.py and nb07_09.py (``ANSWERS``: the
solutions, the right-but-different answers, one wrong answer per contract) goes through the student-facing
check (not strict, as in a notebook) and through the grader's hidden judge (one draw, run as the probe runs
it: tests/judging.py); both must pass the right ones and both must fail the wrong ones. A wrong answer the
check lets through would lose its points only at grading time; one the judge lets through would score.
The right ones pass the check cell's hidden tests too (which the grader puts back into every submission).
The contract tests assert the words of each message; here it is the verdicts, and that no reason the
grader gives is a bare exception name.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import nbformat
import pytest

import test_contracts_nb01_03
import test_contracts_nb04_06
import test_contracts_nb07_09
from judging import JUDGES, verdicts
from solution_code import run_hidden_tests

REPO = Path(__file__).resolve().parents[1]
ANSWERS = [*test_contracts_nb01_03.ANSWERS, *test_contracts_nb04_06.ANSWERS, *test_contracts_nb07_09.ANSWERS]
#: the end of a reason for an exception raised without words: "... raised AssertionError: "
BARE = re.compile(r"raised \w+:? *$")


def test_every_judged_exercise_has_right_and_wrong_answers_in_the_set():
    assert {a.key for a in ANSWERS if a.right} == set(JUDGES) == {a.key for a in ANSWERS if not a.right}
    names = [a.name for a in ANSWERS]
    assert len(names) == len(set(names)), "two answers of the set have one name"


@pytest.mark.parametrize("answer", ANSWERS, ids=[a.name for a in ANSWERS])
def test_the_check_and_the_judge_agree(answer, monkeypatch, capsys):
    monkeypatch.setenv("LEO_QUICK", "1" if answer.quick else "0")
    result = answer.check(answer.fn)
    passed, reason, reasons = verdicts(answer.key, answer.fn, namespace=answer.namespace, quick=answer.quick)
    assert not result.not_done, result.message
    assert (result.passed, passed) == (answer.right, answer.right), (result.message, reason)
    for why in reasons:  # each wrong case's reason says what is wrong in words
        assert not BARE.search(why), why
    notebook, grade_id = answer.key.split(":")
    student = {JUDGES[answer.key].function: answer.fn, **(answer.namespace or {})}
    if answer.right:  # the check cell's own hidden tests, put back by the grader, pass it too
        run_hidden_tests(notebook, grade_id, student)
        return
    try:  # a wrong answer the hidden tests refuse is told in words, not a bare AssertionError
        run_hidden_tests(notebook, grade_id, student)
    except AssertionError as refused:
        assert str(refused).strip(), f"a hidden test of {answer.key} refuses {answer.name!r} without words"
    except Exception:  # noqa: BLE001 - the answer's own error (its message is the student's code's)
        pass


def _hidden_tests() -> list[tuple[str, str]]:
    """(where, source) of the hidden tests of every check cell of the solution notebooks."""
    out = []
    for path in sorted((REPO / "solutions").glob("[0-9][0-9]_*.ipynb")):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type == "code" and "### BEGIN HIDDEN TESTS" in cell.source:
                hidden = cell.source.split("### BEGIN HIDDEN TESTS", 1)[1].split("### END HIDDEN TESTS", 1)[0]
                out.append((f"{path.name}:{cell.metadata['nbgrader']['grade_id']}", hidden))
    return out


def test_no_assert_of_the_checks_the_judges_or_the_hidden_tests_lacks_a_message():
    """A failing ``assert`` without a message would reach a student as the bare "AssertionError"."""
    files = [REPO / "solutions" / "judges.py", *sorted((REPO / "leo_tutorial" / "checks").glob("*.py"))]
    sources = [(path.name, path.read_text()) for path in files] + _hidden_tests()
    assert len(sources) > len(files), "no hidden tests found in solutions/"
    bare = [f"{where}:{node.lineno}" for where, text in sources for node in ast.walk(ast.parse(text))
            if isinstance(node, ast.Assert) and node.msg is None]
    assert bare == []
