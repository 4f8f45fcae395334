"""Execute one prepared submission notebook in a fresh kernel (a child process of ``leo grade``).

Run as a *script* (``python .../_runner.py JOB.json``, not ``-m``), so that the grading
process does not import the ``leo_tutorial`` package and its heavy dependencies just to
start a kernel. The parent (:mod:`leo_tutorial.course.grade`) owns the wall-clock limit: it
kills this process group -- and the kernel's, whose pid is written to ``job["kernel_pid"]``
as soon as the kernel is up -- when the notebook runs too long. That is why every cell's
outcome is appended to ``job["progress"]`` (JSON lines) as it happens, instead of being
reported only at the end.

What this script adds to nbclient:

* the kernel is always this interpreter (``sys.executable -m ipykernel_launcher``), whatever
  ``python`` on PATH is;
* a cell that runs past ``cell_timeout`` is interrupted and recorded as ename
  ``LeoCellTimeout``; execution goes on with the next cell (``allow_errors=True``);
* each cell keeps at most ``max_output_bytes`` of output (the rest is dropped and a note
  says how much), so a cell that prints megabytes cannot blow up memory or the report.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import DeadKernelError

TIMEOUT_ENAME = "LeoCellTimeout"
_TRACEBACK_ENTRIES = 20


class GradingClient(NotebookClient):
    """An nbclient NotebookClient that records progress, caps output and pins the kernel."""

    def __init__(self, nb, *, progress_path: Path, kernel_pid_path: Path, max_output_bytes: int, **kw):
        super().__init__(nb, **kw)
        self.progress_path = progress_path
        self.kernel_pid_path = kernel_pid_path
        self.max_output_bytes = max_output_bytes
        self.current_index: int | None = None
        self._reply: dict | None = None
        self._kept = 0
        self._dropped = 0
        self.on_cell_executed = self._remember_reply

    # ---------------------------------------------------------------- kernel
    def create_kernel_manager(self):
        km = super().create_kernel_manager()
        km.kernel_spec.argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
        return km

    async def async_start_new_kernel(self, **kwargs):
        await super().async_start_new_kernel(**kwargs)
        pid = getattr(getattr(self.km, "provisioner", None), "pid", None)
        if pid:
            self.kernel_pid_path.write_text(str(pid))

    # ---------------------------------------------------------------- progress
    def record(self, entry: dict) -> None:
        with self.progress_path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(entry) + "\n")

    def _remember_reply(self, cell, cell_index, execute_reply):
        self._reply = execute_reply

    async def async_execute_cell(self, cell, cell_index, execution_count=None, store_history=True):
        runs = cell.cell_type == "code" and cell.source.strip()
        if runs:
            self.current_index = cell_index
            self._reply, self._kept, self._dropped = None, 0, 0
            self.record({"index": cell_index, "status": "started"})
        cell = await super().async_execute_cell(cell, cell_index, execution_count, store_history)
        if runs:
            if self._dropped:
                cell.outputs.append(nbformat.v4.new_output(
                    "stream", name="stderr",
                    text=f"\n[leo grade: output truncated, {self._dropped} more characters dropped]\n",
                ))
            content = (self._reply or {}).get("content", {})
            entry = {"index": cell_index, "status": "ok"}
            if content.get("status") == "error":
                entry.update(
                    status="error",
                    ename=str(content.get("ename", "")),
                    evalue=str(content.get("evalue", ""))[:2000],
                    traceback=[str(t)[:2000] for t in content.get("traceback", [])][-_TRACEBACK_ENTRIES:],
                )
            elif content.get("status") not in (None, "ok"):
                entry.update(status="error", ename=str(content.get("status")), evalue="")
            self.record(entry)
        return cell

    # ---------------------------------------------------------------- output cap
    def output(self, outs, msg, display_id, cell_index):
        content = msg.get("content", {})
        kind = msg.get("msg_type")
        if kind == "error":
            content["traceback"] = list(content.get("traceback", []))[-_TRACEBACK_ENTRIES:]
            return super().output(outs, msg, display_id, cell_index)
        if kind == "stream":
            size = len(content.get("text", ""))
        else:
            size = sum(len(v) if isinstance(v, str) else len(json.dumps(v)) for v in content.get("data", {}).values())
        if self._kept + size > self.max_output_bytes:
            room = self.max_output_bytes - self._kept
            if kind == "stream" and room > 0:
                content["text"] = content["text"][:room]
                self._kept += room
                self._dropped += size - room
                return super().output(outs, msg, display_id, cell_index)
            self._dropped += size
            return None
        self._kept += size
        return super().output(outs, msg, display_id, cell_index)


def run(job: dict) -> int:
    """Execute ``job["notebook"]`` in ``job["workdir"]``; write progress and the executed copy."""
    progress = Path(job["progress"])
    nb = nbformat.read(job["notebook"], as_version=4)
    client = GradingClient(
        nb,
        progress_path=progress,
        kernel_pid_path=Path(job["kernel_pid"]),
        max_output_bytes=int(job["max_output_bytes"]),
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
        client.execute()
    except DeadKernelError as exc:
        client.record({"index": client.current_index, "status": "dead", "evalue": str(exc)[:500]})
        code = 4
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which scores the notebook 0
        client.record({"index": client.current_index, "status": "runner_error",
                       "ename": type(exc).__name__, "evalue": str(exc)[:2000]})
        code = 3
    nbformat.write(nb, job["executed"])
    return code


if __name__ == "__main__":  # pragma: no cover - exercised through leo_tutorial.course.grade
    sys.exit(run(json.loads(Path(sys.argv[1]).read_text(encoding="utf-8"))))
