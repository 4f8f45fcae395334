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
    if answer.right:  # the check cell's own hidden tests, put back by the grader, pass it too
        notebook, grade_id = answer.key.split(":")
        run_hidden_tests(notebook, grade_id, {JUDGES[answer.key].function: answer.fn, **(answer.namespace or {})})


def test_no_assert_of_the_checks_or_the_judges_lacks_a_message():
    """A failing ``assert`` without a message would reach a student as the bare "AssertionError"."""
    files = [REPO / "solutions" / "judges.py", *sorted((REPO / "leo_tutorial" / "checks").glob("*.py"))]
    bare = [f"{path.name}:{node.lineno}" for path in files for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Assert) and node.msg is None]
    assert bare == []
