"""What ``leo grade`` writes: ``grades.csv``, ``grades.json`` next to it, and the feedback notebooks.

``grades.csv`` has one row per student -- ``student``, one column per exercise
(``NN_name:grade_id``), ``total``, ``max_total``, ``reasons`` (``;``-joined, one per exercise
that lost points), ``review`` (``;``-joined: notebooks whose answer cells are identical to
another student's, or that hand in the same trained agent, with whose -- the points stand, the
instructor decides --, and runs that are one of the course's recorded agents). Every cell is one line of printable text, and a cell a spreadsheet would
take for a formula starts with ``'``. ``grades.json`` (same stem) has every detail: per
exercise the reason and the error's traceback tail, per notebook the run time and what
happened, the settings, the skipped files. The feedback folder keeps each executed notebook.
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from leo_tutorial.course.agent_grade import similar_agents
from leo_tutorial.course.execute import Run, RunSettings
from leo_tutorial.course.reading import MAX_NOTEBOOK_BYTES
from leo_tutorial.course.score import Exercise
from leo_tutorial.course.submissions import printable

__all__ = ["build_summary", "identical_answers", "record_run", "save_feedback", "write_grades"]


def _num(x: float) -> int | float:
    return int(x) if float(x).is_integer() else round(float(x), 4)


def _csv_cell(value):
    """A CSV cell a spreadsheet shows as text, on one line: :func:`printable`, and one starting
    with = + - @ gets a leading '."""
    if isinstance(value, str):
        value = printable(value)
        if value[:1] in ("=", "+", "-", "@"):
            return "'" + value
    return value


# --------------------------------------------------------------------------- one notebook
def record_run(report: dict, run: Run, settings: RunSettings) -> None:
    """Put what happened in the run into the notebook's ``report``: seconds, and, when it did not
    end normally, its status (timeout, kernel died, grader error) and what was killed or left."""
    report["seconds"] = round(run.seconds, 2)
    if run.over_time:
        report["status"] = f"timeout (notebook ran over {settings.notebook_timeout:g} s)"
        if run.running is not None:
            report["running_cell"] = run.running  # the cell it was in (none: the kernel had not started)
    elif run.dead and run.oom_kills:
        report["status"] = (f"kernel died (out of memory: the sandbox's limit is "
                            f"{settings.limits.sandbox_memory_bytes / (1 << 30):g} GiB)")
    elif run.dead:
        report["status"] = f"kernel died ({run.failure})" if run.failure else "kernel died"
    elif run.failure:
        report["status"] = f"grader error ({run.failure})"
    if run.left_alive:
        report["killed_after_run"] = run.left_alive
    if run.oom_kills:
        report["out_of_memory_kills"] = run.oom_kills
    if run.cgroup_why:
        report["no_cgroup"] = run.cgroup_why
    if run.cgroup_left:
        report["left_behind"] = f"cgroups {run.cgroup_left}"


def save_feedback(feedback_dir: Path, student: str, stem: str, executed: Path) -> None:
    """Keep the executed notebook as ``feedback_dir/<student>/<stem>.ipynb`` (not when over 4 x 50 MB)."""
    target = feedback_dir / student / f"{stem}.ipynb"
    target.parent.mkdir(parents=True, exist_ok=True)
    size = executed.stat().st_size
    if size <= 4 * MAX_NOTEBOOK_BYTES:
        target.write_bytes(executed.read_bytes())


# --------------------------------------------------------------------------- the batch
def identical_answers(digests: dict[tuple[str, str], str | None]) -> list[dict]:
    """Groups of students whose answer cells in one notebook are identical (copied work, for review).

    ``digests``: (student, notebook stem) -> the answers' digest the reading of that submission
    found (:func:`leo_tutorial.course.reading.answers_digest`; None for untouched stubs, which
    are not compared). Who copied from whom cannot be told from the files, so nobody loses
    points for it here.
    """
    groups: dict[tuple[str, str], list[str]] = {}
    for (student, stem), digest in digests.items():
        if isinstance(digest, str):
            groups.setdefault((stem, digest), []).append(student)
    return [{"notebook": stem, "students": sorted(names)} for (stem, _), names in sorted(groups.items())
            if len(names) > 1]


def _review(summary: dict) -> dict[str, list[str]]:
    """Student -> the review notes of the groups they are in (identical answers, the same agent), and of
    the course's recorded agents they handed in."""
    review: dict[str, list[str]] = {}
    for key, what in (("identical_answers", "identical answers to"), ("same_agent", "the same trained agent as")):
        for group in summary[key]:
            for student in group["students"]:
                others = ", ".join(o for o in group["students"] if o != student)
                review.setdefault(student, []).append(f"{group['notebook']}: {what} {others}")
    for entry in summary["recorded_agent"]:
        review.setdefault(entry["student"], []).append(
            f"{entry['notebook']}: hands in the course's recorded agent {', '.join(entry['agents'])}")
    return review


def _notes(ignored: list[dict]) -> dict[str, list[str]]:
    """Student -> the files of theirs that were skipped, with why."""
    notes: dict[str, list[str]] = {}
    for item in ignored:
        if item.get("student") is not None:
            notes.setdefault(item["student"], []).append(printable(f"{Path(item['path']).name}: {item['why']}"))
    return notes


def _student(student: str, course: dict[str, list[Exercise]], reports: dict[tuple[str, str], dict],
             anything_found: bool, notes: list[str], review: list[str]) -> tuple[dict, dict]:
    """(the student's CSV row, their entry in the JSON report)."""
    max_total = sum(e.points for nb in course for e in course[nb])
    row: dict = {"student": student}
    reasons, total, notebooks = [], 0.0, {}
    for nb in course:
        if not course[nb]:
            continue
        rep = reports[(student, nb)]
        notebooks[nb] = rep
        for ex in course[nb]:
            res = rep["exercises"][ex.grade_id]
            row[ex.column] = _num(res["points"])
            total += res["points"]
            if res["points"] < ex.points:
                reasons.append(f"{ex.column}: {res['reason']}")
    if not anything_found:
        reasons.insert(0, "nothing graded: " + ("; ".join(notes) or "no course notebook found"))
    row.update(total=_num(total), max_total=_num(max_total), reasons="; ".join(reasons), review="; ".join(review))
    info = {"total": _num(total), "max_total": _num(max_total), "notebooks": notebooks, "notes": notes,
            "review": review}
    return row, info


def build_summary(course: dict[str, list[Exercise]], students: dict[str, dict[str, Path]],
                  reports: dict[tuple[str, str], dict], ignored: list[dict], *, solutions: str, submissions: str,
                  settings: dict, judged: set[str]) -> tuple[dict, list[dict]]:
    """(the JSON report, the CSV rows) of a graded batch.

    ``students`` and ``ignored``: what :func:`leo_tutorial.course.submissions.find_submissions`
    found; ``reports``: (student, notebook stem) -> that notebook's report (its copy
    fingerprints -- of the answer cells, of the trained agents -- are taken out of it into the
    review groups). ``solutions`` and
    ``submissions``: the folders as given; ``settings``: the report's ``settings``;
    ``judged``: the exercise columns that have a judge or an agent judge.
    """
    summary: dict = {
        "solutions": solutions,
        "submissions": submissions,
        "settings": settings,
        "exercises": {e.column: {"points": _num(e.points), "judged": e.column in judged}
                      for nb in course for e in course[nb]},
        "ignored": ignored,
        "identical_answers": identical_answers({key: rep.pop("answers_sha256", None)
                                                for key, rep in sorted(reports.items())}),
        "students": {},
    }
    runs = {key: rep.pop("agent_runs", None) or {} for key, rep in sorted(reports.items())}
    summary["same_agent"] = similar_agents({key: (r.get("digests", []), r.get("fingerprints", []))
                                            for key, r in runs.items()})
    summary["recorded_agent"] = [{"notebook": stem, "student": student, "agents": sorted(set(r["recorded"]))}
                                 for (student, stem), r in runs.items() if r.get("recorded")]
    review, notes = _review(summary), _notes(ignored)
    rows = []
    for student in sorted(students):
        row, info = _student(student, course, reports, bool(students[student]), notes.get(student, []),
                             review.get(student, []))
        rows.append(row)
        summary["students"][student] = info
    return summary, rows


def write_grades(out_csv: Path, summary: dict, rows: list[dict], columns: list[str]) -> None:
    """Write ``out_csv`` (``rows``, atomically) and the JSON report ``summary`` next to it (``.json``)."""
    tmp_csv = out_csv.with_name(out_csv.name + ".tmp")
    with tmp_csv.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=["student", *columns, "total", "max_total", "reasons", "review"])
        writer.writeheader()
        writer.writerows({k: _csv_cell(v) for k, v in row.items()} for row in rows)
    os.replace(tmp_csv, out_csv)
    out_csv.with_suffix(".json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
