"""The course's hidden judges run on a function in this process, as ``leo grade`` runs them in a kernel.

``verdicts("01_block_world:check_pixel_to_world", fn)`` draws the judge's cases with a seeded generator,
runs its prelude and ``adapt`` on "the kernel side" (here), sends the arguments and the answers through
the probe's JSON codec, and returns ``verdict``'s (passed, reason) with the reason of each wrong case.
Only the kernel is left out (``tests/test_contracts_nb07_09.py`` runs the real probe in an IPython shell).
"""
from __future__ import annotations

import json
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from leo_tutorial.course import judge as judge_mod
from leo_tutorial.course.judge import grader_module

REPO = Path(__file__).resolve().parents[1]
JUDGES = grader_module(REPO / "solutions" / "judges.py").JUDGES


def probe(judge, fn, case, namespace: dict | None = None) -> dict:
    """One case as the probe runs it in the kernel: the args decoded from JSON, the answer encoded.
    ``namespace``: the notebook's other variables (``_ns`` of the judge's ``adapt``)."""
    args, kwargs = (case, {}) if isinstance(case, tuple) else ((), dict(case)) if isinstance(case, dict) else ((case,), {})
    args, kwargs = judge_mod.decode(json.loads(json.dumps(judge_mod.encode([list(args), kwargs]))))
    kernel: dict = {"_ns": dict(namespace or {})}
    exec(textwrap.dedent(judge.prelude), kernel)  # noqa: S102 - the course's own prelude text
    adapted = eval(f"lambda fn: ({judge.adapt})", kernel)(fn) if judge.adapt else fn  # noqa: S307
    try:
        result = {"out": judge_mod.encode(adapted(*args, **kwargs))}
        if judge.inputs_unchanged:
            result["inputs_after"] = judge_mod.encode(list(args) + [kwargs])
    except NotImplementedError:
        result = {"error": "NotImplementedError"}
    except Exception as exc:  # noqa: BLE001 - the probe reports any error
        result = {"error": f"{type(exc).__name__}: {str(exc)[:200]}"}
    return json.loads(json.dumps(result))


def verdicts(key: str, fn, seed: int = 0, namespace: dict | None = None, quick: bool = True
             ) -> tuple[bool, str, list[str]]:
    """(passed, reason, the reason of each wrong case) of the judge ``key`` on ``fn``, one draw of the grader."""
    judge = JUDGES[key]
    cases = judge.draw(np.random.default_rng(seed), quick)
    results = [probe(judge, fn, case, namespace) for case in cases]
    passed, reason = judge_mod.verdict(judge, cases, {"nonce": "n", "results": results}, "n")
    each = [judge_mod.verdict(judge, [c], {"nonce": "n", "results": [r]}, "n")[1] for c, r in zip(cases, results)]
    return passed, reason, [r for r in each if r]


class Answer(NamedTuple):
    """One answer of the contract tests' sets (``ANSWERS`` of tests/test_contracts_*.py), for the tests that run
    them all: the check and the judge agree on it (tests/test_check_judge_agreement.py)."""

    name: str                 # "pixel_to_world: x and y swapped"
    key: str                  # the judge's column, "01_block_world:check_pixel_to_world"
    check: Callable           # check(fn) -> CheckResult: the exercise's check, or what the check cell passes it
    fn: Callable              # the answer the judge calls
    right: bool               # a right answer (the solution's, or one that is right but different)
    namespace: dict | None = None   # the notebook's other variables the judge reads (notebook 09's configs)
    quick: bool = True        # the grading mode (LEO_QUICK) the check and the judge run in
