"""Grader-side reading of one submission, in a child process with a time and a memory budget.

Everything ``leo grade`` does with a submission's bytes outside the sandbox -- parse the JSON,
put the check cells back (:func:`prepare`), the static twin check
(:func:`leo_tutorial.course.twins.library_uses`), the fingerprint of its answer cells for copy
detection (:func:`answers_digest`) -- runs here, never in the grader process. Each grading
thread keeps one *reading server* (this file run as a script, ``python -I reading.py``: the
standard library, nbformat and IPython's input transformer, not the heavy ``leo_tutorial``
package; :func:`server`), which forks a fresh child per submission. The child runs under ``RLIMIT_AS``
(``memory_bytes`` above what it already maps) and ``RLIMIT_CPU``; the server kills it at
``timeout`` seconds of wall clock. The child writes the prepared notebook where the runner
reads it and answers with a small JSON object (each check cell's index, the twin check's
findings, the digest) or why it failed. So a notebook nested 100,000 deep, a cell that makes a
parser take hours, or a file that expands to gigabytes in memory costs its own notebook its
points ("unreadable notebook (...)"), and nothing else. A server that stops answering is
killed and replaced.

:func:`inspect_submission` is the grader's side; it never raises for anything the file holds.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import resource
import select
import signal
import stat
import subprocess
import sys
import threading
import time
from collections import namedtuple
from typing import Any, Iterable

import nbformat
from nbformat import NotebookNode

if __package__:
    from leo_tutorial.course import twins as twins_mod
else:  # run as the reading server script: twins.py next to this file, without the heavy package
    import importlib.util

    _spec = importlib.util.spec_from_file_location("_leo_twins", os.path.join(os.path.dirname(__file__), "twins.py"))
    twins_mod = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(twins_mod)

__all__ = ["MAX_NOTEBOOK_BYTES", "READ_MEMORY_BYTES", "READ_TIMEOUT", "answers_digest", "inspect_submission",
           "prepare", "read_submission", "server", "shutdown"]

MAX_NOTEBOOK_BYTES = 50 << 20
#: Memory (address space) one reading may add to the child it runs in.
READ_MEMORY_BYTES = 2 << 30
#: Seconds (wall clock) one reading may take.
READ_TIMEOUT = 60.0
_MAX_ANSWER_BYTES = 1 << 20  # the child's JSON answer; it holds no notebook content beyond short reasons

#: What :func:`prepare` needs of an exercise (:class:`leo_tutorial.course.score.Exercise` has the same fields).
ExerciseSpec = namedtuple("ExerciseSpec", "notebook grade_id points source")


def _clean_strings(node):
    """``node`` with every lone surrogate in its strings replaced, so it can be written as UTF-8."""
    if isinstance(node, str):
        try:
            node.encode("utf-8")
            return node
        except UnicodeEncodeError:
            return node.encode("utf-8", "replace").decode("utf-8")
    if isinstance(node, dict):
        for key in list(node):
            node[key] = _clean_strings(node[key])
        return node
    if isinstance(node, list):
        return [_clean_strings(v) for v in node]
    return node


def read_submission(path: str | os.PathLike) -> NotebookNode:
    """The notebook at ``path``, read without following links, size-capped; ValueError without its content."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError("not a regular file")
        if st.st_size > MAX_NOTEBOOK_BYTES:
            raise ValueError(f"larger than {MAX_NOTEBOOK_BYTES >> 20} MB")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(MAX_NOTEBOOK_BYTES + 1)
    finally:
        os.close(fd)
    if len(data) > MAX_NOTEBOOK_BYTES:
        raise ValueError(f"larger than {MAX_NOTEBOOK_BYTES >> 20} MB")
    try:
        raw = json.loads(data.decode("utf-8", errors="replace"))
    except RecursionError:
        raise ValueError("nested too deeply") from None
    except ValueError:
        raise ValueError("not valid JSON") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("cells"), list):
        raise ValueError("not a notebook (no cell list)")
    try:
        return nbformat.reads(json.dumps(_clean_strings(raw)), as_version=4)
    except RecursionError:
        raise ValueError("nested too deeply") from None
    except Exception as exc:  # noqa: BLE001 - the message could quote the file; keep only its kind
        raise ValueError(f"not a valid notebook ({type(exc).__name__})") from None


def prepare(path: str | os.PathLike, exercises: Iterable[Any]) -> tuple[NotebookNode, dict[str, int]]:
    """The submission with graded cells overwritten from the solutions; grade_id -> cell index."""
    nb = read_submission(path)
    by_id = {e.grade_id: e for e in exercises}
    where: dict[str, int] = {}
    cells = []
    for cell in nb.cells:
        if not isinstance(cell, dict) or cell.get("cell_type") not in ("code", "markdown", "raw"):
            continue
        cell.setdefault("metadata", {})
        if not isinstance(cell.get("source"), str):
            cell["source"] = "".join(cell["source"]) if isinstance(cell.get("source"), list) else ""
        meta = cell["metadata"].get("nbgrader") if isinstance(cell["metadata"], dict) else None
        gid = meta.get("grade_id") if isinstance(meta, dict) else None
        gid = gid if isinstance(gid, str) else None
        if cell.get("cell_type") == "code":
            cell.outputs, cell.execution_count = [], None
        if gid in by_id and gid not in where and cell.get("cell_type") == "code":
            ex = by_id[gid]
            cell.source = ex.source
            cell.metadata["nbgrader"] = {
                "grade": True, "grade_id": gid, "locked": True, "points": ex.points,
                "schema_version": 3, "solution": False,
            }
            where[gid] = len(cells)
        elif gid in by_id and gid in where:
            cell.metadata.pop("nbgrader", None)  # a student's copy of a check cell: not graded
        cells.append(cell)
    nb.cells = cells
    nb.metadata["kernelspec"] = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}
    return nb, where


def answers_digest(nb: NotebookNode) -> str | None:
    """SHA-256 of the notebook's answer cells (nbgrader ``solution: true``); None when none was answered."""
    answers = []
    for cell in nb.cells:
        meta = cell.get("metadata", {}) if isinstance(cell, dict) else {}
        grader = meta.get("nbgrader") if isinstance(meta, dict) else None
        if isinstance(grader, dict) and grader.get("solution") and isinstance(cell.get("source"), str):
            answers.append(cell["source"])
    if not answers or all("raise NotImplementedError" in a for a in answers):
        return None
    return hashlib.sha256("\0".join(answers).encode("utf-8", "replace")).hexdigest()


def _read(request: dict) -> dict:
    """Read, prepare and check one submission; write the prepared notebook to ``request["out"]``."""
    exercises = [ExerciseSpec(*e) for e in request["exercises"]]
    # the digest is of the file as submitted: prepare() rewrites the check cells, not the answers
    nb, where = prepare(request["path"], exercises)
    twin_uses: dict[str, str] = {}
    statics = request.get("twins")
    if statics and statics[0]:
        graded = set(where.values())
        cells = [c.source for k, c in enumerate(nb.cells) if c.get("cell_type") == "code" and k not in graded]
        twin_uses = twins_mod.library_uses(cells, statics[1], statics[0], statics[2])
    digest = answers_digest(nb)
    if request.get("out"):
        nbformat.write(nb, request["out"])
    return {"where": where, "twin_uses": twin_uses, "digest": digest}


def _vm_size() -> int:
    with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _child(request: dict, fd: int) -> None:
    """The forked child: limits first, then :func:`_read`; one JSON answer written to ``fd``."""
    memory_bytes, timeout = int(request["memory_bytes"]), float(request["timeout"])
    limit = _vm_size() + memory_bytes
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    resource.setrlimit(resource.RLIMIT_CPU, (math.ceil(timeout), math.ceil(timeout) + 1))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    try:
        answer = {"ok": _read(request)}
    except ValueError as exc:
        answer = {"error": str(exc)[:200]}
    except (RecursionError, SyntaxError):
        answer = {"error": "nested too deeply"}
    except MemoryError:
        answer = {"error": f"needs more than the grader's {memory_bytes >> 20} MB to read"}
    except OSError as exc:
        answer = {"error": f"cannot be read ({type(exc).__name__})"}
    except Exception as exc:  # noqa: BLE001 - the message could quote the file; keep only its kind
        answer = {"error": f"{type(exc).__name__} while reading"}
    view = memoryview(json.dumps(answer).encode("utf-8", "replace")[:_MAX_ANSWER_BYTES + 1])
    while view:
        view = view[os.write(fd, view):]


def _serve_one(request: dict) -> dict:
    """Fork a child for ``request``, wait for its answer at most ``request["timeout"]`` s, kill it."""
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the server is single-threaded, so forking it is safe
        code = 0
        try:
            os.close(read_fd)
            _child(request, write_fd)
        except BaseException:  # noqa: BLE001 - out of memory while answering, say: the parent sees no answer
            code = 3
        finally:
            os._exit(code)
    os.close(write_fd)
    deadline = time.monotonic() + float(request["timeout"])
    data, over = b"", ""
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                over = f"the grader's reading ran over {float(request['timeout']):g} s"
                break
            if not select.select([read_fd], [], [], left)[0]:
                continue
            chunk = os.read(read_fd, 1 << 16)
            if not chunk:
                break
            data += chunk
            if len(data) > _MAX_ANSWER_BYTES:
                over = "the grader's reading gave too long an answer"
                break
    finally:
        os.close(read_fd)
        if over:
            os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
    if over:
        return {"error": over}
    try:
        answer = json.loads(data)
    except ValueError:
        answer = None
    if not isinstance(answer, dict) or not (isinstance(answer.get("ok"), dict) or isinstance(answer.get("error"), str)):
        how = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit {os.waitstatus_to_exitcode(status)}"
        return {"error": f"the grader's reading stopped ({how}: over its time or memory budget)"}
    return answer


def _serve() -> None:
    """The reading server: one JSON request per line on stdin, one JSON answer per line on stdout."""
    from IPython.core.inputtransformer2 import TransformerManager  # noqa: F401 - imported once, for every child

    out = sys.stdout.buffer
    for line in sys.stdin.buffer:
        try:
            request = json.loads(line)
            request["twins"] = None if request.get("twins") is None else \
                (request["twins"][0], set(request["twins"][1]), request["twins"][2])
            answer = _serve_one(request)
        except Exception as exc:  # noqa: BLE001 - a broken request is the grader's bug; say so, keep serving
            answer = {"error": f"grader error in the reading ({type(exc).__name__})"}
        out.write(json.dumps(answer).encode("utf-8") + b"\n")
        out.flush()


# --------------------------------------------------------------------------- the grader's side
_servers_lock = threading.Lock()
_servers: list[subprocess.Popen] = []
_local = threading.local()
_SERVER_START = 120.0  # seconds a fresh server may take to import nbformat and IPython on a busy machine


def server() -> subprocess.Popen:
    """This thread's reading server, the long-lived ``python -I reading.py`` process that forks one
    child per reading (started on first use, and again when the last one died or was killed)."""
    proc = getattr(_local, "server", None)
    if proc is None or proc.poll() is not None:
        proc = subprocess.Popen([sys.executable, "-I", os.path.abspath(__file__)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True)
        proc.fresh = True
        _local.server = proc
        with _servers_lock:
            _servers.append(proc)
    return proc


def _stop(proc: subprocess.Popen) -> None:
    for stream in (proc.stdin, proc.stdout):
        try:
            stream.close()
        except OSError:
            pass
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def shutdown() -> None:
    """Stop every reading server this process started (``grade`` calls it when the batch is done)."""
    with _servers_lock:
        servers, _servers[:] = list(_servers), []
    for proc in servers:
        _stop(proc)


def _positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a number > 0")


def inspect_submission(path: str | os.PathLike, exercises: Iterable[Any], out: str | os.PathLike | None,
                       twins: tuple[dict, set, dict] | None = None, *, timeout: float = READ_TIMEOUT,
                       memory_bytes: int = READ_MEMORY_BYTES) -> dict:
    """Read ``path`` in a child process; ``{"where", "twin_uses", "digest"}`` or ``{"error": why}``.

    ``exercises``: the notebook's :class:`Exercise` list (anything with ``notebook``,
    ``grade_id``, ``points``, ``source``). ``out``: where the prepared notebook is written
    (None: nowhere). ``twins``: the notebook's static twin check, ``(twins, given cells,
    aliases)`` as :func:`leo_tutorial.course.score.twin_checks` makes it. ``timeout`` seconds (wall clock) and
    ``memory_bytes`` of address space over the child's start; past either the answer is an
    error saying which. Raises only for bad arguments.
    """
    _positive("timeout", timeout)
    if isinstance(memory_bytes, bool) or not isinstance(memory_bytes, int) or memory_bytes < 16 << 20:
        raise ValueError(f"memory_bytes={memory_bytes!r}: must be a whole number of bytes >= 16 MiB")
    request = {"path": os.fspath(path), "out": None if out is None else os.fspath(out),
               "exercises": [[e.notebook, e.grade_id, e.points, e.source] for e in exercises],
               "twins": None if twins is None else [twins[0], sorted(twins[1]), twins[2]],
               "timeout": float(timeout), "memory_bytes": memory_bytes}
    proc = server()
    wait = timeout + 30 + (_SERVER_START if proc.fresh else 0)
    line = b""
    try:
        proc.stdin.write(json.dumps(request).encode("utf-8") + b"\n")
        proc.stdin.flush()
        if select.select([proc.stdout], [], [], wait)[0]:
            line = proc.stdout.readline(_MAX_ANSWER_BYTES + 2)
    except OSError:
        line = b""
    proc.fresh = False
    try:
        answer = json.loads(line) if line.endswith(b"\n") else None
    except ValueError:
        answer = None
    if not isinstance(answer, dict) or not (isinstance(answer.get("ok"), dict) or isinstance(answer.get("error"), str)):
        _local.server = None  # a server that does not answer is replaced
        proc.kill()
        _stop(proc)
        return {"error": "the grader's reading gave no answer"}
    return answer["ok"] if "ok" in answer else {"error": answer["error"]}


if __name__ == "__main__":  # the reading server: python -I .../reading.py
    _serve()
