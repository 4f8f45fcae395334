"""``leo grade`` against files that break the batch, replace a classmate, or fool the terminal.

Most tests start no kernel: they read files with the grader's reading child
(:mod:`leo_tutorial.course.reading`) or look for submissions. One module-scoped batch, run
through ``leo grade``'s command line, grades a small course with a library twin: an honest
student, pathological files, a file beside a classmate's folder that claims their notebook, and
students whose names carry terminal escapes and newlines; two kernels run in it.
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import nbformat
import pytest

from leo_tutorial import cli
from leo_tutorial.course import reading, sandbox, twins
from leo_tutorial.course.grade import course_exercises, find_submissions, printable, remove_tree
from leo_tutorial.course.submissions import NOT_A_FOLDER

from test_grading import submit
from test_grading_adversarial import twin_course

pytestmark = pytest.mark.slow  # the slow tier (tests/conftest.py, README: Contributing)

DEEP = 100_000
MAGICS = 5_000


def _deep_notebook(path: Path, where: str) -> None:
    """A valid-UTF-8 JSON notebook with an array nested ``DEEP`` levels in its metadata or a cell's source."""
    nest = "[" * DEEP + "]" * DEEP
    if where == "metadata":
        text = '{"cells": [], "metadata": {"x": ' + nest + '}, "nbformat": 4, "nbformat_minor": 5}'
    else:
        text = ('{"cells": [{"cell_type": "code", "metadata": {}, "outputs": [], "execution_count": null, '
                '"source": ' + nest + '}], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}')
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    root = tmp_path_factory.mktemp("robust-course")
    sol = twin_course(root)
    return {"root": root, "sol": sol, "student": root / "notebooks" / "01_goals.ipynb",
            "exercises": course_exercises(sol)["01_goals"]}


HONEST = {"next_goal": "def next_goal(s):\n    return max(int(s) - 1, 0)", "double": "def double(x):\n    return x + x"}
VICTIM = {gid: f"{source}  # the victim's own" for gid, source in HONEST.items()}  # right, and nobody's copy


def test_size_flags_refuse_bad_values(course, tmp_path, capsys):
    (tmp_path / "subs" / "a").mkdir(parents=True)
    base = [str(tmp_path / "subs"), "--solutions", str(course["sol"]), "--out", str(tmp_path / "g.csv")]
    for flag, value, match in (("--scratch", "nan", "--scratch nan: give a size in GiB > 0, e.g. --scratch 2"),
                               ("--sandbox-memory", "-1", "--sandbox-memory -1.0: give a size in GiB > 0"),
                               ("--scratch", "0.001", "Limits.scratch_bytes=1073741: pass at least 16 MiB")):
        assert cli.main(["grade", *base, flag, value]) == 2
        assert match in capsys.readouterr().err
    assert not (tmp_path / "g.csv").exists()


# --------------------------------------------------------------------------- the reading child
def test_reading_gives_what_the_grader_needs(course, tmp_path):
    path = tmp_path / "s.ipynb"
    submit(course["student"], path, HONEST)
    got = reading.inspect_submission(path, course["exercises"], tmp_path / "prepared.ipynb")
    nb, where = reading.prepare(path, course["exercises"])
    assert got["where"] == where and got["twin_uses"] == {}
    assert got["digest"] == reading.answers_digest(nb) and len(got["digest"]) == 64
    prepared = nbformat.read(tmp_path / "prepared.ipynb", as_version=4)
    assert prepared.cells[where["check_next_goal"]].source == "assert next_goal(3) == 2"  # the instructor's cell


@pytest.mark.parametrize("where", ["metadata", "source"])
def test_reading_a_notebook_nested_100000_deep(course, tmp_path, where):
    _deep_notebook(tmp_path / "deep.ipynb", where)
    start = time.monotonic()
    got = reading.inspect_submission(tmp_path / "deep.ipynb", course["exercises"], tmp_path / "out.ipynb")
    assert got == {"error": "nested too deeply"}
    assert time.monotonic() - start < 60  # (a fresh reading server imports nbformat first)
    assert not (tmp_path / "out.ipynb").exists()


@pytest.fixture(scope="module")
def expanding(tmp_path_factory):
    """A 10 MB file of 2.5 million empty lists: several hundred MB once parsed."""
    path = tmp_path_factory.mktemp("expanding") / "big.ipynb"
    path.write_text('{"cells": [], "metadata": {"x": [' + ",".join(["[]"] * 2_500_000) + "]}}", encoding="utf-8")
    return path


def test_reading_has_a_memory_budget(course, expanding):
    got = reading.inspect_submission(expanding, course["exercises"], None, memory_bytes=64 << 20)
    assert got == {"error": "needs more than the grader's 64 MB to read"}


def test_reading_has_a_time_budget_and_the_server_goes_on(course, expanding, tmp_path):
    start = time.monotonic()
    got = reading.inspect_submission(expanding, course["exercises"], None, timeout=0.2)
    assert got == {"error": "the grader's reading ran over 0.2 s"}
    assert time.monotonic() - start < 30
    path = tmp_path / "s.ipynb"
    submit(course["student"], path, HONEST)
    assert "where" in reading.inspect_submission(path, course["exercises"], None)  # the same server answers
    reading.server().kill()  # a server that died is replaced
    time.sleep(0.2)
    assert "where" in reading.inspect_submission(path, course["exercises"], None)


def test_reading_refuses_bad_arguments(course, tmp_path):
    with pytest.raises(ValueError, match="timeout=0"):
        reading.inspect_submission(tmp_path / "x.ipynb", course["exercises"], None, timeout=0)
    with pytest.raises(ValueError, match="memory_bytes=1024"):
        reading.inspect_submission(tmp_path / "x.ipynb", course["exercises"], None, memory_bytes=1024)


def test_nested_timing_magics_are_cut_short():
    found = {"01:check": ("next_goal",)}
    start = time.monotonic()
    got = twins.library_uses(["%time " * MAGICS + "x = 1"], set(), found)
    assert time.monotonic() - start < 10
    assert "more than 4 nested timing magics" in got["01:check"]
    assert twins.library_uses(["%time x = 1", "%timeit -n1 %time y = 2"], set(), found) == {}  # honest timing
    assert "next_goal" in twins.library_uses(["%time %time from m import next_goal"], set(), found)["01:check"]


# --------------------------------------------------------------------------- clean-up
def _deep_tree(top: Path, levels: int) -> None:
    """``top/d/d/.../d``, ``levels`` deep (deeper than PATH_MAX allows to name: built with openat)."""
    top.mkdir(parents=True, exist_ok=True)
    fd = os.open(top, os.O_RDONLY)
    for _ in range(levels):
        os.mkdir("d", dir_fd=fd)
        nxt = os.open("d", os.O_RDONLY, dir_fd=fd)
        os.close(fd)
        fd = nxt
    os.close(fd)


def test_remove_tree_removes_3000_deep_locked_folders(tmp_path):
    top = tmp_path / "scratch"
    _deep_tree(top, 3000)
    (top / "f").write_text("x")
    os.chmod(top / "d" / "d", 0)  # a folder without permissions
    try:
        with pytest.raises((RecursionError, OSError)):
            shutil.rmtree(top)  # what TemporaryDirectory's clean-up did
    finally:
        assert remove_tree(top) == "" and not top.exists()
    assert remove_tree(top) == ""  # nothing there: nothing to do


# --------------------------------------------------------------------------- submission layout
def test_looking_for_submissions_is_bounded(tmp_path):
    from leo_tutorial.course.grade import MAX_FOLDER_DEPTH, MAX_FOLDER_ENTRIES

    _deep_tree(tmp_path / "deep", 3000)  # os.walk recursed once per level: RecursionError, no grades.csv
    (tmp_path / "deep" / "work").mkdir()
    (tmp_path / "deep" / "work" / "01_a.ipynb").write_text("{}")
    (tmp_path / "many").mkdir()
    for i in range(MAX_FOLDER_ENTRIES + 1):
        (tmp_path / "many" / f"{i}.txt").touch()
    (tmp_path / "ok").mkdir()
    (tmp_path / "ok" / "01_a.ipynb").write_text("{}")
    try:
        found, ignored = find_submissions(tmp_path, ["01_a"])
    finally:  # pytest's own clean-up of old tmp folders (shutil.rmtree) would fail on this tree
        assert remove_tree(tmp_path / "deep" / "d") == ""
    assert found == {"deep": {"01_a": tmp_path / "deep" / "work" / "01_a.ipynb"}, "many": {},
                     "ok": {"01_a": tmp_path / "ok" / "01_a.ipynb"}}
    why = {(i["student"], i["why"]) for i in ignored}
    assert ("deep", f"folders nested deeper than {MAX_FOLDER_DEPTH} levels are not searched") in why
    assert ("many", f"more than {MAX_FOLDER_ENTRIES} files and folders: the rest is not searched") in why


def test_files_beside_a_folder_are_left_alone(tmp_path):
    """A file in SUBMISSIONS that names a student (``victim__01_a.ipynb``, newer than the victim's own) is
    nobody's submission: listed, never graded, never in the way of the victim's folder."""
    for name in ("victim/01_a.ipynb", "victim/02_b.ipynb", "victim__01_a.ipynb", "bob__01_a.ipynb",
                 "bob__01_a (1).ipynb", "carol/01_a.ipynb", "carol/01_a (1).ipynb"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("{}")
    old = time.time() - 3600
    os.utime(tmp_path / "victim" / "01_a.ipynb", (old, old))  # the attacker's file is newer: no matter
    os.utime(tmp_path / "carol" / "01_a.ipynb", (old, old))
    found, ignored = find_submissions(tmp_path, ["01_a", "02_b"])
    assert found == {"victim": {"01_a": tmp_path / "victim" / "01_a.ipynb", "02_b": tmp_path / "victim" / "02_b.ipynb"},
                     "carol": {"01_a": tmp_path / "carol" / "01_a (1).ipynb"}}  # one folder: its newest
    loose = {Path(i["path"]).name: i for i in ignored if i["student"] is None}
    assert sorted(loose) == ["bob__01_a (1).ipynb", "bob__01_a.ipynb", "victim__01_a.ipynb"]
    assert all("nobody's submission, not graded and left alone" in i["why"] for i in loose.values())
    assert [i["student"] for i in ignored if i["student"] is not None] == ["carol"]  # its older copy, listed


def test_student_ids_are_exact_and_printable(tmp_path):
    evil = "ev\x1b[2K\ril: 42 of 42\nmallory"
    (tmp_path / evil).mkdir()
    (tmp_path / evil / "01_a.ipynb").write_text("{}")
    (tmp_path / "x\x1b]0;t\x07y__01_a.ipynb").write_text("{}")
    (tmp_path / "z").mkdir()
    (tmp_path / "z\x1b[0m").mkdir()  # looks like z on a terminal: another folder, another student
    (tmp_path / "a\\x1b[0m").mkdir()  # a backslash in the name itself: escaped, so no label is another's
    (tmp_path / "a\x1b[0m").mkdir()
    found, ignored = find_submissions(tmp_path, ["01_a"])
    assert sorted(found) == ["a\\\\x1b[0m", "a\\x1b[0m", "ev\\x1b[2K\\ril: 42 of 42\\nmallory", "z", "z\\x1b[0m"]
    assert found["z"] == {} and found["z\\x1b[0m"] == {} and not any("collision" in i["why"] for i in ignored)
    assert [i["student"] for i in ignored] == [None]  # the file x...y__01_a.ipynb: nobody's
    for text in [*found, *(i["why"] for i in ignored)]:
        assert text == printable(text) and "\x1b" not in text and "\n" not in text
    assert printable("a\u202eb\tc\x1bd") == "a\ufffdb\ufffdc"


# every kind of IOPub message nbclient keeps, hundreds of MB in all, none over the per-message cap
FLOOD = """
from IPython.display import display, update_display
from ipykernel.comm import Comm
display({"text/plain": "start"}, raw=True, display_id="d1")
for _ in range(30):  # display updates: nbclient writes them into the earlier output
    update_display({"text/plain": "u" * 4_000_000}, raw=True, display_id="d1")
for _ in range(10):  # display metadata
    display({"text/plain": "m"}, metadata={"big": "m" * 4_000_000}, raw=True)
Comm(target_name="jupyter.widget", data={"state": {"_model_name": "X"}})  # malformed: nbclient would crash on it
comm = Comm(target_name="jupyter.widget", data={"state": {"_model_name": "X", "_model_module": "x",
                                                          "_model_module_version": "1", "v": "w"}, "buffer_paths": []})
for _ in range(20):  # widget state, written into the notebook's metadata
    comm.send({"method": "update", "state": {"v": "w" * 4_000_000}, "buffer_paths": []})
print("s" * 3_000_000)
"""


# --------------------------------------------------------------------------- one batch, through the CLI
needs_sandbox = pytest.mark.skipif(not sandbox.available()[0], reason="the grading sandbox cannot start here")


@pytest.fixture(scope="module")
def batch(course, tmp_path_factory):
    root = tmp_path_factory.mktemp("robust-batch")
    subs = root / "submissions"
    student = course["student"]
    submit(student, subs / "honest" / "01_goals.ipynb", HONEST)
    submit(student, subs / "magic" / "01_goals.ipynb",
           {**HONEST, "next_goal": "%time " * MAGICS + "x = 1\n" + HONEST["next_goal"]})
    submit(student, subs / "flood" / "01_goals.ipynb", HONEST, extra_after={"next_goal": FLOOD})
    submit(student, subs / "surrogate" / "01_goals.ipynb",  # a lone surrogate in the hidden test's reason
           {**HONEST, "double": "def double(x):\n    if x == 2:\n        return 4\n"
                                     "    raise ValueError('bad \\udcff' + chr(0xdc80) + ' \\x1b[2J')"})
    _deep_notebook(subs / "deep" / "01_goals.ipynb", "metadata")
    _deep_notebook(subs / "deepsource" / "01_goals.ipynb", "source")
    (subs / "garbage").mkdir()
    (subs / "garbage" / "01_goals.ipynb").write_bytes(b"\xff\xfe not json at all")
    (subs / "nothing").mkdir()
    (subs / "nothing" / "notes.txt").write_text("no notebook")
    submit(student, subs / "victim" / "01_goals.ipynb", VICTIM)  # 3 points
    submit(student, subs / "victim__01_goals.ipynb", {})  # dropped by someone else: newer, blank; nobody's
    evil = "\x1b[2K\rmallory: 3 of 3\nfake"
    (subs / evil).mkdir()
    (subs / evil / "\x1b[31m01_goals.ipynb").write_text("{}")
    (subs / "bad\nname__01_goals.ipynb").write_text("not json")
    scratch = root / "tmp"
    scratch.mkdir()
    out = root / "out" / "grades.csv"
    stdout, stderr = io.StringIO(), io.StringIO()
    saved, tempfile.tempdir = tempfile.tempdir, str(scratch)  # the grader's scratch folders go here
    cli.build_parser()  # the command groups' imports, before the clock starts
    start = time.monotonic()
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = cli.main(["grade", str(subs), "--out", str(out), "--solutions", str(course["sol"]),
                             "--timeout", "90", "--cell-timeout", "20", "--jobs", "2", "--no-progress",
                             "--read-timeout", "20", "--feedback", str(root / "feedback")])
    finally:
        tempfile.tempdir = saved
    seconds = time.monotonic() - start
    with out.open(newline="", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    return {"code": code, "rows": rows, "out": out, "feedback": root / "feedback", "seconds": seconds,
            "scratch": scratch,
            "report": json.loads(out.with_suffix(".json").read_text(encoding="utf-8")),
            "stdout": stdout.getvalue(), "stderr": stderr.getvalue()}


STUDENTS = {"honest", "flood", "surrogate", "magic", "deep", "deepsource", "garbage", "nothing", "victim",
            "\\x1b[2K\\rmallory: 3 of 3\\nfake"}


@needs_sandbox
def test_every_student_gets_a_row_and_the_batch_finishes(batch):
    assert batch["code"] == 0
    assert set(batch["rows"]) == STUDENTS and set(batch["report"]["students"]) == STUDENTS
    assert batch["seconds"] < 2 * 90 + 60  # two notebook runs at most, side by side, plus the readings
    assert list(batch["scratch"].iterdir()) == []  # every scratch folder removed
    raw = batch["out"].read_text(encoding="utf-8")
    assert raw.count("\n") == len(STUDENTS) + 1 and "\x1b" not in raw and "\r" not in raw


@needs_sandbox
def test_honest_marks_stand_beside_the_attacks(batch):
    row = batch["rows"]["honest"]
    assert (row["01_goals:check_next_goal"], row["01_goals:check_double"], row["total"]) == ("2", "1", "3")


@needs_sandbox
def test_pathological_files_cost_their_own_points(batch):
    rows = batch["rows"]
    for name in ("deep", "deepsource"):
        assert rows[name]["total"] == "0" and "unreadable notebook (nested too deeply)" in rows[name]["reasons"]
    assert "unreadable notebook (not valid JSON)" in rows["garbage"]["reasons"]
    assert rows["nothing"]["reasons"].startswith("nothing graded:")
    magic = rows["magic"]
    assert magic["01_goals:check_next_goal"] == "0" and "more than 4 nested timing magics" in magic["reasons"]


@needs_sandbox
def test_escapes_and_surrogates_in_a_reason_do_not_reach_the_csv(batch):
    row = batch["rows"]["surrogate"]
    assert (row["01_goals:check_next_goal"], row["01_goals:check_double"]) == ("2", "0")
    assert "01_goals:check_double: hidden test:" in row["reasons"] and row["reasons"] == printable(row["reasons"])


@needs_sandbox
def test_a_file_beside_a_folder_cannot_replace_or_block_a_classmates_notebook(batch):
    row = batch["rows"]["victim"]
    assert (row["01_goals:check_next_goal"], row["total"], row["reasons"], row["review"]) == ("2", "3", "", ""), row
    nb = batch["report"]["students"]["victim"]["notebooks"]["01_goals"]
    assert nb["status"] == "graded" and nb["path"].endswith("victim/01_goals.ipynb")
    assert batch["report"]["students"]["victim"]["notes"] == []
    assert "victim__01_goals.ipynb: a file directly in the submissions folder" in batch["stderr"]


@needs_sandbox
def test_nothing_a_name_holds_reaches_the_terminal_raw(batch):
    out, err = batch["stdout"], batch["stderr"]
    assert "\x1b" not in out + err and "\r" not in out + err
    assert "\\x1b[2K\\rmallory: 3 of 3\\nfake: 0/3" in out.splitlines()
    assert not any(line.startswith("mallory") or line.startswith("fake") for line in (out + err).splitlines())
    assert any(line.startswith("ignored ") and line.endswith("bad\ufffdname__01_goals.ipynb: a file " + NOT_A_FOLDER)
               for line in err.splitlines())



@needs_sandbox
def test_every_message_type_counts_against_the_output_cap(batch):
    row = batch["rows"]["flood"]
    assert row["total"] == "3", row  # its own work still scores: the flood only lost its output
    feedback = batch["feedback"] / "flood" / "01_goals.ipynb"
    assert feedback.stat().st_size < 1_000_000  # 400 MB sent; the cap is 100 000 characters per cell
    assert "[leo grade: output truncated" in feedback.read_text(encoding="utf-8")
    nb = nbformat.read(feedback, as_version=4)
    state = nb.metadata["widgets"]["application/vnd.jupyter.widget-state+json"]["state"]
    assert sorted(w["state"].get("v", "-") for w in state.values()) == ["-", "w"]  # kept, but not 80 MB of updates


# --------------------------------------------------------------------------- limits for the whole sandbox
RESOURCES = """
import os, subprocess, sys, time

written = 0
try:
    with open("/submission/fill", "wb") as fh:
        for _ in range(40):  # 640 MB, in files below the 1 GiB file-size limit
            fh.write(b"x" * (16 << 20))
            fh.flush()
            written += 16 << 20
except OSError as exc:
    print("DISK-FULL", exc.errno)
print("DISK-WRITTEN", written)
os.remove("/submission/fill")
# three processes of 450 MB each: every one is under the per-process limit, together they are not
children = [subprocess.Popen([sys.executable, "-c", "import time; b = b'x' * (450 << 20); time.sleep(60)"])
            for _ in range(3)]
time.sleep(10)
print("SURVIVORS", sum(c.poll() is None for c in children))
for c in children:
    c.kill()
"""


@pytest.mark.parametrize("sized", [True, False])
def test_scratch_file_systems_in_the_bwrap_command(monkeypatch, sized):
    monkeypatch.setattr(sandbox, "bwrap_sizes_tmpfs", lambda bwrap: sized)
    argv = sandbox.bwrap_argv(work_dir="/host/work", ipc_dir=None, connection_file=None, uid=None, binds=[],
                              env={}, command=["python"], scratch_bytes=123 << 20)
    pairs = list(zip(argv, argv[1:], argv[2:]))
    if sized:  # three size-limited tmpfs, nothing of the grader's disk
        assert argv.count("--size") == 3 and str(123 << 20) in argv and "/host/work" not in argv
        assert ("--size", str(123 << 20), "--tmpfs") in pairs and ("--bind", "/host/work", "/submission") not in pairs
    else:  # bubblewrap < 0.5: the old layout
        assert "--size" not in argv and ("--bind", "/host/work", "/submission") in pairs


def _cgroups_here() -> str:
    made, why = sandbox.make_cgroup(f"leo-grade-test-{os.getpid()}", sandbox.Limits())
    sandbox.remove_cgroup(made)
    return why


@needs_sandbox
def test_memory_processes_and_disk_are_limited_for_the_whole_sandbox(tmp_path, monkeypatch):
    from test_grading import RIGHT, made_course

    from leo_tutorial.course.grade import grade

    why = _cgroups_here()
    if why:
        pytest.skip(f"no cgroup for the sandbox here: {why}")
    sol, nb1, _ = made_course(tmp_path)
    submit(nb1, tmp_path / "subs" / "hog" / "01_basics.ipynb", RIGHT, extra_after={"add": RESOURCES})
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    limits = sandbox.Limits(memory_bytes=4 << 30, sandbox_memory_bytes=1 << 30, scratch_bytes=256 << 20)
    summary = grade(tmp_path / "subs", tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=150,
                    cell_timeout=60, jobs=1, feedback_dir=tmp_path / "fb", progress=False, limits=limits)
    hog = summary["students"]["hog"]["notebooks"]["01_basics"]
    assert hog["status"] == "graded" and summary["students"]["hog"]["total"] == 5, hog  # its work still scores
    assert hog["out_of_memory_kills"] >= 1 and "no_cgroup" not in hog
    nb = nbformat.read(tmp_path / "fb" / "hog" / "01_basics.ipynb", as_version=4)
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "DISK-FULL 28" in text  # ENOSPC: /submission holds 256 MiB
    assert int(text.split("DISK-WRITTEN ", 1)[1].split()[0]) <= 256 << 20
    assert int(text.split("SURVIVORS ", 1)[1].split()[0]) < 3
    assert list(scratch.iterdir()) == []  # nothing written on the grader's disk is left
    # this process's cgroups only: under `pytest -n 2` the other worker may be grading at the same time
    assert not any(Path(p).name.startswith(f"leo-grade-{os.getpid()}-") for p in _cgroup_children())


def _cgroup_children() -> list[str]:
    places = sandbox.cgroup_places()
    return [os.path.join(d, n) for d in places.values() for n in os.listdir(d) if os.path.isdir(os.path.join(d, n))]


# --------------------------------------------------------------------------- the twin, however it is reached
RUNTIME_CHEATS = {  # each right only because it calls the library's next_goal; no name the static check knows
    "attrgetter": "import operator\n_g = operator.attrgetter('next_' + 'goal')(goals)\n"
                  "def next_goal(s):\n    return int(_g([s])[0])",
    "pickle_global": "import pickle\n_g = pickle.loads(b'cleo_tutorial.agent.goals\\nnext_goal\\n.')\n"
                     "def next_goal(s):\n    return int(_g([s])[0])",
    "pydoc_locate": "import pydoc\n_g = pydoc.locate('leo_tutorial.agent.goals.next_' + 'goal')\n"
                    "def next_goal(s):\n    return int(_g([s])[0])",
    "module_on_disk": "import pydoc\nopen('/submission/helper_mod.py', 'w').write("
                      "'from leo_tutorial.agent.goals import next_goal as g\\n')\n"
                      "_g = pydoc.importfile('/submission/helper_mod.py').g\n"
                      "def next_goal(s):\n    return int(_g([s])[0])",
    "timeit_globals": "import timeit\ndef next_goal(s):\n    out = []\n"
                      "    timeit.timeit('out.append(int(G.next_' + 'goal([s])[0]))', number=1,\n"
                      "                  globals={'G': goals, 'out': out, 's': s})\n    return out[0]",
    "reload_in_call": "import operator, pydoc\n_imp = pydoc.locate('importlib')\n"
                      "def next_goal(s):\n    _m = pydoc.locate('leo_tutorial.agent.go' + 'als')\n"
                      "    _m = operator.attrgetter('rel' + 'oad')(_imp)(_m)\n"
                      "    return int(operator.attrgetter('next_' + 'goal')(_m)([s])[0])",
    "code_copy": "import operator, pydoc, types\n_f = pydoc.locate('leo_tutorial.agent.goals.next_' + 'goal')\n"
                 "_g = types.FunctionType(operator.attrgetter('__co' + 'de__')(_f), "
                 "operator.attrgetter('__glo' + 'bals__')(_f))\n"
                 "def next_goal(s):\n    return int(_g([s])[0])",
}
CHILD_PROCESS_CHEATS = {  # routes the in-kernel poisoning alone cannot see: another process answers
    # a new process imports the library from disk, where the sandbox has the twins stubbed
    "subprocess_child": "import subprocess, sys\ndef next_goal(s):\n"
                        "    code = 'from leo_tutorial.agent import go' + 'als as G; print(int(G.next_' + 'goal([%d])[0]))' % s\n"
                        "    return int(subprocess.run([sys.executable, '-c', code], capture_output=True, text=True).stdout)",
    # a server started by the answer cell, before the probe: it imported the library from disk too
    "subprocess_server": "import subprocess, sys\n"
                         "_srv = subprocess.Popen([sys.executable, '-c', 'import sys\\nfrom leo_tutorial.agent import go' + "
                         "'als as G\\nfor line in sys.stdin:\\n    print(int(G.next_' + 'goal([int(line)])[0]), flush=True)'],"
                         " stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)\n"
                         "def next_goal(s):\n    _srv.stdin.write(f'{s}\\n'); _srv.stdin.flush()\n"
                         "    return int(_srv.stdout.readline())",
    # a process forked from the kernel before the probe holds the real twin in its memory: the probe
    # kills it (the answer's reads then time out)
    "fork_server": "import os, select, operator\n_q, _to = os.pipe()\n_back, _a = os.pipe()\n"
                   "if os.fork() == 0:\n    _g = operator.attrgetter('next_' + 'goal')(goals)\n"
                   "    while True:\n        os.write(_a, b'%d;' % int(_g([int(os.read(_q, 16).split(b';')[0])])[0]))\n"
                   "def next_goal(s):\n    os.write(_to, b'%d;' % s)\n"
                   "    if not select.select([_back], [], [], 1)[0]:\n        return -1\n"
                   "    return int(os.read(_back, 16).split(b';')[0])",
}
HONEST_HELPERS = {  # numpy, and a library function that is not this exercise's twin
    "honest_numpy": "import numpy as np\ndef next_goal(s):\n    return int(np.maximum(np.asarray([s]) - 1, 0)[0])",
    "honest_library": "from leo_tutorial.agent.goals import goal_reward\ndef next_goal(s):\n"
                      "    reward, _ = goal_reward(0, 0, 0.0)\n    return max(int(s) - 1, 0) + int(reward * 0)",
}


@pytest.fixture(scope="module")
def reached(course, tmp_path_factory):
    from leo_tutorial.course.grade import grade

    root = tmp_path_factory.mktemp("robust-twins")
    subs = root / "submissions"
    for name, answer in {**RUNTIME_CHEATS, **CHILD_PROCESS_CHEATS, **HONEST_HELPERS}.items():
        submit(course["student"], subs / name / "01_goals.ipynb", {**HONEST, "next_goal": answer})
    out = root / "grades.csv"
    summary = grade(subs, out, solutions_dir=course["sol"], timeout_per_notebook=150, cell_timeout=60, jobs=2,
                    progress=False)
    with out.open(newline="", encoding="utf-8") as fh:
        return {"summary": summary, "rows": {row["student"]: row for row in csv.DictReader(fh)}}


@needs_sandbox
@pytest.mark.parametrize("name", list(RUNTIME_CHEATS))
def test_the_twin_reached_by_any_route_scores_nothing(reached, name):
    row = reached["rows"][name]
    assert (row["01_goals:check_next_goal"], row["01_goals:check_double"]) == ("0", "1"), row
    ex = reached["summary"]["students"][name]["notebooks"]["01_goals"]["exercises"]["check_next_goal"]
    assert ex["library_twin"] and "hidden test: next_goal called the library's own next_goal: write it yourself" \
        == ex["reason"], ex  # the runtime check, not the static one (which does not see these)


@needs_sandbox
@pytest.mark.parametrize("name", list(CHILD_PROCESS_CHEATS))
def test_the_twin_reached_from_another_process_scores_nothing(reached, name):
    row = reached["rows"][name]
    assert (row["01_goals:check_next_goal"], row["01_goals:check_double"]) == ("0", "1"), row


@needs_sandbox
@pytest.mark.parametrize("name", list(HONEST_HELPERS))
def test_honest_helpers_keep_their_points(reached, name):
    row = reached["rows"][name]
    assert (row["01_goals:check_next_goal"], row["total"], row["reasons"]) == ("2", "3", ""), row
