"""The sandbox a graded kernel runs in: bubblewrap namespaces plus resource limits.

``leo grade`` runs every submission's kernel through :func:`kernel_argv`, so each kernel

* lives in its own mount, PID, network, IPC and UTS namespaces (bubblewrap, ``bwrap``, from
  Debian's ``bubblewrap`` package; no container daemon): it sees a fresh ``/proc`` with only
  its own processes, a private ``/tmp`` and ``/dev/shm``, no network, and of the file system
  only the Python installation, the virtual environment, the ``leo_tutorial`` package and the
  course's shipped results the given cells read (:data:`COURSE_RESULTS`; all read-only), a fresh, size-limited, in-memory ``/submission`` (read-write, its working
  folder; ``/tmp`` and ``/dev/shm`` the same), its kernel connection file (read-only) and the
  folder of its ZMQ IPC sockets. Other
  submissions, ``solutions/``, the grader's output folder and the rest of ``/etc`` are not
  there at all;
* runs as a user of its own: when the grader is root, the kernel drops to a per-submission
  uid (``uid``, no capabilities, ``no_new_privs``), so the process limit counts only that
  submission's processes and no file it writes belongs to anyone else; when the grader is
  not root, bubblewrap adds a user namespace and the kernel keeps the grader's uid outside;
* has hard limits (:class:`Limits`): address space, processes and threads, file size and
  CPU seconds (``setrlimit`` in :func:`launch`, before ``bwrap`` is executed, so every
  process in the sandbox inherits them), and, where the grader may make cgroups, a cgroup
  of its own that limits the memory and the number of processes of the whole sandbox
  (:func:`make_cgroup`);
* dies with its runner: :func:`launch` sets ``PR_SET_PDEATHSIG`` to SIGKILL before it
  executes ``bwrap``, and ``bwrap --die-with-parent`` does the same for the sandbox's init;
  when the PID namespace's init dies the kernel kills every process left in it, including
  ``setsid`` daemons and double forks.

:func:`available` says whether this machine can start the sandbox at all (it needs user
namespaces or root, and ``bwrap`` on PATH); ``leo grade`` refuses to grade without it unless
the instructor passes ``--unsafe-no-sandbox``.

This module is imported by the grader and executed as a script by the kernel launcher
(``python -I -S sandbox.py CONFIG.json CONNECTION_FILE``), so it uses the standard library only.
"""
from __future__ import annotations

import ctypes
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["Limits", "SandboxUnavailable", "available", "bwrap_argv", "bwrap_sizes_tmpfs", "cgroup_oom_kills",
           "cgroup_places", "end_namespace", "kernel_argv", "kernel_env", "kill_uid", "launch", "make_cgroup",
           "namespace_init", "remove_cgroup", "remove_tree", "sandbox_binds"]

#: Where the submission's scratch copy appears inside the sandbox (the kernel's working folder).
SUBMISSION_DIR = "/submission"
_CONNECTION_FILE = "/run/kernel.json"
#: The package the grader runs with (for an editable install, the source tree's ``leo_tutorial/``).
PACKAGE_DIR = Path(__file__).resolve().parents[1]
_ETC_KEEP = ("ld.so.cache", "alternatives", "fonts", "localtime", "mime.types")
#: The folders of the course's shipped ``results/`` (beside the package) that the given cells read --
#: notebook 04 the abstractors, 07 the recorded runs, sweeps and the shipped checkpoint, 09 the runs,
#: abstractors and the authors' curves -- bound read-only into every sandbox, at the path the package
#: finds them (``Path(leo_tutorial.__file__).resolve().parents[1] / "results"``). Nothing else of the
#: repository is there.
COURSE_RESULTS = ("abstractors", "authors", "checkpoints", "runs", "sweeps")


class SandboxUnavailable(RuntimeError):
    """The sandbox cannot start on this machine (no bwrap, or no user namespaces)."""


@dataclass(frozen=True)
class Limits:
    """Resource limits for one sandboxed kernel and everything it starts.

    ``memory_bytes``: address space per process (RLIMIT_AS; torch and escnn need about
    3 GiB of it just to import, so keep it >= 4 GiB). ``processes``: processes *and threads*
    of the sandbox's uid (RLIMIT_NPROC; enforced only when the grader is root and the kernel
    runs as a uid of its own). ``file_bytes``: largest file it may write (RLIMIT_FSIZE).
    ``cpu_seconds``: CPU time per process (RLIMIT_CPU).

    For the sandbox as a whole: ``sandbox_memory_bytes``, the memory (RAM, and the
    sandbox's in-memory file systems) of all its processes together, and ``processes`` for
    them all too -- a cgroup of its own (:func:`make_cgroup`), where the grader may make one
    (as root; the report says when it could not); ``scratch_bytes``, the size of each of the
    sandbox's writable file systems (``/submission``, ``/tmp``, ``/dev/shm``: memory-backed,
    so nothing a submission writes reaches the grader's disk).
    """

    memory_bytes: int = 6 << 30
    processes: int = 512
    file_bytes: int = 1 << 30
    cpu_seconds: int = 3600
    sandbox_memory_bytes: int = 8 << 30
    scratch_bytes: int = 2 << 30

    def validate(self) -> "Limits":
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"Limits.{name}={value!r}: must be a whole number >= 1")
        if self.memory_bytes < 1 << 30:
            raise ValueError(f"Limits.memory_bytes={self.memory_bytes!r}: below 1 GiB no Python kernel starts; "
                             "pass at least 4 GiB (torch alone reserves about 3 GiB of address space)")
        if self.sandbox_memory_bytes < 512 << 20:
            raise ValueError(f"Limits.sandbox_memory_bytes={self.sandbox_memory_bytes!r}: below 512 MiB a kernel "
                             "with numpy barely starts; pass at least 4 GiB for the course's notebooks")
        if self.scratch_bytes < 16 << 20:
            raise ValueError(f"Limits.scratch_bytes={self.scratch_bytes!r}: pass at least 16 MiB "
                             "(a notebook 09 run folder takes about 40 MB)")
        return self


def sandbox_binds(python_prefixes: list[str] | None = None, package_dir: str | None = None) -> list[tuple[str, str]]:
    """The read-only paths a kernel needs: ``/usr``, the Python installation, the venv, the package
    and the course's shipped results (:data:`COURSE_RESULTS`).

    ``python_prefixes`` default to this interpreter's ``sys.base_prefix`` and ``sys.prefix``;
    ``package_dir`` to the folder of the ``leo_tutorial`` package being graded with (for an
    editable install that is the source tree's ``leo_tutorial/``, *not* the repository: the
    solutions next to it stay invisible).
    """
    prefixes = python_prefixes or [sys.base_prefix, sys.prefix]
    package = package_dir or str(PACKAGE_DIR)
    binds: list[tuple[str, str]] = [("/usr", "/usr")]
    for path in [*prefixes, package]:
        real = os.path.realpath(path)
        if not any(real == dst or real.startswith(dst.rstrip("/") + "/") for _, dst in binds):
            binds.append((real, real))
    for name in _ETC_KEEP:
        if os.path.exists(f"/etc/{name}"):
            binds.append((f"/etc/{name}", f"/etc/{name}"))
    results = os.path.join(os.path.dirname(os.path.realpath(package)), "results")
    for name in COURSE_RESULTS:
        folder = os.path.join(results, name)
        if os.path.isdir(folder) and not os.path.islink(folder):
            binds.append((folder, folder))
    return binds


def _parents(path: str) -> list[str]:
    parts = path.strip("/").split("/")
    return ["/" + "/".join(parts[:i]) for i in range(1, len(parts))]


_SIZES: dict[str, bool] = {}


def bwrap_sizes_tmpfs(bwrap: str) -> bool:
    """Whether this ``bwrap`` has ``--size`` and ``--perms`` for ``--tmpfs`` (bubblewrap >= 0.5)."""
    if bwrap not in _SIZES:
        try:
            done = subprocess.run([bwrap, "--help"], capture_output=True, text=True, timeout=30,
                                  stdin=subprocess.DEVNULL)
            _SIZES[bwrap] = "--size" in done.stdout + done.stderr
        except (OSError, subprocess.TimeoutExpired):
            _SIZES[bwrap] = False
    return _SIZES[bwrap]


def bwrap_argv(*, work_dir: str, ipc_dir: str | None, connection_file: str | None, uid: int | None,
               binds: list[tuple[str, str]], env: dict[str, str], command: list[str],
               scratch_bytes: int = Limits.scratch_bytes) -> list[str]:
    """The ``bwrap`` command line that runs ``command`` in the sandbox described above.

    ``/submission`` (the kernel's working folder), ``/tmp`` and ``/dev/shm`` are fresh
    in-memory file systems of ``scratch_bytes`` each; ``work_dir`` (on the grader's disk) is
    only where the sandbox is started from. With a bubblewrap older than 0.5 (no ``--size``)
    ``work_dir`` is bound as ``/submission`` instead and the in-memory ones have no size limit.
    """
    bwrap = shutil.which("bwrap") or "bwrap"
    argv = [bwrap, "--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts", "--unshare-cgroup-try",
            "--die-with-parent", "--new-session", "--hostname", "sandbox", "--clearenv",
            "--proc", "/proc", "--dev", "/dev", "--tmpfs", "/run"]
    sized = bwrap_sizes_tmpfs(bwrap)
    for folder in ("/dev/shm", "/tmp", SUBMISSION_DIR) if sized else ("/dev/shm", "/tmp"):
        # size-limited, in memory (counted in the cgroup); bwrap < 0.5 knows neither --perms nor --size
        argv += ["--perms", "1777", "--size", str(int(scratch_bytes)), "--tmpfs", folder] if sized \
            else ["--tmpfs", folder]
    if uid is None:
        argv.insert(1, "--unshare-user")
    for link in ("bin", "lib", "lib64", "sbin"):
        if os.path.islink(f"/{link}"):
            argv += ["--symlink", os.readlink(f"/{link}"), f"/{link}"]
    made = {"/", "/tmp", "/run", "/dev", "/proc", SUBMISSION_DIR}
    mounts = [(src, dst, "--ro-bind") for src, dst in binds]
    if not sized:  # the old layout: the scratch folder on the grader's disk
        mounts.append((work_dir, SUBMISSION_DIR, "--bind"))
    if ipc_dir:
        mounts.append((ipc_dir, ipc_dir, "--bind"))
    if connection_file:
        mounts.append((connection_file, _CONNECTION_FILE, "--ro-bind"))
    for src, dst, how in mounts:
        for parent in _parents(dst):
            if parent not in made:
                made.add(parent)
                argv += ["--perms", "0755", "--dir", parent]
        argv += [how, src, dst]
        made.add(dst)
    for key, value in env.items():
        argv += ["--setenv", key, value]
    argv += ["--chdir", SUBMISSION_DIR]
    if uid is not None:
        # bwrap runs as root (no user namespace): keep only what setpriv needs to drop to ``uid``.
        argv += ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID", "--",
                 shutil.which("setpriv") or "/usr/bin/setpriv", f"--reuid={uid}", f"--regid={uid}",
                 "--clear-groups", "--inh-caps=-all", "--bounding-set=-all", "--no-new-privs"]
    else:
        argv += ["--"]
    return argv + command


def kernel_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The kernel's whole environment inside the sandbox (nothing of the grader's leaks in)."""
    env = {
        "PATH": f"{os.path.dirname(sys.executable)}:/usr/local/bin:/usr/bin:/bin",
        "HOME": "/tmp", "USER": "student", "LOGNAME": "student", "LANG": "C.UTF-8",
        "MPLBACKEND": "Agg", "MPLCONFIGDIR": "/tmp/matplotlib", "IPYTHONDIR": "/tmp/ipython",
        "JUPYTER_PLATFORM_DIRS": "1", "JUPYTER_RUNTIME_DIR": "/tmp/jupyter-runtime",
        "PYDEVD_DISABLE_FILE_VALIDATION": "1", "PYTHONDONTWRITEBYTECODE": "1",
        "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
    }
    env.update(extra or {})
    return env


def _set_limits(limits: Limits) -> None:
    for which, value in ((resource.RLIMIT_AS, limits.memory_bytes), (resource.RLIMIT_NPROC, limits.processes),
                         (resource.RLIMIT_FSIZE, limits.file_bytes), (resource.RLIMIT_CPU, limits.cpu_seconds),
                         (resource.RLIMIT_CORE, 0)):
        resource.setrlimit(which, (value, value))


def _die_with_parent() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(1, signal.SIGKILL, 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")


def launch(config: dict, connection_file: str | None) -> None:
    """Become the sandboxed kernel: limits, death-with-parent, then ``exec bwrap`` (never returns).

    ``config`` (written by the runner): ``work_dir``, ``ipc_dir``, ``uid`` (or None), ``binds``,
    ``env``, ``limits``, ``command`` (the kernel command, ``{connection_file}`` replaced by the
    file's path inside the sandbox) and ``sandbox`` (False: limits only, no namespaces -- the
    instructor's ``--unsafe-no-sandbox``).
    """
    _die_with_parent()
    for folder in config.get("cgroups") or []:  # every process the sandbox starts stays in them
        with open(os.path.join(folder, "cgroup.procs"), "w", encoding="ascii") as fh:
            fh.write(str(os.getpid()))
    owner = config.get("chown_connection_file")
    if owner is not None and connection_file:
        os.chown(connection_file, owner, owner)  # the kernel drops to this uid and must read its keys
    limits = Limits(**config["limits"])
    _set_limits(limits)
    if config["sandbox"] and config.get("twin_sources"):
        # the real source of the stubbed modules, for the kernel's eyes only: an open descriptor
        # it reads and closes before any cell runs (the file itself is outside the sandbox)
        fd = os.open(config["twin_sources"], os.O_RDONLY)
        os.set_inheritable(fd, True)
        config["env"] = {**config["env"], "LEO_TWIN_FD": str(fd)}
    inside = _CONNECTION_FILE if config["sandbox"] else (connection_file or "")
    command = [part.replace("{connection_file}", inside) for part in config["command"]]
    if not config["sandbox"]:
        os.chdir(config["work_dir"])
        os.execve(command[0], command, {**config["env"], "PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    argv = bwrap_argv(work_dir=config["work_dir"], ipc_dir=config["ipc_dir"], connection_file=connection_file,
                      uid=config["uid"], binds=[tuple(b) for b in config["binds"]], env=config["env"],
                      command=command, scratch_bytes=limits.scratch_bytes)
    os.execv(argv[0], argv)


def kernel_argv(config_path: str | Path) -> list[str]:
    """The kernel command jupyter_client starts: this file as a script, then ``bwrap``."""
    return [sys.executable, "-I", "-S", str(Path(__file__).resolve()), str(config_path), "{connection_file}"]


def available(timeout: float = 30.0) -> tuple[bool, str]:
    """(True, "") when a sandbox starts here; else (False, why), naming what to install or allow."""
    if shutil.which("bwrap") is None:
        return False, "bwrap is not installed (Debian/Ubuntu: apt-get install bubblewrap; scripts/setup.sh does it)"
    uid = 65533 if os.geteuid() == 0 else None
    probe = Path(os.environ.get("TMPDIR", "/tmp"))
    argv = bwrap_argv(work_dir=str(probe), ipc_dir=None, connection_file=None, uid=uid,
                      binds=sandbox_binds(), env=kernel_env(), command=[sys.executable, "-I", "-S", "-c", "pass"])
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"bwrap did not run: {exc}"
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip()[-300:]
        if "execvp" in tail:  # the namespaces were made; the interpreter is not in them
            return False, (f"bwrap started but cannot run this Python inside the sandbox ({tail}): its "
                           f"installation ({os.path.realpath(sys.executable)}) must be readable by the user "
                           "who grades (a venv whose Python lives in another user's home is not)")
        return False, (f"bwrap failed (exit {done.returncode}: {tail}); it needs user namespaces "
                       "(sysctl kernel.unprivileged_userns_clone=1 / user.max_user_namespaces > 0) or root")
    return True, ""


# --------------------------------------------------------------------------- one cgroup per sandbox
def cgroup_places() -> dict[str, str]:
    """Where this process's cgroups are: ``{"memory": dir, "pids": dir}`` (v1) or ``{"unified": dir}`` (v2).

    Read from ``/proc/self/mountinfo`` and ``/proc/self/cgroup``; ``{}`` when they cannot be read.
    :func:`make_cgroup` makes a sandbox's cgroups in these folders.
    """
    mounts: dict[str, str] = {}
    try:
        with open("/proc/self/mountinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                left, _, right = line.partition(" - ")
                fields, rest = left.split(), right.split()
                if len(fields) < 5 or len(rest) < 3:
                    continue
                if rest[0] == "cgroup2":
                    mounts.setdefault("unified", fields[4])
                elif rest[0] == "cgroup":
                    for controller in ("memory", "pids"):
                        if controller in rest[2].split(","):
                            mounts.setdefault(controller, fields[4])
        with open("/proc/self/cgroup", encoding="utf-8", errors="replace") as fh:
            mine = [line.rstrip("\n").split(":", 2) for line in fh]
    except OSError:
        return {}
    places = {}
    for parts in mine:
        if len(parts) != 3:
            continue
        hierarchy, controllers, path = parts
        for controller in controllers.split(",") if controllers else []:
            if controller in ("memory", "pids") and controller in mounts:
                places[controller] = os.path.join(mounts[controller], path.lstrip("/"))
        if hierarchy == "0" and not controllers and "unified" in mounts:
            places["unified"] = os.path.join(mounts["unified"], path.lstrip("/"))
    if "memory" in places:  # v1: the memory controller is there, use v1 (pids where it is mounted)
        places.pop("unified", None)
    return places


def _write(folder: str, name: str, value) -> None:
    with open(os.path.join(folder, name), "w", encoding="ascii") as fh:
        fh.write(str(value))


def make_cgroup(name: str, limits: Limits) -> tuple[list[str], str]:
    """Make the cgroup(s) of one sandbox: (folders, "") or ([], why not).

    Under this process's own cgroup: with cgroup v1, one in the ``memory`` hierarchy
    (``memory.limit_in_bytes`` = ``limits.sandbox_memory_bytes``, swap included where the
    kernel counts it) and one in ``pids`` (``pids.max`` = ``limits.processes``); with v2, one
    (``memory.max``, ``memory.swap.max`` = 0, ``pids.max``) where this cgroup delegates the
    memory controller. :func:`launch` moves the sandbox into them before anything of the
    submission runs; :func:`remove_cgroup` kills what is left and removes them.
    """
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"make_cgroup(name={name!r}): give a plain folder name")
    places = cgroup_places()
    made: list[str] = []
    try:
        if "memory" in places:
            made.append(os.path.join(places["memory"], name))
            os.mkdir(made[-1])
            _write(made[-1], "memory.limit_in_bytes", limits.sandbox_memory_bytes)
            try:
                _write(made[-1], "memory.memsw.limit_in_bytes", limits.sandbox_memory_bytes)
            except OSError:
                pass  # no swap accounting here: the limit is on RAM alone
            if "pids" in places:
                made.append(os.path.join(places["pids"], name))
                os.mkdir(made[-1])
                _write(made[-1], "pids.max", limits.processes)
        elif "unified" in places:
            with open(os.path.join(places["unified"], "cgroup.subtree_control"), encoding="ascii") as fh:
                delegated = fh.read().split()
            if "memory" not in delegated:
                return [], f"cgroup v2 at {places['unified']} does not delegate the memory controller"
            made.append(os.path.join(places["unified"], name))
            os.mkdir(made[-1])
            _write(made[-1], "memory.max", limits.sandbox_memory_bytes)
            try:
                _write(made[-1], "memory.swap.max", 0)
            except OSError:
                pass
            if "pids" in delegated:
                _write(made[-1], "pids.max", limits.processes)
        else:
            return [], "no cgroup hierarchy with the memory controller is mounted"
    except OSError as exc:
        remove_cgroup(made)
        return [], f"cannot make a cgroup here ({type(exc).__name__}: {exc.strerror or exc})"
    return made, ""


def cgroup_oom_kills(folders: list[str]) -> int:
    """How many processes the kernel killed in these cgroups for going over their memory limit."""
    kills = 0
    for folder in folders:
        for name in ("memory.events", "memory.oom_control"):
            try:
                with open(os.path.join(folder, name), encoding="ascii") as fh:
                    for line in fh:
                        key, _, value = line.partition(" ")
                        if key == "oom_kill" and value.strip().isdigit():
                            kills += int(value)
            except OSError:
                continue
    return kills


def remove_cgroup(folders: list[str], timeout: float = 10.0) -> str:
    """SIGKILL every process left in ``folders`` (cgroups made by :func:`make_cgroup`), remove them; "" or why not."""
    left = []
    for folder in reversed(folders):
        deadline = time.monotonic() + timeout
        while os.path.isdir(folder):
            try:
                with open(os.path.join(folder, "cgroup.procs"), encoding="ascii") as fh:
                    pids = [int(p) for p in fh.read().split() if p.isdigit()]
            except OSError:
                pids = []
            for pid in pids:
                if pid > 1 and pid != os.getpid():
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except OSError:
                        pass
            try:
                os.rmdir(folder)
            except OSError as exc:
                if time.monotonic() > deadline:
                    left.append(f"{folder} ({exc.strerror})")
                    break
                time.sleep(0.05)
    return "; ".join(left)


def kill_uid(uid: int) -> int:
    """SIGKILL every process of ``uid`` (a sandbox's own uid; never 0); return how many were signalled."""
    if uid is None or uid <= 0:
        return 0
    killed = 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            status = (entry / "status").read_text()
        except OSError:
            continue
        line = next((ln for ln in status.splitlines() if ln.startswith("Uid:")), "")
        if line and int(line.split()[1]) == uid:
            try:
                os.kill(int(entry.name), signal.SIGKILL)
                killed += 1
            except OSError:
                pass
    return killed


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent pid, start time) of process ``pid`` from /proc; None when there is none."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return fields[0], int(fields[1]), int(fields[19])
    except (OSError, IndexError, ValueError):
        return None


def namespace_init(ancestor: int) -> tuple[int, int] | None:
    """(pid, start time) of the init of a PID namespace among the descendants of ``ancestor``; None if none.

    The init is the process whose ``NSpid`` (in ``/proc/PID/status``) ends in 1 in a namespace
    below this one: the sandbox's, for a runner (bwrap's ``--unshare-pid``).
    """
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := _stat(int(entry))) is not None:
            children.setdefault(st[1], []).append(int(entry))
    todo = list(children.get(ancestor, []))
    while todo:
        pid = todo.pop()
        try:
            with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as fh:
                nspid = next((line.split()[1:] for line in fh if line.startswith("NSpid:")), [])
        except OSError:
            nspid = []
        st = _stat(pid)
        if len(nspid) > 1 and nspid[-1] == "1" and st is not None:
            return pid, st[2]
        todo += children.get(pid, [])
    return None


def end_namespace(init: tuple[int, int], timeout: float = 10.0) -> bool:
    """SIGKILL a PID namespace's ``init`` ((pid, start time), :func:`namespace_init`); True once it is gone.

    When a namespace's init dies, the kernel kills every process left in it (a zombie whose
    threads live on included) and lets the init be reaped only after all of them are: so once the
    init is gone or a zombie, nothing of the namespace is left. False if that did not happen
    within ``timeout`` seconds.
    """
    pid, start = init
    deadline = time.monotonic() + timeout
    while True:
        st = _stat(pid)
        if st is None or st[2] != start or st[0] in ("Z", "X"):
            return True
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)


def remove_tree(path: Path) -> str:
    """Remove the folder ``path`` and everything in it, however deep or locked; "" when gone, else why not.

    A submission can leave a tree thousands of folders deep, folders without permissions
    and files it keeps writing until its processes are killed (they are, before this runs).
    Python's ``shutil.rmtree`` recurses once per level and gives up on the first error, so
    this first makes every folder writable and searchable, then lets GNU ``rm -rf
    --one-file-system`` (which walks any depth without recursion) remove the tree, and
    checks that it is gone.
    """
    path = Path(path)
    if not os.path.lexists(path):
        return ""
    try:
        subprocess.run(["chmod", "-R", "u+rwx", "--", str(path)], stdin=subprocess.DEVNULL,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300, check=False)
        done = subprocess.run(["rm", "-rf", "--one-file-system", "--", str(path)], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=600, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"rm failed: {type(exc).__name__}"
    if os.path.lexists(path):
        err = done.stderr.decode("utf-8", "replace").strip().splitlines()
        return (err[0][:300] if err else "") or f"rm exited {done.returncode}"
    return ""



if __name__ == "__main__":  # the kernel launcher: python -I -S sandbox.py CONFIG.json CONNECTION_FILE
    with open(sys.argv[1], encoding="utf-8") as fh:
        launch(json.load(fh), sys.argv[2] if len(sys.argv) > 2 else None)
