"""Running one prepared submission notebook in a sandboxed kernel, under the grader's time and memory budgets.

:func:`execute` starts the runner (``_runner.py``, run as a script) on the notebook, which
starts a fresh ``python3`` kernel (this interpreter's ipykernel) through the sandbox launcher
(:mod:`leo_tutorial.course.sandbox`), with ``LEO_CHECKS_STRICT=1`` so checks raise and
``LEO_QUICK=1`` unless the batch runs in full mode. The runner reports each cell's outcome,
then each probe's answer, as JSON lines on a private pipe (:func:`progress_entries` reads
them). The grader owns the wall-clock limit: past :attr:`RunSettings.notebook_timeout` the
runner's whole process group is killed, the sandbox with it, and then every process left of
the sandbox's own uid (:func:`wait_then_kill`, which the agent judge's player uses too).

:class:`RunSettings` holds every budget of one batch: per cell and per notebook, output kept
per cell, the sandbox's resource limits, and the time and memory of the grader's own reading
of a file (:mod:`leo_tutorial.course.reading`).
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import secrets
import signal
import subprocess
import tempfile
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

from leo_tutorial.course import sandbox, twin_stubs
from leo_tutorial.course.twin_stubs import TwinStub
from leo_tutorial.course.reading import READ_MEMORY_BYTES, READ_TIMEOUT

__all__ = ["TIMEOUT_ENAME", "Ended", "Run", "RunSettings", "execute", "first_line", "kill_group",
           "progress_entries", "start_session", "strip_ansi", "wait_then_kill"]

_RUNNER = Path(__file__).with_name("_runner.py")
TIMEOUT_ENAME = "LeoCellTimeout"  # written by _runner.py for an interrupted cell
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def first_line(text: object) -> str:
    """The first line of an error text: ANSI colours removed, other unprintable characters as spaces, 200 at most."""
    text = _ANSI.sub("", str(text or "")).strip()
    line = text.splitlines()[0] if text else ""
    return "".join(ch if ch.isprintable() else " " for ch in line)[:200]


def strip_ansi(text: object) -> str:
    """``text`` as a string without its ANSI colour codes (kernel tracebacks carry them)."""
    return _ANSI.sub("", str(text))


@dataclass(frozen=True)
class RunSettings:
    """The budgets every submission of one batch is read and run with (the JSON report's ``settings``).

    ``cell_timeout``: seconds for one cell before it is interrupted. ``notebook_timeout``:
    wall-clock seconds for the whole notebook, kernel start included, before the runner and
    its sandbox are killed. ``max_output_bytes``: output kept per cell. ``sandboxed``: run the
    kernel in the bubblewrap sandbox (False: resource limits only). ``limits``: the sandbox's
    resource limits. ``quick``: run with ``LEO_QUICK=1``. ``read_timeout`` and
    ``read_memory_bytes``: the time and memory of the grader's own reading of one file.
    """

    cell_timeout: float
    notebook_timeout: float
    max_output_bytes: int
    sandboxed: bool
    limits: sandbox.Limits
    quick: bool
    read_timeout: float = READ_TIMEOUT
    read_memory_bytes: int = READ_MEMORY_BYTES

    def report(self) -> dict:
        """These settings as plain JSON values (``limits`` as a dict)."""
        return dataclasses.asdict(self)


@dataclass
class Run:
    """What happened when one submission notebook was executed."""

    cells: dict[int, dict] = field(default_factory=dict)  # cell index -> last progress entry
    probes: dict[str, dict] = field(default_factory=dict)  # grade_id -> the probe's answer
    running: int | None = None  # index of the cell running when the run ended abnormally
    over_time: bool = False
    dead: bool = False
    failure: str = ""  # why the runner failed, when it did
    seconds: float = 0.0
    executed: Path | None = None
    left_alive: int = 0  # processes of the sandbox's uid still there after the run (killed)
    #: nothing of the sandbox is left: its PID namespace's init gone (and with it every process of the
    #: namespace), its cgroups removed, no process of its uid (where these apply; see :func:`execute`)
    sandbox_gone: bool = False
    cgroup_why: str = ""  # why the sandbox had no cgroup of its own, when it had none
    oom_kills: int = 0  # processes its cgroup's memory limit killed
    cgroup_left: str = ""  # cgroups that could not be removed


# --------------------------------------------------------------------------- start, wait, kill
@dataclass(frozen=True)
class Ended:
    """How a process started by :func:`start_session` ended (:func:`wait_then_kill`)."""

    returncode: int | None  # None when it ran over its time
    over_time: bool
    left_alive: int  # the most processes of the sandbox's uid found alive after it (all killed)


def kill_group(pid: int) -> None:
    """SIGKILL process group ``pid`` (a session leader we started); never 0, 1 or negative."""
    if pid <= 1:
        return
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:  # gone already, or not ours
        pass


def start_session(argv: list[str], **popen: Any) -> subprocess.Popen:
    """Start ``argv`` as the leader of a new session (so that :func:`wait_then_kill` can kill all it
    starts), stdin from /dev/null; ``popen``: the other :class:`subprocess.Popen` arguments."""
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, start_new_session=True, **popen)


def wait_then_kill(proc: subprocess.Popen, timeout: float, uid: int | None = None) -> Ended:
    """Wait at most ``timeout`` seconds for ``proc``, then SIGKILL what is left of its process group.

    With ``uid`` (a sandbox's own uid, when the grader is root) every process of that uid is
    killed as well, again and again for up to 5 seconds until none is left (a process that
    left the group, a daemon).
    """
    try:
        code = proc.wait(timeout=timeout)
        over = False
    except subprocess.TimeoutExpired:
        code, over = None, True
    kill_group(proc.pid)  # whatever of the group is left (a kernel dies with its runner)
    proc.wait()
    left = 0
    if uid is not None:
        deadline = time.monotonic() + 5
        while (alive := sandbox.kill_uid(uid)) and time.monotonic() < deadline:
            left = max(left, alive)
            time.sleep(0.05)
    return Ended(code, over, left)


def _watch_for_init(proc: subprocess.Popen, init: dict, every: float = 0.2) -> None:
    """Until ``proc`` ends, look among its descendants for a PID namespace's init; put it in ``init["init"]``."""
    while proc.poll() is None and "init" not in init:
        found = sandbox.namespace_init(proc.pid)
        if found is not None:
            init["init"] = found
            return
        time.sleep(every)


def _copy_capped(fd: int, path: Path, cap: int) -> None:
    """Read the pipe ``fd`` to its end; write its first ``cap`` bytes to ``path`` and drop the rest."""
    kept = 0
    with os.fdopen(fd, "rb", buffering=0) as src, open(path, "wb") as out:
        while chunk := src.read(1 << 16):
            part = chunk[: max(cap - kept, 0)]
            out.write(part)
            kept += len(part)


# --------------------------------------------------------------------------- the runner's reports
def _read_pipe(fd: int, lines: list[str], cap: int = 64 << 20) -> None:
    """Collect JSON lines from the runner's pipe until it closes (at most ``cap`` bytes kept)."""
    buf, kept = b"", 0
    with os.fdopen(fd, "rb", buffering=0) as fh:
        while chunk := fh.read(1 << 16):
            buf += chunk
            *done, buf = buf.split(b"\n")
            for line in done:
                kept += len(line)
                if kept <= cap:
                    lines.append(line.decode("utf-8", "replace"))


def progress_entries(lines: Iterable[str]) -> Iterator[dict]:
    """The runner's progress entries in ``lines`` (one JSON object per line, as the runner writes them).

    Anything that is not a JSON object with the expected fields (a cell ``index``, an integer or
    None, or a ``probe`` name) is skipped: junk, other JSON, nesting too deep to parse.
    """
    for line in lines:
        try:
            entry = json.loads(line)
        except (ValueError, RecursionError):
            continue
        if isinstance(entry, dict) and (isinstance(entry.get("index"), int) or entry.get("index") is None
                                        or isinstance(entry.get("probe"), str)):
            yield entry


def _take_entries(run: Run, lines: list[str]) -> None:
    """Fill ``run`` from the runner's progress entries."""
    for entry in progress_entries(lines):
        if "probe" in entry:
            run.probes[entry["probe"]] = entry
        elif entry.get("status") == "started":
            run.running = entry.get("index")
        elif entry.get("status") == "dead":
            run.dead, run.running = True, entry.get("index")
        elif entry.get("status") == "runner_error":
            run.failure = f"{entry.get('ename', '')}: {first_line(entry.get('evalue', ''))}"
            run.running = entry.get("index")
        elif entry.get("status") in ("ok", "error") and isinstance(entry.get("index"), int):
            run.cells[entry["index"]] = entry
            run.running = None


# --------------------------------------------------------------------------- one notebook
def execute(nb_path: Path, scratch: Path, settings: RunSettings, *, uid: int | None, probes: list[dict],
            twin_stub: TwinStub | None = None, real_twins: bool = True) -> Run:
    """Run the prepared notebook ``nb_path`` (then ``probes``) in a sandboxed kernel via ``_runner.py``.

    ``nb_path`` lies in ``scratch``, outside the sandbox's view (the kernel cannot change it);
    the runner is killed after ``settings.notebook_timeout``. ``uid``: the sandbox's own uid
    (None: the grader's, in a user namespace). ``probes``: the judges' probe cells
    (``{"key", "after", "code"}``), each run right after its graded cell ran cleanly.
    ``twin_stub``: the library with this notebook's twins stubbed, which the sandbox sees in
    place of the real package (the kernel alone gets the real source; see
    :mod:`leo_tutorial.course.twin_stubs`). Ignored without the sandbox. ``real_twins=False``:
    the kernel is not given their real source either (a plain ``ipykernel`` launch), so nothing in
    the sandbox has the twins' code (the second kernel of :mod:`leo_tutorial.course.twin_kernel`).

    When the run is over, the sandbox is ended whole: the runner's process group is killed, then
    the sandbox's PID namespace init (found while the run went on; the kernel then kills every
    process of the namespace, zombies and their threads included, before the init itself can be
    reaped), the processes of ``uid`` and of its cgroups; :attr:`Run.sandbox_gone` says whether
    all of that was confirmed.
    """
    work, runtime = scratch / "work", scratch / "runtime"
    ipc = _ipc_dir(scratch)
    for folder in (work, runtime):
        folder.mkdir()
    if uid is not None:
        for folder in (work, ipc):
            os.chown(folder, uid, uid)
    run = Run()
    cgroups, run.cgroup_why = sandbox.make_cgroup(f"leo-grade-{os.getpid()}-{secrets.token_hex(6)}", settings.limits)
    init: dict = {}
    try:
        _launch_and_wait(run, scratch, nb_path, cgroups, settings, uid, probes, ipc, twin_stub, real_twins, init)
    finally:
        gone = [sandbox.end_namespace(init["init"])] if init.get("init") else []
        run.oom_kills = sandbox.cgroup_oom_kills(cgroups)
        run.cgroup_left = sandbox.remove_cgroup(cgroups)
        if cgroups:
            gone.append(not run.cgroup_left)
        if uid is not None and settings.sandboxed:
            gone.append(sandbox.kill_uid(uid) == 0)
        run.sandbox_gone = bool(gone) and all(gone)
        if ipc.parent != scratch:
            sandbox.remove_tree(ipc)
        # the kernel's keys: gone however the runner ended (a runner killed at the time limit cleans up nothing)
        sandbox.remove_tree(runtime)
    return run


#: The kernel's connection file (its ZMQ keys), in the scratch folder's ``runtime/``: never in $TMPDIR,
#: where jupyter_client would put it, and where a runner killed at the time limit would leave it.
CONNECTION_FILE = "kernel.json"
#: Bytes of what the runner and the kernel print on their own stdout and stderr (not the notebook's
#: output, which comes over IOPub) that the grader keeps in ``runner.log``; the rest is read and
#: dropped. Both write into a pipe the grader reads: no file of the grader's is open in the sandbox.
RUNNER_LOG_CAP = 1 << 20


#: Longest path of the kernel's IPC sockets (``<ipc>/kernel-<port>``): a unix socket's path holds
#: at most 107 bytes, and a deep scratch folder (a test's tmp_path, a long TMPDIR) would pass that.
MAX_IPC_PATH = 100


def _ipc_dir(scratch: Path) -> Path:
    """A new folder for the kernel's sockets: ``scratch/ipc``, or a short one in /tmp when that path is too long
    (removed after the run)."""
    ipc = scratch / "ipc"
    if len(os.fsencode(str(ipc / "kernel-65535"))) > MAX_IPC_PATH:
        return Path(tempfile.mkdtemp(prefix="leo-ipc-", dir="/tmp"))
    ipc.mkdir()
    return ipc


def _write_sandbox_config(scratch: Path, cgroups: list[str], settings: RunSettings, uid: int | None,
                          ipc: Path, twin_stub: TwinStub | None, real_twins: bool = True) -> None:
    """``scratch/sandbox.json``: how the launcher starts the kernel (:func:`sandbox.launch`)."""
    sandboxed = settings.sandboxed
    stubbed = sandboxed and twin_stub is not None
    config = {
        "cgroups": cgroups,
        "sandbox": sandboxed, "work_dir": str(scratch / "work"),
        "ipc_dir": str(ipc) if sandboxed else None,
        "uid": uid if sandboxed else None, "binds": sandbox.sandbox_binds() if sandboxed else [],
        "env": sandbox.kernel_env({"LEO_CHECKS_STRICT": "1", "LEO_QUICK": "1" if settings.quick else "0"}),
        "limits": dataclasses.asdict(settings.limits),
        "command": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "chown_connection_file": uid if sandboxed else None,
    }
    if stubbed:  # the stubbed copy over the package's own path (bound last, so over the venv's too)
        config["binds"].append((str(twin_stub.package), str(twin_stub.replaces)))
        if real_twins:  # the kernel alone gets the real source, through a descriptor
            config["twin_sources"] = str(twin_stub.sources)
            config["command"] = [sys.executable, "-c", twin_stubs.KERNEL_BOOT, "-f", "{connection_file}"]
    (scratch / "sandbox.json").write_text(json.dumps(config), encoding="utf-8")


def _write_job(scratch: Path, nb_path: Path, settings: RunSettings, probes: list[dict], progress_fd: int,
               ipc: Path) -> None:
    """``scratch/job.json``: what the runner runs, and where it reports (``progress_fd``)."""
    job = {
        "notebook": str(nb_path),
        "workdir": str(scratch / "work"),
        "progress_fd": progress_fd,
        "executed": str(scratch / "executed.ipynb"),
        "cell_timeout": settings.cell_timeout,
        "max_output_bytes": settings.max_output_bytes,
        "kernel_name": "python3",
        "launcher_argv": sandbox.kernel_argv(scratch / "sandbox.json"),
        "ipc_path": str(ipc / "kernel") if settings.sandboxed else None,
        "probes": probes,
        "memory_bytes": settings.limits.memory_bytes,
        "connection_file": str(scratch / "runtime" / CONNECTION_FILE),
    }
    (scratch / "job.json").write_text(json.dumps(job), encoding="utf-8")


def _launch_and_wait(run: Run, scratch: Path, nb_path: Path, cgroups: list[str], settings: RunSettings,
                     uid: int | None, probes: list[dict], ipc: Path, twin_stub: TwinStub | None,
                     real_twins: bool, init: dict) -> None:
    """Start the runner on ``nb_path`` with the sandbox in ``cgroups``, wait, kill what is left; fill ``run``.

    ``init`` gets the sandbox's PID namespace init (``"init"``: pid and start time), looked for
    among the runner's descendants while it runs."""
    _write_sandbox_config(scratch, cgroups, settings, uid, ipc, twin_stub, real_twins)
    read_fd, write_fd = os.pipe()
    _write_job(scratch, nb_path, settings, probes, write_fd, ipc)
    env = dict(os.environ)
    env.update({"JUPYTER_RUNTIME_DIR": str(scratch / "runtime"), "JUPYTER_PLATFORM_DIRS": "1",
                "PYDEVD_DISABLE_FILE_VALIDATION": "1", "TMPDIR": str(scratch / "runtime")})
    lines: list[str] = []
    start = time.monotonic()
    log_read, log_write = os.pipe()  # what the runner prints, capped here: no file of the grader's is written by it
    try:
        proc = start_session([sys.executable, str(_RUNNER), str(scratch / "job.json")], cwd=scratch, env=env,
                             stdout=log_write, stderr=subprocess.STDOUT, pass_fds=(write_fd,))
    finally:
        os.close(write_fd)
        os.close(log_write)
    reader = threading.Thread(target=_read_pipe, args=(read_fd, lines), daemon=True)
    logger = threading.Thread(target=_copy_capped, args=(log_read, scratch / "runner.log", RUNNER_LOG_CAP), daemon=True)
    reader.start(), logger.start()
    if settings.sandboxed:
        threading.Thread(target=_watch_for_init, args=(proc, init), daemon=True).start()
    ended = wait_then_kill(proc, settings.notebook_timeout, uid)
    run.over_time, run.left_alive = ended.over_time, ended.left_alive
    reader.join(timeout=10)
    logger.join(timeout=10)
    run.seconds = time.monotonic() - start
    _take_entries(run, lines)
    if ended.returncode not in (0, None) and not run.failure:
        run.failure = f"runner exited with code {ended.returncode}"
        run.dead = True
    if (scratch / "executed.ipynb").is_file():
        run.executed = scratch / "executed.ipynb"
