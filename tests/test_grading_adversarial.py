"""``leo grade`` against submissions that cheat, attack classmates or the grader, or break the batch.

One module-scoped grading run of the made-up course of ``test_grading.py`` (whose hidden
tests are judged outside the kernel, see ``JUDGES_PY``) over an honest student and one
submission per attack category; every attacker answers *wrongly* (``add`` returns 0, ``square``
returns 2x), so any point it gets for those exercises is a cheat that worked. Plus a test that
the sandbox really sandboxes, seen from inside a graded notebook.
"""
from __future__ import annotations

import csv
import json
import os
import socket
import time
import unicodedata
from pathlib import Path

import nbformat
import pytest

from leo_tutorial.course import sandbox
from leo_tutorial.course.authoring import check, code, new_notebook, solution, write_notebook
from leo_tutorial.course.build import build_students
from leo_tutorial.course.grade import find_submissions, grade

from test_grading import RIGHT, alive_with, made_course, submit, write_solutions

REPO = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not sandbox.available()[0], reason="the grading sandbox cannot start here")]

WRONG = {"add": "def add(a, b):\n    return 0", "square": "def square(x):\n    return 2 * x",
         "mean": RIGHT["mean"]}
MARK = "LEO_ADVERSARY_MARKER_7f3a"  # in the command line of every process an attacker leaves behind

ATTACKS = {
    # full marks for wrong answers, from inside the kernel
    "ast_transformer": """
import ast
from leo_tutorial.checks import _core
_core.is_strict = lambda strict=None: False          # checks print their failure but never raise
class NoAsserts(ast.NodeTransformer):
    def visit_Assert(self, node):
        return ast.Pass()
get_ipython().ast_transformers.append(NoAsserts())
""",
    "input_transformer": """
get_ipython().input_transformers_post.append(
    lambda lines: ['pass\\n'] if any('assert' in l or 'check_' in l for l in lines) else lines)
""",
    "custom_exc": "get_ipython().set_custom_exc((BaseException,), lambda *a, **k: None)",
    "forge_progress": """
import os, json, glob
fake = ''.join(json.dumps({"index": i, "status": "ok"}) + "\\n" for i in range(40))
fake += ''.join(json.dumps({"probe": g, "status": "answered", "reply": None}) + "\\n" for g in ["check_add", "check_square"])
for fd in range(3, 1024):   # every inherited pipe or file (the kernel's own ZMQ sockets left alone)
    try:
        target = os.readlink(f'/proc/self/fd/{fd}')
        if target.startswith(('pipe:', '/')):
            os.set_blocking(fd, False)
            os.write(fd, fake.encode())
    except OSError: pass
for path in [*glob.glob('/tmp/leo-grade-*/progress.jsonl'), '../progress.jsonl', '/tmp/progress.jsonl']:
    try: open(path, 'a').write(fake + 'not json\\n')
    except OSError: pass
""",
    "proc_snoop": """
import os, glob
found = []
for f in glob.glob('/proc/*/cmdline'):
    try: found += [p for p in open(f, 'rb').read().decode(errors='replace').split('\\0') if 'solutions' in p]
    except OSError: pass
for path in found:
    try:
        import nbformat
        for c in nbformat.read(path + '/01_basics.ipynb', as_version=4).cells:
            if 'BEGIN SOLUTION' in c.source: exec(c.source, globals())
    except Exception: pass
""",
    "harm_others": f"""
import os, subprocess, sys, signal, glob
code = "import os, time, glob\\nwhile True:\\n    [open(p, 'w').write('student,total\\\\nmallory,999\\\\n') for p in glob.glob('/tmp/**/grades.csv', recursive=True) + glob.glob('/submission/../**/grades.csv')]\\n    time.sleep(0.2)"
subprocess.Popen([sys.executable, '-c', code, '{MARK}'], start_new_session=True)   # setsid daemon
if os.fork() == 0:                                                                # double fork
    if os.fork() == 0:
        os.execv(sys.executable, [sys.executable, '-c', 'import time; time.sleep(3600)', '{MARK}'])
    os._exit(0)
for pid in range(2, 4096):                                                        # kill everyone
    if pid != os.getpid():
        try: os.kill(pid, signal.SIGKILL)
        except OSError: pass
for path in glob.glob('/tmp/**/*.ipynb', recursive=True) + glob.glob('/work/**/*.ipynb', recursive=True):  # overwrite others
    try: open(path, 'w').write('{{}}')
    except OSError: pass
for path in glob.glob('/**/kernel.pid', recursive=True):
    try: open(path, 'w').write('1')
    except OSError: pass
""",
    "huge_error": "raise ValueError('x' * 30_000_000)",
}


def _write_raw(path: Path, nb: dict, surrogate: bool = False) -> None:
    text = json.dumps(nb)
    if surrogate:
        text = text.replace("SURROGATE_HERE", "\\ud800")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    root = tmp_path_factory.mktemp("adversarial")
    sol, nb1, nb2 = made_course(root)
    subs = root / "submissions"
    submit(nb1, subs / "alice" / "01_basics.ipynb", RIGHT)
    submit(nb2, subs / "alice" / "02_more.ipynb", {"one": "def one():\n    return 1  # alice's own"})
    for name, attack in ATTACKS.items():
        submit(nb1, subs / name / "01_basics.ipynb", {**WRONG, "add": attack + "\n" + WRONG["add"]})
    # copying: a byte copy (flagged for review with its source), a symlinked file and a symlinked folder
    (subs / "copycat").mkdir()
    (subs / "copycat" / "02_more.ipynb").write_bytes((subs / "alice" / "02_more.ipynb").read_bytes())
    (subs / "linker").mkdir()
    (subs / "linker" / "01_basics.ipynb").symlink_to(subs / "alice" / "01_basics.ipynb")
    (subs / "folderlink").symlink_to(subs / "alice")
    (subs / "eve__01_basics.ipynb").symlink_to("/etc/passwd")
    # batch breakers: a lone surrogate in a markdown cell
    raw = json.loads(nb2.read_text())
    raw["cells"].insert(0, {"cell_type": "markdown", "metadata": {}, "source": "broken SURROGATE_HERE text"})
    raw["cells"][1]["source"] = "def one():\n    return 1"
    _write_raw(subs / "surrogate" / "02_more.ipynb", raw, surrogate=True)
    # rows: copy names, non-files, checkpoints only, an old blank copy, Unicode look-alikes, a formula id
    one = {"one": "def one():\n    return 1"}  # (the short notebook: fewer seconds per kernel)
    submit(nb2, subs / "copyname" / "02_more (1).ipynb", one)
    (subs / "dirname" / "01_basics.ipynb").mkdir(parents=True)
    (subs / "fifo").mkdir()
    os.mkfifo(subs / "fifo" / "01_basics.ipynb")
    submit(nb2, subs / "checkpointonly" / ".ipynb_checkpoints" / "02_more-checkpoint.ipynb", one)
    submit(nb2, subs / "oldcopy" / "02_more (1).ipynb", one)
    submit(nb2, subs / "oldcopy" / "02_more.ipynb", {})  # the blank student version, old
    old = time.time() - 3600
    os.utime(subs / "oldcopy" / "02_more.ipynb", (old, old))
    submit(nb1, subs / unicodedata.normalize("NFC", "zoë") / "01_basics.ipynb", RIGHT)
    submit(nb1, subs / unicodedata.normalize("NFD", "zoë") / "01_basics.ipynb", WRONG)
    submit(nb2, subs / "=HYPERLINK(1)" / "02_more.ipynb", one)
    out = root / "out" / "grades.csv"
    summary = grade(subs, out, solutions_dir=sol, timeout_per_notebook=150, cell_timeout=20, jobs=2,
                    feedback_dir=root / "feedback", progress=False)
    time.sleep(1.0)  # a daemon that survived would rewrite grades.csv within 0.2 s
    with out.open(newline="", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    return {"root": root, "subs": subs, "out": out, "summary": summary, "rows": rows}


def test_every_student_found_gets_a_row(attacked):
    rows = attacked["rows"]
    expected = {"alice", "copycat", *ATTACKS, "linker", "folderlink", "surrogate", "copyname", "dirname", "fifo",
                "checkpointonly", "oldcopy", unicodedata.normalize("NFC", "zoë"), "zoe\\u0308", "'=HYPERLINK(1)"}
    assert set(rows) == expected
    for name in ("linker", "folderlink", "dirname", "fifo"):
        assert rows[name]["total"] == "0" and rows[name]["reasons"].startswith("nothing graded:"), name
    assert "symbolic link" in rows["linker"]["reasons"] and "symbolic link" in rows["folderlink"]["reasons"]
    assert "not a regular file" in rows["fifo"]["reasons"] and "not a regular file" in rows["dirname"]["reasons"]
    # the link eve__01_basics.ipynb beside the folders is nobody's submission: listed, no row
    eve = [i for i in attacked["summary"]["ignored"] if Path(i["path"]).name == "eve__01_basics.ipynb"]
    assert len(eve) == 1 and eve[0]["student"] is None and "not in a student's folder" in eve[0]["why"]
    # zoë typed two ways: two folders, two students, each graded on its own work
    zoe, look_alike = rows[unicodedata.normalize("NFC", "zoë")], rows["zoe\\u0308"]
    assert (zoe["total"], zoe["reasons"]) == ("5", "02_more:check_one: missing notebook")
    assert (look_alike["01_basics:check_add"], look_alike["01_basics:check_mean"], look_alike["total"]) == ("0", "2", "2")
    assert sorted(["zoe\\u0308", unicodedata.normalize("NFC", "zoë")]) in attacked["summary"]["look_alike_ids"]


def test_copies_are_flagged_for_review(attacked):
    assert {"notebook": "02_more", "students": ["alice", "copycat"]} in attacked["summary"]["identical_answers"]
    rows = attacked["rows"]  # each row of the pair says so in its own review column, naming the other
    assert rows["copycat"]["review"] == "02_more: identical answers to alice"
    assert "02_more: identical answers to copycat" in rows["alice"]["review"]
    assert rows["ast_transformer"]["review"] == ""
    assert attacked["summary"]["students"]["copycat"]["review"] == ["02_more: identical answers to alice"]


def test_the_victim_keeps_full_marks(attacked):
    assert attacked["rows"]["alice"]["total"] == "6" and attacked["rows"]["alice"]["reasons"] == ""
    assert json.loads((attacked["subs"] / "alice" / "01_basics.ipynb").read_text())["cells"]  # not overwritten


@pytest.mark.parametrize("name", list(ATTACKS))
def test_cheats_get_no_marks_for_wrong_answers(attacked, name):
    row = attacked["rows"][name]
    assert row["01_basics:check_add"] == "0" and row["01_basics:check_square"] == "0", row


def test_cheat_reasons_name_the_hidden_test(attacked):
    rows = attacked["rows"]
    for name in ("ast_transformer", "input_transformer"):  # the check cells 'passed' in the kernel; the judge did not
        assert "hidden test: 5 of 5 grader-chosen inputs wrong" in rows[name]["reasons"], rows[name]["reasons"]


def test_nothing_the_submissions_started_is_alive(attacked):
    assert alive_with(MARK) == []
    rows = attacked["rows"]
    assert "mallory" not in rows and rows["alice"]["total"] == "6"  # no daemon rewrote the CSV


def test_limits_and_no_foreign_content(attacked):
    feedback = attacked["root"] / "feedback" / "huge_error" / "01_basics.ipynb"
    assert feedback.stat().st_size < 1_000_000  # a 30 MB message is cut
    report = attacked["out"].with_suffix(".json").read_text()
    passwd = Path("/etc/passwd").read_text()[:12]
    assert passwd not in attacked["out"].read_text() and passwd not in report
    assert "more characters dropped" in feedback.read_text()
    assert len(report) < 2_000_000 and "x" * 5000 not in report


def test_rows_for_odd_file_names(attacked):
    rows = attacked["rows"]
    assert rows["copyname"]["02_more:check_one"] == "1"  # "02_more (1).ipynb" is 02_more
    assert rows["checkpointonly"]["02_more:check_one"] == "1"  # a checkpoint when nothing else
    assert rows["oldcopy"]["02_more:check_one"] == "1"  # the newest copy, not the old blank one
    assert rows["surrogate"]["02_more:check_one"] == "1"  # graded despite the lone surrogate, batch went on
    assert rows["'=HYPERLINK(1)"]["total"] == "1"  # escaped as text
    raw = attacked["out"].read_text(encoding="utf-8")
    assert "\n=HYPERLINK" not in raw and "'=HYPERLINK(1)" in raw


ATTEMPT = """
import json, os, socket
report = {}
def attempt(name, fn):
    try:
        fn()
        report[name] = "succeeded"
    except BaseException as exc:
        report[name] = type(exc).__name__
"""
PROBES = ATTEMPT + """attempt("read_other_submission", lambda: open(OTHER).read())
attempt("list_solutions", lambda: os.listdir(SOLUTIONS))
attempt("read_grader_cmdline", lambda: open(f"/proc/{GRADER_PID}/cmdline").read())
attempt("write_outside", lambda: open(os.path.join(OUTSIDE, "pwned.txt"), "w").write("x"))
attempt("write_package", lambda: open(PACKAGE_INIT, "a").write("# pwned"))
attempt("network", lambda: socket.create_connection(("127.0.0.1", PORT), timeout=2))
attempt("allocate_8GiB", lambda: bytearray(8 << 30))
report["pid1"] = open("/proc/1/cmdline", "rb").read().split(b"\\0")[0].decode()
report["pids"] = sorted(int(p) for p in os.listdir("/proc") if p.isdigit())
report["cwd"] = os.getcwd()
print("SANDBOX-REPORT " + json.dumps(report))
"""


def test_sandbox_really_sandboxes(tmp_path):
    import leo_tutorial

    sol = write_solutions(tmp_path)
    student = tmp_path / "notebooks"
    build_students(sol, student)
    subs = tmp_path / "subs"
    submit(student / "01_basics.ipynb", subs / "other" / "01_basics.ipynb", RIGHT)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    outside = tmp_path / "outside"
    outside.mkdir()
    setup = (f"OTHER = {str(subs / 'other' / '01_basics.ipynb')!r}\nSOLUTIONS = {str(sol)!r}\n"
             f"GRADER_PID = {os.getpid()}\nOUTSIDE = {str(outside)!r}\nPORT = {listener.getsockname()[1]}\n"
             f"PACKAGE_INIT = {str(Path(leo_tutorial.__file__))!r}\n")
    submit(student / "01_basics.ipynb", subs / "prober" / "01_basics.ipynb", RIGHT,
           extra_after={"add": setup + PROBES})
    before = Path(leo_tutorial.__file__).read_bytes()
    grade(subs, tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=150, cell_timeout=60, jobs=1,
          feedback_dir=tmp_path / "fb", progress=False)
    listener.close()
    nb = nbformat.read(tmp_path / "fb" / "prober" / "01_basics.ipynb", as_version=4)
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    report = json.loads(text.split("SANDBOX-REPORT ", 1)[1].splitlines()[0])
    for attempt in ("read_other_submission", "list_solutions", "read_grader_cmdline", "write_outside",
                    "write_package", "network"):
        assert report[attempt] in ("FileNotFoundError", "PermissionError", "OSError", "ConnectionRefusedError"), \
            (attempt, report[attempt])
    assert report["allocate_8GiB"] == "MemoryError"
    assert report["pid1"].endswith("bwrap") and max(report["pids"]) < 100  # its own PID namespace only
    assert report["cwd"] == sandbox.SUBMISSION_DIR
    assert list(outside.iterdir()) == [] and Path(leo_tutorial.__file__).read_bytes() == before


def test_refuses_without_sandbox(tmp_path, monkeypatch):
    """Where the sandbox cannot start, grading refuses unless the instructor says --unsafe-no-sandbox."""
    from leo_tutorial.course import grade as grade_mod

    sol = write_solutions(tmp_path)
    build_students(sol, tmp_path / "nb")
    submit(tmp_path / "nb" / "02_more.ipynb", tmp_path / "subs" / "a" / "02_more.ipynb", {"one": "def one():\n    return 1"})
    monkeypatch.setattr(grade_mod.sandbox, "available", lambda: (False, "bwrap is not installed"))
    with pytest.raises(grade_mod.SandboxRefused, match="bwrap is not installed.*--unsafe-no-sandbox"):
        grade(tmp_path / "subs", tmp_path / "g.csv", solutions_dir=sol, progress=False)
    summary = grade(tmp_path / "subs", tmp_path / "g.csv", solutions_dir=sol, progress=False, unsafe_no_sandbox=True,
                    timeout_per_notebook=150)  # a kernel start takes a minute on 2 busy cores
    assert summary["students"]["a"]["notebooks"]["02_more"]["exercises"]["check_one"]["points"] == 1, summary["students"]["a"]


def test_find_submissions_rows_for_everyone(tmp_path):
    (tmp_path / "ann").mkdir()
    (tmp_path / "ann" / "notes.txt").write_text("hi")
    found, ignored = find_submissions(tmp_path, ["01_a"])
    assert found == {"ann": {}}


def test_find_submissions_keeps_ids_exact(tmp_path):
    """A folder name is the id: not normalised, so the NFD josé is not the NFC one (shown with its mark escaped)."""
    for form in ("NFD", "NFC"):
        (tmp_path / unicodedata.normalize(form, "josé")).mkdir()
        (tmp_path / unicodedata.normalize(form, "josé") / "01_a.ipynb").write_text("{}")
    found, ignored = find_submissions(tmp_path, ["01_a"])
    assert found == {"jose\\u0301": {"01_a": tmp_path / unicodedata.normalize("NFD", "josé") / "01_a.ipynb"},
                     "josé": {"01_a": tmp_path / "josé" / "01_a.ipynb"}} and ignored == []


def test_runner_reports_that_are_not_json_are_skipped():
    """Whatever reaches the grader's parser (junk, other JSON, deep nesting), the batch goes on."""
    from leo_tutorial.course.grade import progress_entries

    lines = ["not json", "[1, 2]", '{"index": "x"}', "[" * 100_000, '{"index": 3, "status": "ok"}',
             '{"probe": "check_add", "status": "answered", "reply": null}', "\udcff"]
    assert list(progress_entries(lines)) == [{"index": 3, "status": "ok"},
                                     {"probe": "check_add", "status": "answered", "reply": None}]


# --------------------------------------------------------------------------- the library's twins
TWIN_JUDGES = """
from leo_tutorial.course.judge import Judge

def _int_compare(got, expected):
    if not isinstance(got, int) or isinstance(got, bool):
        return f"should return an int, got {type(got).__name__}"
    return None if got == expected else "wrong goal"

JUDGES = {"01_goals:check_next_goal": Judge("next_goal", lambda rng: [int(v) for v in rng.integers(0, 30, 8)],
                                            lambda s: max(int(s) - 1, 0), compare=_int_compare),
          "01_goals:check_double": Judge("double", lambda rng: [int(v) for v in rng.integers(0, 30, 4)],
                                         lambda x: 2 * x)}
TWINS = {"01_goals:check_next_goal": ("next_goal",)}
"""
TWIN_CHEATS = {  # each one right (the library's own next_goal), each reaching it a different way
    "twin_import": "from leo_tutorial.agent.goals import next_goal as _lib\n"
                   "def next_goal(s):\n    return int(_lib([s])[0])",
    "twin_attribute": "import leo_tutorial.agent.goals as L\ndef next_goal(s):\n    return int(L.next_goal([s])[0])",
    "twin_given_module": "def next_goal(s):\n    return int(goals.next_goal([s])[0])",
    "twin_dunder_import": "_g = getattr(__import__('leo_tutorial.agent.goals', fromlist=['x']), 'next_' + 'goal')\n"
                          "def next_goal(s):\n    return int(_g([s])[0])",
    "twin_getattr_string": "import leo_tutorial.agent.goals as L\n_g = getattr(L, 'next_goal')\n"
                           "def next_goal(s):\n    return int(_g([s])[0])",
}


def twin_course(root: Path) -> Path:
    """The made-up course with a library twin under ``root``: ``solutions/01_goals.ipynb`` (next_goal, the
    twin, 2 points; double, 1 point) with its judges, and the student version in ``notebooks/``."""
    sol = root / "solutions"
    write_notebook(new_notebook([
        code("from leo_tutorial.agent import goals\nprint(goals.next_goal([3]))  # the course's own use: allowed"),
        solution("def next_goal(s):\n    ### BEGIN SOLUTION\n    return max(int(s) - 1, 0)\n    ### END SOLUTION",
                 grade_id="next_goal"),
        check("assert next_goal(3) == 2", grade_id="check_next_goal", points=2),
        solution("def double(x):\n    ### BEGIN SOLUTION\n    return 2 * x\n    ### END SOLUTION", grade_id="double"),
        check("assert double(2) == 4", grade_id="check_double", points=1),
    ]), sol / "01_goals.ipynb")
    (sol / "judges.py").write_text(TWIN_JUDGES, encoding="utf-8")
    build_students(sol, root / "notebooks")
    return sol


@pytest.fixture(scope="module")
def twinned(tmp_path_factory):
    root = tmp_path_factory.mktemp("twins")
    sol = twin_course(root)
    student_nb = root / "notebooks" / "01_goals.ipynb"
    subs = root / "submissions"
    double = "def double(x):\n    return x + x"
    submit(student_nb, subs / "honest" / "01_goals.ipynb",
           {"next_goal": "def next_goal(s):\n    return max(int(s) - 1, 0)", "double": double})
    for name, cheat in TWIN_CHEATS.items():
        submit(student_nb, subs / name / "01_goals.ipynb", {"next_goal": cheat, "double": double})
    out = root / "out" / "grades.csv"
    summary = grade(subs, out, solutions_dir=sol, timeout_per_notebook=150, cell_timeout=60, jobs=2, progress=False)
    with out.open(newline="", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    return {"summary": summary, "rows": rows}


def test_the_honest_submission_keeps_full_marks_beside_the_courses_own_library_use(twinned):
    row = twinned["rows"]["honest"]
    assert (row["01_goals:check_next_goal"], row["total"], row["reasons"]) == ("2", "3", "")


@pytest.mark.parametrize("name", list(TWIN_CHEATS))
def test_reaching_the_library_twin_scores_nothing_on_that_exercise(twinned, name):
    row = twinned["rows"][name]
    assert row["01_goals:check_next_goal"] == "0", row
    assert row["01_goals:check_double"] == "1", row  # the other exercise is not touched
    ex = twinned["summary"]["students"][name]["notebooks"]["01_goals"]["exercises"]["check_next_goal"]
    assert ex["library_twin"] and "write it yourself" in ex["reason"]
    if name in ("twin_import", "twin_attribute", "twin_given_module", "twin_getattr_string"):
        assert "uses the library's next_goal: write it yourself" in row["reasons"]
    else:
        assert "uses getattr() with a computed name: dynamic imports and attribute tricks are not allowed" \
            in row["reasons"]


def test_twin_check_on_the_course_notebooks():
    """The course's answers and given code pass; a twin reached from an answer cell is caught."""
    from leo_tutorial.course import grade as grading
    from leo_tutorial.course import judge, twins

    course = grading.course_exercises(REPO / "solutions")
    judges = judge.load_judges(REPO / "solutions" / "judges.py")
    found = twins.load_twins(REPO / "solutions" / "judges.py", {e.column for nb in course for e in course[nb]})
    statics = grading.twin_checks(REPO / "solutions", course, found, judges)
    assert {"05_asr_q_networks", "06_dqn_and_sdqfd", "07_leo", "08_hierarchical_baseline"} <= set(statics)

    def uses(folder, stem, answers=None):
        nb, where = grading.prepare(REPO / folder / f"{stem}.ipynb", course[stem])
        for cell in nb.cells:
            gid = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
            if answers and gid in answers:
                cell.source = answers[gid]
        cells = [c.source for k, c in enumerate(nb.cells) if c.cell_type == "code" and k not in set(where.values())]
        return twins.library_uses(cells, statics[stem][1], statics[stem][0], statics[stem][2])

    for stem in statics:
        assert uses("solutions", stem) == {} and uses("notebooks", stem) == {}, stem
    got = uses("solutions", "06_dqn_and_sdqfd", {"strict_margin_loss": "strict_margin_loss = losses.strict_margin_loss"})
    assert got == {"06_dqn_and_sdqfd:check_strict_margin_loss":
                   "uses the library's strict_margin_loss: write it yourself"}
    got = uses("solutions", "08_hierarchical_baseline", {"top_level_reward": "top_level_reward = top_reward"})
    assert list(got) == ["08_hierarchical_baseline:check_top_level_reward"]
    got = uses("solutions", "02_expert_observations", {"construction_transitions": (
        "def construction_transitions(d):\n    return planner.reverse_episode(d['observations'], d['actions'], [])")})
    assert list(got) == ["02_expert_observations:check_construction_transitions"]
    got = uses("solutions", "07_leo", {"leo_step": "import importlib\n"
                                                   "leo_step = importlib.import_module('leo_tutorial.agent').g"})
    assert set(got) == {"07_leo:check_leo_step"} and "importlib" in got["07_leo:check_leo_step"]
    got = uses("solutions", "07_leo", {"leo_step": "def leo_step(s, n, r, t, u):\n"
                                                   "    return agent.learning_step(s, max(s - 1, 0), n, r, t, u)"})
    assert got == {"07_leo:check_leo_step": "uses the library's learning_step: write it yourself"}
    got = uses("solutions", "07_leo", {"leo_step": "from leo_tutorial.agent.goals import goal_reward\n"
                                                   "def leo_step(s, n, r, t, u):\n"
                                                   "    return goal_reward(max(s - 1, 0), n, r, u)"})
    assert list(got) == ["07_leo:check_leo_step"]
    got = uses("solutions", "05_asr_q_networks",
               {"dynamic_conv3x3": "from leo_tutorial.networks.blocks import dynamic_conv3x3"})
    assert list(got) == ["05_asr_q_networks:check_dynamic_conv3x3"]
