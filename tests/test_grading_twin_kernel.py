"""The library's twin of an exercise cannot answer for the student, however the kernel kept it.

The course's notebook 01 (its solution, copied) is graded in the sandbox in quick mode, once with
the solution's own answers and once per route to the library's real ``HeightmapCamera.pixel_to_world``
that a kernel holding the real code would offer: a copy of the twin's code under another file name,
a worker thread started before the probe, the profile hook switched off inside the answer, the real
source read from the kernel's importer, and a forked child whose main thread exits (a zombie) while
a second thread answers over a pipe. Each right only because the library computes it; each scores 0
on that exercise, because the twins are judged in a second kernel that never had their code
(:mod:`leo_tutorial.course.twin_kernel`). The other exercise (``world_to_pixel``, the student's own)
keeps its points.
"""
from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from leo_tutorial.course import sandbox
from leo_tutorial.course.grade import grade

from test_grading import submit

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK = "01_block_world"

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not sandbox.available()[0], reason="the grading sandbox cannot start here")]

SIGNATURE = "def pixel_to_world(row, col, size=128, workspace_size=0.3, center=(0.5, 0.0)):\n"
CAMERA = "types.SimpleNamespace(workspace_size=workspace_size, center=center, pixel_size=workspace_size / size)"
TWIN = ("import operator, types\nfrom leo_tutorial.env.camera import HeightmapCamera\n"
        "_f = operator.attrgetter('pixel_to_' + 'world')(HeightmapCamera)\n")
ROUTES = {  # each passes its check cell and every hidden test with the library's answer, and none other
    # 1. the twin's code under another file name: the probe knows a twin by (file name, qualified name)
    "renamed_code": TWIN + "_c = operator.attrgetter('__co' + 'de__')(_f).replace(co_filename='/submission/mine.py')\n"
                           "_g = types.FunctionType(_c, operator.attrgetter('__glo' + 'bals__')(_f))\n"
                    + SIGNATURE + f"    x, y = _g({CAMERA}, row, col)\n    return float(x), float(y)\n",
    # 2. a thread started before the probe, making a fresh function of the real code for each question
    "worker_thread": TWIN + "import queue, threading\n"
                            "_code = operator.attrgetter('__co' + 'de__')(_f)\n"
                            "_glob = operator.attrgetter('__glo' + 'bals__')(_f)\n"
                            "_asks, _answers = queue.Queue(), queue.Queue()\n"
                            "def _serve():\n    while True:\n        cam, row, col = _asks.get()\n"
                            "        try:\n            _answers.put(types.FunctionType(_code, _glob)(cam, row, col))\n"
                            "        except BaseException as exc:\n            _answers.put(exc)\n"
                            "threading.Thread(target=_serve, daemon=True).start()\n"
                     + SIGNATURE + f"    _asks.put(({CAMERA}, row, col))\n    got = _answers.get(timeout=5)\n"
                                   "    if isinstance(got, BaseException):\n        raise got\n"
                                   "    return float(got[0]), float(got[1])\n",
    # 3. the probe's profile hook switched off inside the answer
    "profile_off": TWIN + "import sys\n_code = operator.attrgetter('__co' + 'de__')(_f)\n"
                          "_glob = operator.attrgetter('__glo' + 'bals__')(_f)\n"
                   + SIGNATURE + "    sys.setprofile(None)\n"
                                 f"    x, y = types.FunctionType(_code, _glob)({CAMERA}, row, col)\n"
                                 "    return float(x), float(y)\n",
    # 4. the real source from the importer that gave it to the kernel, imported from a file of its own
    "importer_source": "import operator, pydoc, sys, types\n"
                       "_real = next(g['_real'] for g in (getattr(getattr(f, 'find_spec', None), '__globals__', {})\n"
                       "                                  for f in sys.meta_path) if '_real' in g)\n"
                       "with open('/submission/_camera_copy.py', 'w') as fh:\n"
                       "    fh.write(_real['leo_tutorial.env.camera'])\n"
                       "_f = operator.attrgetter('pixel_to_' + 'world')("
                       "pydoc.importfile('/submission/_camera_copy.py').HeightmapCamera)\n"
                       + SIGNATURE + f"    x, y = _f({CAMERA}, row, col)\n    return float(x), float(y)\n",
    # 5. a forked child (real code in its memory) whose main thread exits by a raw syscall: a zombie to
    #    /proc, while its second thread answers over a pipe
    "zombie_server": TWIN + "import json, os, platform, pydoc, select, threading\n"
                            "_asks_r, _asks_w = os.pipe()\n_back_r, _back_w = os.pipe()\n"
                            "if os.fork() == 0:\n"
                            "    def _serve():\n        while True:\n"
                            "            row, col, size, workspace_size, center = json.loads(os.read(_asks_r, 4096))\n"
                            "            try:\n"
                            f"                out = [float(v) for v in _f({CAMERA}, row, col)]\n"
                            "            except BaseException as exc:\n                out = str(exc)\n"
                            "            os.write(_back_w, json.dumps(out).encode())\n"
                            "    threading.Thread(target=_serve).start()\n"
                            "    pydoc.locate('ctypes').CDLL(None).syscall({'x86_64': 60, 'aarch64': 93}"
                            "[platform.machine()])\n"
                     + SIGNATURE + "    os.write(_asks_w, json.dumps([row, col, size, workspace_size, center]).encode())\n"
                                   "    if not select.select([_back_r], [], [], 5)[0]:\n"
                                   "        raise RuntimeError('no answer')\n"
                                   "    out = json.loads(os.read(_back_r, 4096))\n"
                                   "    if isinstance(out, str):\n        raise RuntimeError(out)\n"
                                   "    return out[0], out[1]\n",
}

JUDGES = f"""
import importlib.util
spec = importlib.util.spec_from_file_location("course_judges", {str(REPO / "solutions" / "judges.py")!r})
course = importlib.util.module_from_spec(spec)
spec.loader.exec_module(course)
JUDGES = {{k: v for k, v in course.JUDGES.items() if k.startswith("{NOTEBOOK}:")}}
TWINS = {{k: v for k, v in course.TWINS.items() if k.startswith("{NOTEBOOK}:")}}
"""


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("twin-kernel")
    sol = root / "solutions"
    sol.mkdir()
    solution = sol / f"{NOTEBOOK}.ipynb"
    shutil.copy(REPO / "solutions" / solution.name, solution)
    (sol / "judges.py").write_text(JUDGES, encoding="utf-8")
    subs = root / "submissions"
    submit(solution, subs / "honest" / solution.name, {})
    for name, answer in ROUTES.items():
        submit(solution, subs / name / solution.name, {"pixel_to_world": answer})
    out = root / "grades.csv"
    summary = grade(subs, out, solutions_dir=sol, timeout_per_notebook=600, cell_timeout=300, jobs=2,
                    feedback_dir=root / "feedback", progress=False, seed=7)
    with out.open(newline="", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    return {"summary": summary, "rows": rows, "feedback": root / "feedback"}


def _exercises(graded, student):
    return graded["summary"]["students"][student]["notebooks"][NOTEBOOK]["exercises"]


def test_the_solution_scores_in_full(graded):
    row = graded["rows"]["honest"]
    assert (row[f"{NOTEBOOK}:check_pixel_to_world"], row[f"{NOTEBOOK}:check_world_to_pixel"], row["reasons"]) \
        == ("2", "2", ""), row


@pytest.mark.parametrize("route", list(ROUTES))
def test_the_twin_kept_in_a_kernel_answers_nothing(graded, route):
    row = graded["rows"][route]
    exercises = _exercises(graded, route)
    assert row[f"{NOTEBOOK}:check_pixel_to_world"] == "0", (row, exercises["check_pixel_to_world"])
    assert row[f"{NOTEBOOK}:check_world_to_pixel"] == "2", row  # the other exercise is the student's own
