"""The sandbox's non-root path (a user namespace), and ``leo grade`` refusing where no sandbox starts.

Everything else in the grading tests runs as root, where the kernel drops to a uid of its own.
An instructor who grades as an ordinary user gets the other path of
:func:`leo_tutorial.course.sandbox.bwrap_argv`: bubblewrap creates a user namespace. Here a
root test process becomes an unprivileged user (``setpriv``) and starts the sandbox as that
user, through the same launcher a graded kernel goes through (``python -I -S sandbox.py
CONFIG.json``: limits, death with the parent, then ``bwrap``), and probes it from inside.
Where the machine cannot do that, the test is skipped and says why.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from leo_tutorial.course import sandbox

from test_grading import submit, write_solutions
from test_grading_adversarial import ATTEMPT

pytestmark = pytest.mark.slow  # the slow tier (tests/conftest.py, README: Contributing)


REPO = Path(__file__).resolve().parents[1]
NOBODY = 65534

INSIDE = ATTEMPT + r"""
report.update(uid=os.getuid(), hostname=socket.gethostname(), cwd=os.getcwd())
attempt("read_solutions", lambda: os.listdir(SOLUTIONS))
attempt("read_outside_file", lambda: open(OUTSIDE_FILE).read())
attempt("write_outside", lambda: open(os.path.join(OUTSIDE, "pwned.txt"), "w").write("x"))
attempt("write_package", lambda: open(PACKAGE_INIT, "a").write("# pwned"))
attempt("network", lambda: socket.create_connection(("127.0.0.1", PORT), timeout=2))
attempt("allocate_3GiB", lambda: bytearray(3 << 30))
attempt("write_submission", lambda: open("/submission/mine.txt", "w").write("mine"))
_fs = os.statvfs("/submission")
report["submission_bytes"] = _fs.f_blocks * _fs.f_frsize
report["pids"] = sorted(int(p) for p in os.listdir("/proc") if p.isdigit())
print("SANDBOX-REPORT " + json.dumps(report))
"""


def _as_user(argv: list[str], **kwargs) -> subprocess.CompletedProcess:
    """Run ``argv`` as the unprivileged user (setpriv from root; as is when not root)."""
    if os.geteuid() == 0:
        argv = [shutil.which("setpriv"), f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", *argv]
    return subprocess.run(argv, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL, **kwargs)


def _open_dir() -> Path:
    """A folder the unprivileged user can use (pytest's tmp_path is root's own, mode 0700)."""
    path = Path(tempfile.mkdtemp(prefix="leo-userns-"))
    path.chmod(0o777)
    return path


@pytest.fixture
def user_dir():
    if os.geteuid() == 0 and shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv (util-linux): cannot become an unprivileged user")
    if shutil.which("bwrap") is None:
        pytest.skip("bwrap is not installed")
    path = _open_dir()
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_sandbox_as_an_unprivileged_user_sandboxes(user_dir):
    """As an ordinary user the sandbox runs in a user namespace, with the same confinement."""
    import leo_tutorial

    who = _as_user([sys.executable, "-c", "import os; print(os.geteuid())"])
    if who.returncode != 0:
        pytest.skip(f"this Python does not run as uid {NOBODY}: {who.stderr.strip()[-300:]}")
    work, outside = user_dir / "work", user_dir / "outside"
    work.mkdir()
    outside.mkdir()
    work.chmod(0o777)
    secret = outside / "secret.txt"
    secret.write_text("not yours")
    secret.chmod(0o644)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    # The interpreter inside: this one where the user can see its installation, else the system's
    # (the point here is the namespaces and limits, which do not depend on the interpreter).
    visible = _as_user([sys.executable, "-c", "import os, sys; print(os.access(os.path.realpath(sys.executable), os.X_OK))"])
    python = sys.executable if visible.stdout.strip() == "True" and "/root/" not in os.path.realpath(sys.executable) \
        else "/usr/bin/python3"
    setup = (f"SOLUTIONS = {str(REPO / 'solutions')!r}\nOUTSIDE = {str(outside)!r}\nOUTSIDE_FILE = {str(secret)!r}\n"
             f"PORT = {listener.getsockname()[1]}\nPACKAGE_INIT = {str(Path(leo_tutorial.__file__))!r}\n")
    prefixes = [sys.base_prefix, sys.prefix] if python == sys.executable else ["/usr", sys.prefix]
    config = {"work_dir": str(work), "ipc_dir": None, "uid": None, "sandbox": True,
              "binds": sandbox.sandbox_binds(prefixes), "env": sandbox.kernel_env(),
              "limits": {**dataclasses.asdict(sandbox.Limits()), "memory_bytes": 2 << 30},
              "command": [python, "-I", "-S", "-c", setup + INSIDE]}
    (user_dir / "config.json").write_text(json.dumps(config))
    (user_dir / "config.json").chmod(0o644)
    before = Path(leo_tutorial.__file__).read_bytes()
    done = _as_user([sys.executable, "-I", "-S", str(Path(sandbox.__file__).resolve()), str(user_dir / "config.json")])
    listener.close()
    if "SANDBOX-REPORT " not in done.stdout:
        reason = (done.stderr or done.stdout).strip()[-300:]
        if any(s in reason for s in ("namespace", "uid map", "Operation not permitted", "Permission denied")):
            pytest.skip(f"this machine cannot create a user namespace for uid {NOBODY}: {reason}")
        pytest.fail(f"the sandbox did not start as uid {NOBODY}: {reason}")
    report = json.loads(done.stdout.split("SANDBOX-REPORT ", 1)[1].splitlines()[0])
    assert report["uid"] == NOBODY  # bubblewrap maps the user to itself: no root inside
    assert report["hostname"] == "sandbox" and report["cwd"] == sandbox.SUBMISSION_DIR
    for attempt in ("read_solutions", "read_outside_file", "write_outside", "write_package", "network"):
        assert report[attempt] in ("FileNotFoundError", "PermissionError", "OSError", "ConnectionRefusedError"), \
            (attempt, report[attempt])
    assert report["allocate_3GiB"] == "MemoryError"  # the launcher's address-space limit holds
    # /submission is the sandbox's own size-limited file system in memory: nothing lands on the grader's disk
    assert report["write_submission"] == "succeeded" and list(work.iterdir()) == []
    assert report["submission_bytes"] == sandbox.Limits().scratch_bytes
    assert max(report["pids"]) < 10  # its own PID namespace: none of the machine's processes
    assert list(outside.iterdir()) == [secret] and Path(leo_tutorial.__file__).read_bytes() == before


def _leo_grade(argv: list[str], as_user: bool, **kwargs) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "leo_tutorial.cli", "grade", *argv, "--no-progress"]
    if as_user:
        return _as_user(command, cwd=str(REPO), **kwargs)
    return subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=str(REPO), **kwargs)


def _tiny_course(root: Path) -> tuple[Path, Path]:
    from leo_tutorial.course.build import build_students

    sol = write_solutions(root)
    build_students(sol, root / "nb")
    submit(root / "nb" / "02_more.ipynb", root / "subs" / "ann" / "02_more.ipynb",
           {"one": "def one():\n    return 1"})
    for path in root.rglob("*"):
        path.chmod(0o777 if path.is_dir() else 0o644)
    return sol, root / "subs"


def test_leo_grade_as_an_unprivileged_user(user_dir):
    """As an ordinary user: graded in the sandbox where it starts; refused with the reason where not."""
    who = _as_user([sys.executable, "-c", "import os; print(os.geteuid())"])
    if who.returncode != 0:
        pytest.skip(f"this Python does not run as uid {NOBODY}: {who.stderr.strip()[-300:]}")
    sol, subs = _tiny_course(user_dir)
    probe = _as_user([sys.executable, "-c", "from leo_tutorial.course import sandbox; import json; "
                      "print(json.dumps(sandbox.available()))"], cwd=str(REPO))
    ok, why = json.loads(probe.stdout.strip().splitlines()[-1])
    out = user_dir / "out" / "grades.csv"
    done = _leo_grade([str(subs), "--out", str(out), "--solutions", str(sol), "--timeout", "200"], as_user=True,
                      env={**os.environ, "HOME": str(user_dir), "TMPDIR": str(user_dir)})
    if ok:
        assert done.returncode == 0, done.stderr[-2000:]
        assert "ann: 1/6" in done.stdout
    else:
        assert why, "available() gives a reason when it says no"
        assert done.returncode == 3, (done.returncode, done.stderr[-2000:])
        assert f"leo grade: refused: cannot start the grading sandbox: {why}" in done.stderr
        assert "--unsafe-no-sandbox" in done.stderr and "Traceback" not in done.stderr
        assert not out.exists()


def test_leo_grade_refuses_without_bwrap(tmp_path):
    """No bwrap on PATH: `leo grade` grades nothing, writes no CSV and says what to install."""
    sol, subs = _tiny_course(tmp_path)
    out = tmp_path / "g.csv"
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    done = _leo_grade([str(subs), "--out", str(out), "--solutions", str(sol)], as_user=False,
                      env={**os.environ, "PATH": str(empty)})
    assert done.returncode == 3, done.stderr[-2000:]
    assert "leo grade: refused: cannot start the grading sandbox: bwrap is not installed" in done.stderr
    assert "apt-get install bubblewrap" in done.stderr and "--unsafe-no-sandbox" in done.stderr
    assert "Traceback" not in done.stderr and not out.exists()
