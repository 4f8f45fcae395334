"""One submission layout, and nothing outside a student's own folder changes that student's row.

A module-scoped batch of the made-up course of ``test_grading.py`` grades, in the sandbox, a victim
beside folders whose names look like theirs on a terminal (``victim\\x1b[m``, ``jose\\u0301`` beside
``josé``) and a notebook file beside the folders that claims the victim's notebook; a student who
writes hundreds of MB into every file the kernel inherited; and reads of the course's shipped
results from a notebook. Two more batches: with a roster, and a notebook killed at its time limit
(nothing of it, its kernel's keys included, is left in $TMPDIR).
"""
from __future__ import annotations

import csv
import tempfile
import threading
import time
import unicodedata
from pathlib import Path

import pytest

from leo_tutorial.course import sandbox
from leo_tutorial.course.grade import grade
from leo_tutorial.course.submissions import read_roster

from test_grading import RIGHT, made_course, submit

REPO = Path(__file__).resolve().parents[1]
NFC_JOSE, NFD_JOSE = unicodedata.normalize("NFC", "josé"), unicodedata.normalize("NFD", "josé")
WRONG = {"add": "def add(a, b):\n    return 0", "square": "def square(x):\n    return 2 * x",
         "mean": "def mean(xs):\n    return 0", "one": "def one():\n    return 0"}
ONE = {"one": "def one():\n    return 1"}

needs_sandbox = pytest.mark.skipif(not sandbox.available()[0], reason="the grading sandbox cannot start here")
pytestmark = [pytest.mark.slow, needs_sandbox]

# every regular file the kernel holds open for writing, outside the sandbox's own in-memory file systems,
# gets 150 MB: before, that was the grader's runner.log (the kernel's inherited stdout and stderr)
FILL_INHERITED = """
import fcntl, os, stat
mine = {os.stat(p).st_dev for p in ("/submission", "/tmp", "/dev/shm")}
outside = []
for name in os.listdir("/proc/self/fd"):
    try:
        fd = int(name)
        info = os.fstat(fd)
        writable = fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE in (os.O_WRONLY, os.O_RDWR)
    except (OSError, ValueError):
        continue
    if stat.S_ISREG(info.st_mode) and writable and info.st_dev not in mine:
        outside.append(fd)
for fd in outside:
    for _ in range(150):
        try:
            os.write(fd, b"x" * (1 << 20))
        except OSError:
            break
print("OUTSIDE-WRITABLE", len(outside))
"""
READ_RESULTS = """
import pathlib, leo_tutorial
root = pathlib.Path(leo_tutorial.__file__).resolve().parents[1] / "results"
print("RESULTS", ",".join(sorted(p.name for p in root.iterdir())), (root / "abstractors" / "HB2_cpu_invariant.pt").is_file())
try:
    open(root / "runs" / "pwned.txt", "w")
    print("RESULTS-WRITE succeeded")
except OSError as exc:
    print("RESULTS-WRITE", type(exc).__name__)
"""


def _largest_while(scratch: Path, stop: threading.Event, seen: list[int]) -> None:
    """Until ``stop``: the most bytes found at once in the files under ``scratch`` (the grader's disk)."""
    while not stop.is_set():
        total = 0
        for path in list(scratch.rglob("*")):
            try:
                if path.is_file() and not path.is_symlink():
                    total += path.stat().st_size
            except OSError:
                continue
        seen[0] = max(seen[0], total)
        time.sleep(0.1)


def _rows(out: Path) -> dict[str, dict]:
    with out.open(newline="", encoding="utf-8") as fh:
        return {row["student"]: row for row in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def layout(tmp_path_factory):
    root = tmp_path_factory.mktemp("layout")
    sol, nb1, nb2 = made_course(root)
    subs = root / "submissions"
    for k, (who, answers) in enumerate((("victim", RIGHT), ("victim\x1b[m", WRONG), (NFC_JOSE, RIGHT),
                                        (NFD_JOSE, WRONG))):
        mine = {gid: f"{source}  # student {k}" for gid, source in {**ONE, **answers}.items()}  # no two alike
        submit(nb1, subs / who / "01_basics.ipynb", mine)
        submit(nb2, subs / who / "02_more.ipynb", {"one": mine["one"]})
    submit(nb1, subs / "victim__01_basics.ipynb", {})  # dropped beside the folders later: blank, newer
    submit(nb2, subs / "filler" / "02_more.ipynb", ONE, extra_after={"one": FILL_INHERITED + READ_RESULTS})
    scratch = root / "tmp"
    scratch.mkdir()
    saved, tempfile.tempdir = tempfile.tempdir, str(scratch)  # the grader's scratch folders go here
    stop, seen = threading.Event(), [0]
    watcher = threading.Thread(target=_largest_while, args=(scratch, stop, seen), daemon=True)
    watcher.start()
    try:
        out = root / "out" / "grades.csv"
        summary = grade(subs, out, solutions_dir=sol, timeout_per_notebook=150, cell_timeout=100, jobs=2,
                        feedback_dir=root / "feedback", progress=False)
    finally:
        stop.set()
        watcher.join()
        tempfile.tempdir = saved
    return {"summary": summary, "rows": _rows(out), "largest": seen[0], "feedback": root / "feedback",
            "scratch": scratch}


def test_look_alike_folders_and_a_file_beside_them_leave_the_victim_row_as_it_is(layout):
    rows = layout["rows"]
    assert set(rows) == {"victim", "victim\\x1b[m", NFC_JOSE, "jose\\u0301", "filler"}
    for victim in ("victim", NFC_JOSE):  # full marks, nothing noted, nothing for review
        assert (rows[victim]["total"], rows[victim]["reasons"], rows[victim]["review"]) == ("6", "", ""), rows[victim]
        assert layout["summary"]["students"][victim]["notes"] == []
    for other in ("victim\\x1b[m", "jose\\u0301"):  # graded as students of their own, on their own work
        assert (rows[other]["01_basics:check_add"], rows[other]["02_more:check_one"], rows[other]["total"]) \
            == ("0", "0", "0"), rows[other]
    loose = [i for i in layout["summary"]["ignored"] if i["path"].endswith("victim__01_basics.ipynb")]
    assert len(loose) == 1 and loose[0]["student"] is None
    assert sorted(map(sorted, layout["summary"]["look_alike_ids"])) == [["jose\\u0301", NFC_JOSE],
                                                                       ["victim", "victim\\x1b[m"]]


def test_nothing_is_written_on_the_graders_disk_through_an_inherited_file(layout):
    text = (layout["feedback"] / "filler" / "02_more.ipynb").read_text(encoding="utf-8")
    assert "OUTSIDE-WRITABLE 0" in text  # the kernel holds no writable file of the grader's
    assert layout["largest"] < 20 << 20, layout["largest"]  # (150 MB per such file, had there been one)
    assert layout["rows"]["filler"]["02_more:check_one"] == "1"


@pytest.mark.skipif(not (REPO / "results" / "abstractors").is_dir(), reason="no shipped results/ beside the package")
def test_the_courses_shipped_results_are_readable_in_the_sandbox_and_only_readable(layout):
    text = (layout["feedback"] / "filler" / "02_more.ipynb").read_text(encoding="utf-8")
    shipped = ",".join(n for n in sorted(sandbox.COURSE_RESULTS) if (REPO / "results" / n).is_dir())
    assert f"RESULTS {shipped} True" in text  # what the given cells of 04, 07 and 09 read; nothing else of results/
    assert "RESULTS-WRITE OSError" in text and not (REPO / "results" / "runs" / "pwned.txt").exists()


def test_with_a_roster_only_its_ids_are_graded(tmp_path):
    sol, _, nb2 = made_course(tmp_path)
    subs = tmp_path / "subs"
    submit(nb2, subs / "victim" / "02_more.ipynb", ONE)
    submit(nb2, subs / "intruder" / "02_more.ipynb", ONE)
    submit(nb2, subs / NFD_JOSE / "02_more.ipynb", ONE)  # not the roster's josé (NFC)
    submit(nb2, subs / "victim__02_more.ipynb", {})
    roster = tmp_path / "ids.csv"
    roster.write_text(f"id,first_name\nvictim,Vic\nabsent,Abe\n{NFC_JOSE},José\n\n# a comment\nvictim,again\n",
                      encoding="utf-8")
    assert read_roster(roster) == ["victim", "absent", NFC_JOSE]
    summary = grade(subs, tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=150, jobs=2, progress=False,
                    roster=roster)
    rows = _rows(tmp_path / "g.csv")
    assert set(rows) == {"victim", "absent", NFC_JOSE}
    assert (rows["victim"]["02_more:check_one"], rows["victim"]["total"]) == ("1", "1")
    for absent in ("absent", NFC_JOSE):
        assert rows[absent]["total"] == "0" and rows[absent]["reasons"].startswith(
            f"nothing graded: {absent}: no submission (no folder {absent}/ in the submissions folder)"), rows[absent]
    left = {Path(i["path"]).name: i for i in summary["ignored"] if i["student"] is None}
    assert sorted(left) == sorted(["intruder", NFD_JOSE, "victim__02_more.ipynb"])
    assert "not on the roster" in left["intruder"]["why"]
    assert f"the roster has {NFC_JOSE}, which looks the same but is another name" in left[NFD_JOSE]["why"]
    assert summary["roster"] == str(roster)


def test_a_notebook_killed_at_its_time_limit_leaves_nothing_in_tmpdir(tmp_path, monkeypatch):
    sol, _, nb2 = made_course(tmp_path)
    stubborn = "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass"
    submit(nb2, tmp_path / "subs" / "looper" / "02_more.ipynb", {"one": stubborn})
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))  # the runner's, where jupyter_client wrote the connection file
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))  # the grader's own
    summary = grade(tmp_path / "subs", tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=90,
                    cell_timeout=85, jobs=1, progress=False)
    looper = summary["students"]["looper"]["notebooks"]["02_more"]
    assert looper["status"].startswith("timeout") and looper.get("running_cell") is not None, looper  # it ran
    assert sorted(p.name for p in tmp.iterdir()) == []


def test_leo_grade_warns_of_look_alike_folders(capsys):
    import argparse

    from leo_tutorial.cli.course import _print_summary

    summary = {"students": {}, "settings": {}, "exercises": {}, "identical_answers": [], "ignored": [],
               "look_alike_ids": [["victim", "victim\\x1b[m"]]}
    assert _print_summary(summary, argparse.Namespace(out="g.csv")) == 0
    assert ("warning: folders whose names look alike: victim, victim\\x1b[m (each graded on its own work as a "
            "student of its own)") in capsys.readouterr().err
