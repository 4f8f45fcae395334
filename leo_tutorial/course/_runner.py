"""Execute one prepared submission notebook in a fresh, sandboxed kernel (a child of ``leo grade``).

Run as a *script* (``python .../_runner.py JOB.json``, not ``-m``), so that the grading
process does not import the ``leo_tutorial`` package and its heavy dependencies just to
start a kernel. The parent (:mod:`leo_tutorial.course.execute`) owns the wall-clock limit: it
kills this process's group when the notebook runs too long, and the kernel's sandbox dies
with it (see :mod:`leo_tutorial.course.sandbox`).

Everything the runner reports -- each cell's outcome as it happens, then each probe's
answer -- goes to the parent as JSON lines on a private pipe (file descriptor
``job["progress_fd"]``), never through a file: the kernel runs in a sandbox that sees only
its scratch copy, and it inherits neither the pipe nor this process's view of the disk, so
it cannot write the runner's report or another student's.

What this script adds to nbclient:

* the kernel is this interpreter's ``ipykernel``, started through the sandbox launcher,
  talking ZMQ over IPC sockets in a folder bound into the sandbox (the sandbox has no
  network), interrupted by message (a signal could not cross into the sandbox);
* the kernel's connection file (its ZMQ keys) is ``job["connection_file"]`` in the grader's
  scratch folder, removed when the run ends (and by the grader when this process is killed),
  never one of jupyter_client's in ``$TMPDIR``; the kernel's stdout and stderr are this process's,
  a pipe the grader reads and caps (``execute.RUNNER_LOG_CAP``), never a file on its disk;
* a cell that runs past ``cell_timeout`` is interrupted and recorded as ename
  ``LeoCellTimeout``; execution goes on with the next cell (``allow_errors=True``);
* every message the kernel sends on IOPub that nbclient would keep -- stream text, display
  data *and* its metadata and transient fields, ``update_display_data`` (which nbclient
  writes into earlier outputs), execution results, and widget (comm) state with its binary
  buffers -- is measured before nbclient sees it and counts against the cell's
  ``max_output_bytes`` and the notebook's :data:`_NOTEBOOK_CAP`; past them it is dropped
  (stream text is cut) and a note says how much. Errors are cut to a few thousand
  characters. Any single ZMQ message over :data:`_MESSAGE_CAP` is refused by the socket
  itself (``ZMQ_MAXMSGSIZE``), so a kernel cannot make this process hold a message of
  hundreds of MB either, and the runner's own address space is limited
  (``job["memory_bytes"]``);
* the grader's probes (:mod:`leo_tutorial.course.judge`) run each right after its graded cell
  (when that cell ran cleanly); their ``display_data`` answer is passed to the parent, and
  they are removed from the executed copy. Cell indices in the reports are those of the
  notebook without the probes. A probe marked ``always`` runs whether or not its cell raised
  (the twins' second kernel, :mod:`leo_tutorial.course.twin_kernel`, runs its cells with errors
  allowed and probes after them).
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import DeadKernelError

TIMEOUT_ENAME = "LeoCellTimeout"
JUDGE_MIME = "application/vnd.leo-judge+json"
_TRACEBACK_ENTRIES = 20
_TEXT_CAP = 2000
_PROBE_CAP = 20_000_000
#: All the output one notebook may keep, every cell and message type together (probes aside).
_NOTEBOOK_CAP = 50 << 20
#: The largest single message the runner's ZMQ sockets accept from the kernel (a probe's answer fits).
_MESSAGE_CAP = 64 << 20
#: IOPub messages whose content nbclient keeps in the notebook (outputs or widget state).
_KEPT_KINDS = {"stream", "display_data", "update_display_data", "execute_result", "comm_open", "comm_msg"}


def _message_size(msg: dict) -> int:
    """Characters of what nbclient would keep of ``msg``: its content (all of it) and its binary buffers."""
    try:
        size = len(json.dumps(msg.get("content", {}), ensure_ascii=False, default=str))
    except (TypeError, ValueError, RecursionError):
        return _NOTEBOOK_CAP + 1  # what cannot even be measured is not kept
    return size + sum(len(b) for b in msg.get("buffers", []) or [])


def _cap(text, limit: int = _TEXT_CAP) -> str:
    text = str(text)
    return text if len(text) <= limit else text[:limit] + f"... [{len(text) - limit} more characters dropped]"


class GradingClient(NotebookClient):
    """An nbclient NotebookClient that reports progress on a pipe, caps output, sandboxes the kernel."""

    def __init__(self, nb, *, progress_fd: int, launcher_argv: list[str] | None, ipc_path: str | None,
                 max_output_bytes: int, probes: list[dict], original_index: dict[int, int],
                 connection_file: str | None = None, **kw):
        super().__init__(nb, **kw)
        self.connection_file = connection_file
        self.original_index = original_index
        self.progress_fd = progress_fd
        self.launcher_argv = launcher_argv
        self.ipc_path = ipc_path
        self.max_output_bytes = max_output_bytes
        self.probes = {p["index"]: p for p in probes}
        self.status: dict[int, str] = {}
        self.current_index: int | None = None
        self._reply: dict | None = None
        self._kept = 0
        self._dropped = 0
        self._notebook_kept = 0
        self.on_cell_executed = self._remember_reply

    # ---------------------------------------------------------------- kernel
    def create_kernel_manager(self) -> Any:
        km = super().create_kernel_manager()
        if self.launcher_argv:
            km.kernel_spec.argv = list(self.launcher_argv)
        if self.connection_file:  # the grader's scratch folder, not $TMPDIR (jupyter_client's default)
            km.connection_file = self.connection_file
        km.kernel_spec.interrupt_mode = "message"
        import functools

        import zmq
        import zmq.asyncio

        context = zmq.asyncio.Context()
        context.setsockopt(zmq.MAXMSGSIZE, _MESSAGE_CAP)  # default for every socket the client makes
        km.client = functools.partial(km.client, context=context)
        if self.ipc_path:
            km.transport = "ipc"
            km.ip = self.ipc_path
        return km

    # ---------------------------------------------------------------- progress
    def record(self, entry: dict) -> None:
        data = (json.dumps(entry) + "\n").encode("utf-8", "replace")
        view = memoryview(data)
        while view:
            view = view[os.write(self.progress_fd, view):]

    def _remember_reply(self, cell, cell_index, execute_reply):
        self._reply = execute_reply

    async def async_execute_cell(self, cell: nbformat.NotebookNode, cell_index: int, execution_count: int | None = None,
                                 store_history: bool = True) -> nbformat.NotebookNode:
        probe = self.probes.get(cell_index)
        if probe is None:
            cell_index_reported = self.original_index.get(cell_index, cell_index)
        if probe is not None and not probe.get("always") and self.status.get(probe["after"]) != "ok":
            self.record({"probe": probe["key"], "status": "skipped"})
            return cell
        runs = cell.cell_type == "code" and cell.source.strip()
        if runs:
            self.current_index = self.original_index.get(cell_index, cell_index)
            self._reply, self._kept, self._dropped = None, 0, 0
            if probe is None:
                self.record({"index": cell_index_reported, "status": "started"})
        cell = await super().async_execute_cell(cell, cell_index, execution_count, store_history)
        if not runs:
            return cell
        content = (self._reply or {}).get("content", {})
        if probe is not None:
            answers = [o.get("data", {}).get(JUDGE_MIME) for o in cell.get("outputs", [])
                       if o.get("output_type") == "display_data" and JUDGE_MIME in o.get("data", {})]
            self.record({"probe": probe["key"], "status": "answered" if len(answers) == 1 else "no answer",
                         "reply": answers[0] if len(answers) == 1 else None,
                         "error": _cap(content.get("ename", "")) if content.get("status") == "error" else ""})
            return cell
        if self._dropped:
            cell.outputs.append(nbformat.v4.new_output(
                "stream", name="stderr",
                text=f"\n[leo grade: output truncated, {self._dropped} more characters dropped]\n",
            ))
        entry = {"index": cell_index_reported, "status": "ok"}
        if content.get("status") == "error":
            entry.update(
                status="error",
                ename=_cap(content.get("ename", ""), 200),
                evalue=_cap(content.get("evalue", "")),
                traceback=[_cap(t) for t in content.get("traceback", [])][-_TRACEBACK_ENTRIES:],
            )
        elif content.get("status") not in (None, "ok"):
            entry.update(status="error", ename=_cap(content.get("status"), 200), evalue="")
        self.status[cell_index_reported] = entry["status"]
        self.record(entry)
        return cell

    # ---------------------------------------------------------------- output cap
    def process_message(self, msg: dict, cell: nbformat.NotebookNode, cell_index: int) -> Any:
        """Count every kept message type against the caps *before* nbclient stores it."""
        kind = msg.get("msg_type")
        if kind not in _KEPT_KINDS:
            return super().process_message(msg, cell, cell_index)
        probe = cell_index in self.probes
        size = _message_size(msg)
        limit = _PROBE_CAP if probe else self.max_output_bytes
        room = min(limit - self._kept, _PROBE_CAP if probe else _NOTEBOOK_CAP - self._notebook_kept)
        if size > room:
            text = msg.get("content", {}).get("text")
            if kind == "stream" and isinstance(text, str) and room > 0:
                msg["content"]["text"] = text[:room]  # cut, not dropped: the start of a long print is kept
                self._count(room, probe)
                self._dropped += size - room
                return super().process_message(msg, cell, cell_index)
            self._dropped += size
            return None
        self._count(size, probe)
        if kind.startswith("comm"):
            try:
                return super().process_message(msg, cell, cell_index)
            except (KeyError, TypeError, ValueError, AttributeError, IndexError):
                self._dropped += size  # a malformed widget message (nbclient trusts its fields): not kept
                return None
        return super().process_message(msg, cell, cell_index)

    def _count(self, size: int, probe: bool) -> None:
        self._kept += size
        if not probe:
            self._notebook_kept += size

    def output(self, outs: list, msg: dict, display_id: str | None, cell_index: int) -> Any:
        if msg.get("msg_type") == "error":
            content = msg.get("content", {})
            content["ename"] = _cap(content.get("ename", ""), 200)
            content["evalue"] = _cap(content.get("evalue", ""))
            content["traceback"] = [_cap(t) for t in list(content.get("traceback", []))[-_TRACEBACK_ENTRIES:]]
        return super().output(outs, msg, display_id, cell_index)


def run(job: dict) -> int:
    """Execute ``job["notebook"]`` then its probes; report on ``job["progress_fd"]``; write the executed copy."""
    fd = int(job["progress_fd"])
    os.set_inheritable(fd, False)  # the kernel must never hold the report pipe
    if job.get("memory_bytes"):  # the kernel's launcher sets the same limit, so it inherits nothing larger
        import resource

        limit = int(job["memory_bytes"])
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    nb = nbformat.read(job["notebook"], as_version=4)
    # each probe runs right after its graded cell, so a later crash or endless loop cannot take
    # back an exercise already answered
    by_cell: dict[int, list[dict]] = {}
    for probe in job.get("probes", []):
        by_cell.setdefault(int(probe["after"]), []).append(probe)
    cells, probes, original = [], [], {}
    for i, cell in enumerate(nb.cells):
        original[len(cells)] = i
        cells.append(cell)
        for probe in by_cell.get(i, []):
            probes.append({"index": len(cells), "key": probe["key"], "after": i, "always": bool(probe.get("always"))})
            cells.append(nbformat.v4.new_code_cell(probe["code"], metadata={"leo_probe": probe["key"]}))
    nb.cells = cells
    client = GradingClient(
        nb,
        progress_fd=fd,
        launcher_argv=job.get("launcher_argv"),
        ipc_path=job.get("ipc_path"),
        max_output_bytes=int(job["max_output_bytes"]),
        probes=probes,
        original_index=original,
        connection_file=job.get("connection_file"),
        kernel_name=job.get("kernel_name", "python3"),
        timeout=max(1, math.ceil(float(job["cell_timeout"]))),  # nbclient wants whole seconds
        interrupt_on_timeout=True,
        error_on_timeout={"ename": TIMEOUT_ENAME, "evalue": f"cell ran over {job['cell_timeout']} s", "traceback": []},
        allow_errors=True,
        shutdown_kernel="immediate",
        resources={"metadata": {"path": job["workdir"]}},
    )
    code = 0
    try:
        client.execute(cwd=job["workdir"])
    except DeadKernelError as exc:
        client.record({"index": client.current_index, "status": "dead", "evalue": _cap(exc, 500)})
        code = 4
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which scores the notebook 0
        client.record({"index": client.current_index, "status": "runner_error",
                       "ename": type(exc).__name__, "evalue": _cap(exc)})
        code = 3
    finally:  # the kernel's keys (the grader removes them too, when this process is killed)
        if job.get("connection_file"):
            try:
                os.remove(job["connection_file"])
            except OSError:
                pass
    nb.cells = [c for c in nb.cells if "leo_probe" not in c.get("metadata", {})]
    nbformat.write(nb, job["executed"])
    return code


if __name__ == "__main__":  # pragma: no cover - exercised through leo_tutorial.course.execute
    sys.exit(run(json.loads(Path(sys.argv[1]).read_text(encoding="utf-8"))))
