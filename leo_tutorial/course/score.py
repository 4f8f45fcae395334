"""Scoring: the course's graded cells, the judges' probes, the twin checks, and each exercise's points.

Every graded cell (nbgrader ``grade: true``, ``solution: false``) of ``solutions/*.ipynb`` is
an :class:`Exercise`; its points come from the solutions notebook. After a submission has
run (:mod:`leo_tutorial.course.execute`), each exercise scores full points when its graded
cell ran without error and its judge (if any, from the grader-only ``solutions/judges.py``,
:mod:`leo_tutorial.course.judge`) agreed with the references computed in this process, 0
otherwise, with a short reason: ``not done yet (NotImplementedError)``, ``timeout``,
``kernel died``, ``missing notebook``, ``check cell deleted``, ``hidden test: ...``, or the
error name and the first line of its message. An exercise whose library twin the submission
reaches (:mod:`leo_tutorial.course.twins`) scores 0; one graded on a trained agent is
scored by :mod:`leo_tutorial.course.agent_grade`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import nbformat
from nbformat import NotebookNode

from leo_tutorial.course import agent_grade
from leo_tutorial.course import judge as judge_mod
from leo_tutorial.course import twins as twins_mod
from leo_tutorial.course.build import solution_notebooks, validate_source
from leo_tutorial.course.execute import TIMEOUT_ENAME, Run, RunSettings, first_line, strip_ansi
from leo_tutorial.course.submissions import printable, student_folder

__all__ = ["NOT_DONE", "Exercise", "course_exercises", "draw_probes", "failed", "refuse_twin_uses",
           "score_agents", "score_notebook", "twin_checks"]

NOT_DONE = "not done yet (NotImplementedError)"


@dataclass(frozen=True)
class Exercise:
    """One graded cell of a course notebook."""

    notebook: str  # file stem, e.g. "01_pixels"
    grade_id: str
    points: float
    source: str  # the instructor's cell source, hidden tests included

    @property
    def column(self) -> str:
        return f"{self.notebook}:{self.grade_id}"


def _is_autograded(cell: NotebookNode) -> bool:
    meta = cell.get("metadata", {}).get("nbgrader", {})
    return cell.get("cell_type") == "code" and bool(meta.get("grade")) and not meta.get("solution")


def course_exercises(solutions_dir: str | Path = "solutions") -> dict[str, list[Exercise]]:
    """The graded cells of every ``solutions_dir/*.ipynb``, by notebook stem, in cell order.

    Cells that are both solution and graded (nbgrader's manually graded answers) are not
    auto-graded and so not listed.
    """
    course: dict[str, list[Exercise]] = {}
    for path in solution_notebooks(solutions_dir):
        nb = nbformat.read(path, as_version=4)
        validate_source(nb, where=str(path))
        course[path.stem] = [
            Exercise(path.stem, c.metadata.nbgrader.grade_id, c.metadata.nbgrader.points, c.source)
            for c in nb.cells
            if _is_autograded(c)
        ]
    return course


def twin_checks(solutions_dir: str | Path, course: dict[str, list[Exercise]], twins: dict[str, tuple[str, ...]],
                judges: dict[str, judge_mod.Judge]) -> dict[str, tuple[dict, set, dict]]:
    """What the static twin check of each notebook needs, from the solutions notebooks.

    Per notebook stem with twins (``TWINS`` of ``judges.py``, ``twins``): (its exercises'
    twins, the text of its given code cells -- the course's own code, which may use the
    library --, and the names the given code binds to a twin, but the exercises' own function
    names). :func:`leo_tutorial.course.reading.inspect_submission` takes one of these and
    :func:`leo_tutorial.course.twins.library_uses` checks a submission's cells with it.
    """
    out = {}
    for path in solution_notebooks(solutions_dir):
        mine = {e.column: twins[e.column] for e in course.get(path.stem, []) if e.column in twins}
        if not mine:
            continue
        nb = nbformat.read(path, as_version=4)
        given = [c.source for c in nb.cells if c.get("cell_type") == "code"
                 and not c.get("metadata", {}).get("nbgrader", {}).get("grade")
                 and not c.get("metadata", {}).get("nbgrader", {}).get("solution")]
        own = {judges[e.column].function for e in course[path.stem] if e.column in judges}
        aliases = {k: v for k, v in twins_mod.aliases_in(given, {n for t in mine.values() for n in t}).items()
                   if k not in own}
        out[path.stem] = (mine, {g.strip() for g in given}, aliases)
    return out


def draw_probes(exercises: list[Exercise], judges: dict[str, judge_mod.Judge], where: dict[str, int],
                twin_names: dict[str, tuple[str, ...]], seed: tuple[int, ...],
                quick: bool, kill_others: bool = False) -> tuple[dict[str, tuple], list[dict]]:
    """The judges' inputs for one submission, and the probe cells that put them to its functions.

    For each exercise with a judge whose graded cell is there (``where``: grade_id -> cell
    index), cases are drawn with a generator seeded by ``seed`` (``quick``: the grading mode).
    ``twin_names``: exercise column -> the library's twins, poisoned while that probe calls the
    student's function; ``kill_others``: the probes kill the sandbox's other processes first (only
    in the sandbox, see :func:`leo_tutorial.course.judge.probe_source`). Returns (grade_id -> (judge, cases, nonce), the probes for
    :func:`leo_tutorial.course.execute.execute`).
    """
    import numpy as np

    rng = np.random.default_rng(list(seed))
    judged, probes = {}, []
    for ex in exercises:
        judge = judges.get(ex.column)
        if judge is None or ex.grade_id not in where:
            continue
        cases = judge.draw(rng, quick)
        code, nonce = judge_mod.probe_source(judge, cases, poison=tuple(twin_names.get(ex.column, ())),
                                             kill_others=kill_others)
        judged[ex.grade_id] = (judge, cases, nonce)
        probes.append({"key": ex.grade_id, "after": where[ex.grade_id], "code": code})
    return judged, probes


def _reason(entry: dict) -> str:
    ename = first_line(entry.get("ename", ""))
    if ename == TIMEOUT_ENAME:
        return "timeout"
    if ename == "NotImplementedError":
        return NOT_DONE
    first = first_line(entry.get("evalue", ""))
    return f"{ename}: {first}" if first else ename


def _judge_clean_cell(res: dict, ex: Exercise, run: Run, judged: dict[str, tuple]) -> None:
    """``res`` of an exercise whose graded cell ran cleanly: its judge's verdict on the probe's answer."""
    judge, cases, nonce = judged[ex.grade_id]
    answer = run.probes.get(ex.grade_id)
    try:
        ok, why = judge_mod.verdict(judge, cases, (answer or {}).get("reply"), nonce)
    except Exception as exc:  # noqa: BLE001 - a bug in judges.py must not stop the batch
        ok, why = False, f"grader error in the judge ({type(exc).__name__}: {first_line(exc)})"
    if not ok and answer is None:
        why = ("timeout" if run.over_time else "kernel died" if run.dead
               else "hidden test: the probe did not run")
    elif not ok and (answer or {}).get("why"):  # the twins' second kernel did not answer (its reason)
        why = str(answer["why"])
    res["points"], res["reason"] = (ex.points, "") if ok else (0, why[:500])
    if not ok and isinstance((answer or {}).get("reply"), dict) and answer["reply"].get("twin"):
        res["library_twin"] = True


def _failed_cell(res: dict, i: int, run: Run, graded: list[int]) -> None:
    """``res`` of an exercise whose graded cell (index ``i``) raised: the reason and the error's details."""
    entry = run.cells[i]
    res["reason"] = _reason(entry)
    res["error"] = {
        "ename": first_line(entry.get("ename", "")),
        "evalue": strip_ansi(entry.get("evalue", ""))[:1000],
        "traceback": strip_ansi("\n".join(map(str, entry.get("traceback", []) or [])))[-3000:],
    }
    if res["reason"] != "timeout" and res["reason"] != NOT_DONE:
        # A check failing because an earlier exercise cell is still the stub
        # (e.g. NameError) is "not done yet", not a bug in the student's code.
        prev = max((g for g in graded if g < i), default=-1)
        if any(run.cells.get(j, {}).get("ename") == "NotImplementedError" for j in range(prev + 1, i)):
            res["reason"] = NOT_DONE


def score_notebook(where: dict[str, int], exercises: list[Exercise], run: Run, judged: dict[str, tuple]) -> dict:
    """Per-exercise points, reasons and error details for one executed submission.

    An exercise with a judge scores only when its graded cell ran cleanly *and* the judge's
    answers, computed by the student's function on grader-chosen inputs, match the
    references computed here.
    """
    results: dict[str, dict] = {}
    graded = sorted(where.values())
    for ex in exercises:
        res = {"points": 0, "max_points": ex.points, "reason": "", "judged": ex.grade_id in judged}
        i = where.get(ex.grade_id)
        if i is None:
            res["reason"] = "check cell deleted"
        elif i in run.cells and run.cells[i].get("status") == "ok":
            if ex.grade_id in judged:
                _judge_clean_cell(res, ex, run, judged)
            else:
                res["points"] = ex.points
        elif i in run.cells:
            _failed_cell(res, i, run, graded)
        elif run.over_time:
            res["reason"] = "timeout"
        elif run.dead:
            res["reason"] = "kernel died"
        else:
            res["reason"] = f"not run ({run.failure or 'grader error'})"
        results[ex.grade_id] = res
    return results


def refuse_twin_uses(results: dict, exercises: list[Exercise], twin_uses: dict[str, str]) -> None:
    """Score 0 in ``results`` (of :func:`score_notebook`) every exercise the static twin check found
    reaching its library twin (``twin_uses``: column -> reason), whatever its cell and judge said."""
    for ex in exercises:
        if ex.column in twin_uses:
            results[ex.grade_id].update(points=0, reason=twin_uses[ex.column], library_twin=True)


def failed(path: Path | None, exercises: list[Exercise], why: str) -> dict:
    """The report of a notebook that could not be graded at all: every exercise 0, for ``why``."""
    zero = {e.grade_id: {"points": 0, "max_points": e.points, "reason": why, "judged": False} for e in exercises}
    return {"path": str(path) if path else None, "status": why, "seconds": 0.0, "exercises": zero}


def score_agents(report: dict, path: Path, exercises: list[Exercise], agent_judges: dict[str, agent_grade.AgentJudge],
                 submissions_root: Path, seed: int, settings: RunSettings, uid: int | None) -> None:
    """Score the exercises graded on a trained agent (``AGENT_JUDGES``) from the run folders handed
    in beside the notebook (:mod:`leo_tutorial.course.agent_grade`), whatever the check cell did.

    ``seed``: the batch's seed (one set of held-out scenes for the class). The results replace
    those exercises in ``report["exercises"]``; what the grader's player measured of the runs --
    the weights' ``digests``, the agents' ``fingerprints`` and the ``recorded`` agents they are -- goes to
    ``report["agent_runs"]``, for :func:`leo_tutorial.course.report.build_summary`.
    """
    for ex in exercises:
        judge = agent_judges.get(ex.column)
        if judge is None or ex.grade_id not in report.get("exercises", {}):
            continue
        folder = student_folder(path, submissions_root)
        try:
            result = agent_grade.grade_agent(judge, path, folder, ex.points, seed, sandboxed=settings.sandboxed,
                                             limits=settings.limits, uid=uid)
        except Exception as exc:  # noqa: BLE001 - a grader bug must not stop the batch
            result = {"points": 0, "max_points": ex.points, "judged": True,
                      "reason": f"grader error in the agent judge ({type(exc).__name__}: {first_line(exc)})"}
        result["reason"] = printable(result.get("reason", ""))[:800]
        runs = report.setdefault("agent_runs", {"digests": [], "fingerprints": [], "recorded": []})
        for key, found in runs.items():
            found.extend(x for x in result.pop(key, []) if x not in found)
        report["exercises"][ex.grade_id] = result
