"""Executed copies of the solution notebooks for the book: ``book/lessons/NN_name.ipynb``.

Why copies: ``solutions/NN_name.ipynb`` is rewritten (without outputs) by the authoring scripts
in ``solutions/src/`` and is the source of the student versions, so outputs do not belong
there. The book shows the lessons with their pictures, so this module runs each solution in a
fresh kernel (quick mode, ``LEO_QUICK=1``, the same short runs as CI) and writes the result
here, except the lessons in :data:`FULL_MODE`, whose quick-mode comparison would show nothing
(a 30-step abstractor, a 20-update agent): their copies run in full mode, as a student would; ``jupyter-book build book/`` then only renders (``execute_notebooks: "off"``).

Widgets cannot run in a static page and their saved state is large, so the copies carry no
widget state: each widget output is replaced by the picture its ``Image`` widgets showed when
the cell ran (when it had one) and a note to open the notebook in JupyterLab.

Each copy records the SHA-1 of its source's cells in ``metadata.leo_book.source_sha1``, so
``stale_lessons()`` (and ``tests/test_book.py``) can tell when a lesson must be re-executed.

Run it with ``bash scripts/execute_solutions.sh`` (all lessons) or
``.venv/bin/python book/lessons.py solutions/01_block_world.ipynb`` (some). After a change to a
lesson's prose alone, ``--prose-only`` copies the new markdown into the executed copy without
running it (refused when a code cell changed).
"""
from __future__ import annotations

import argparse
import base64
import copy
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = ROOT / "solutions"
LESSONS = ROOT / "book" / "lessons"
WIDGET_MIME = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE_MIME = "application/vnd.jupyter.widget-state+json"
WIDGET_NOTE = ("*Interactive widget: open this notebook in JupyterLab "
               "(`notebooks/` or `solutions/`) to use it. Above, what it showed when the lesson ran.*")
WIDGET_NOTE_NO_PICTURE = ("*Interactive widget: open this notebook in JupyterLab "
                          "(`notebooks/` or `solutions/`) to use it.*")


#: Lessons whose book copy is executed in full mode: their quick mode trains too little to compare
#: anything. Full mode took about 10 minutes for 07 (613 s, measured top to bottom) and more for 04
#: (two 600-step abstractor trainings) on the course's 2-core machine.
FULL_MODE = frozenset({"04_state_abstractor.ipynb", "07_leo.ipynb"})


def solution_paths(solutions_dir: Path = SOLUTIONS) -> list[Path]:
    """The lesson sources, ``NN_name.ipynb``, in course order."""
    return sorted(Path(solutions_dir).glob("[0-9][0-9]_*.ipynb"))


def source_sha1(nb) -> str:
    """SHA-1 of a notebook's cell types and sources: what decides whether a copy is stale."""
    digest = hashlib.sha1()
    for cell in nb.cells:
        digest.update(json.dumps([cell.cell_type, cell.source]).encode())
    return digest.hexdigest()


def _widget_images(state: dict, model_id: str) -> list[bytes]:
    """PNG bytes of every ``Image`` widget reachable from ``model_id`` in a saved widget state."""
    models = state.get("state", {})
    seen, stack, pngs = set(), [model_id], []
    while stack:
        mid = stack.pop(0)
        if mid in seen or mid not in models:
            continue
        seen.add(mid)
        model = models[mid]
        attrs = model.get("state", {})
        if model.get("model_name") == "ImageModel" and attrs.get("format", "png") == "png":
            for buf in model.get("buffers", []):
                if buf.get("path") == ["value"] and buf.get("encoding") == "base64":
                    pngs.append(base64.b64decode(buf["data"]))
        for value in attrs.values():
            refs = value if isinstance(value, list) else [value]
            stack.extend(r[len("IPY_MODEL_"):] for r in refs if isinstance(r, str) and r.startswith("IPY_MODEL_"))
    return pngs


def strip_widgets(nb) -> None:
    """Remove widget state from ``nb`` in place; widget outputs become a picture and a note.

    Saved widget state makes notebooks large and goes stale; the course saves none (see
    ``tests/test_notebooks.py``). A widget output without state renders as nothing (or as a
    long ``repr``) in a static page, hence the replacement.
    """
    state = nb.metadata.pop("widgets", {}).get(WIDGET_STATE_MIME, {})
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        outputs = []
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if WIDGET_MIME not in data:
                outputs.append(out)
                continue
            pngs = _widget_images(state, data[WIDGET_MIME].get("model_id", ""))
            for png in pngs:
                outputs.append(nbformat.v4.new_output(
                    "display_data", data={"image/png": base64.b64encode(png).decode("ascii"),
                                          "text/plain": "<widget picture>"}))
            note = WIDGET_NOTE if pngs else WIDGET_NOTE_NO_PICTURE
            outputs.append(nbformat.v4.new_output(
                "display_data", data={"text/markdown": note, "text/plain": note}))
        cell.outputs = outputs


def execute_lesson(source: Path, out_dir: Path = LESSONS, timeout: int = 900, quick: bool | None = None) -> Path:
    """Run one solution notebook in a fresh kernel and write its book copy.

    ``quick`` (default None: quick mode unless the lesson is in :data:`FULL_MODE`) sets
    ``LEO_QUICK``; the copy's ``metadata.leo_book.quick_mode`` records which mode ran.

    The kernel starts in a temporary directory, so files a lesson writes go nowhere near the
    repository. Raises ``nbclient``'s ``CellExecutionError`` when a cell fails: the book must
    not show a broken lesson.
    """
    source = Path(source)
    if not source.is_file():
        raise ValueError(f"{source} is not a notebook file")
    nb = nbformat.read(source, as_version=4)
    sha = source_sha1(nb)
    saved = dict(os.environ)
    if quick is None:
        quick = source.name not in FULL_MODE
    os.environ.update(MPLBACKEND="module://matplotlib_inline.backend_inline", PYTHONWARNINGS="ignore")
    if quick:
        os.environ["LEO_QUICK"] = "1"
    else:
        os.environ.pop("LEO_QUICK", None)
    try:
        with tempfile.TemporaryDirectory(prefix="leo-book-") as work:
            NotebookClient(nb, timeout=timeout, kernel_name="python3", store_widget_state=True,
                           resources={"metadata": {"path": work}}).execute()
    finally:
        os.environ.clear()
        os.environ.update(saved)
    strip_widgets(nb)
    nb.metadata["leo_book"] = {"source": f"solutions/{source.name}", "source_sha1": sha,
                               "quick_mode": bool(quick)}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / source.name
    nbformat.write(nb, dest)
    return dest


def stale_lessons(solutions_dir: Path = SOLUTIONS, lessons_dir: Path = LESSONS) -> list[str]:
    """Names of solutions whose book copy is missing or was executed from other sources, and
    of book copies whose solution no longer exists."""
    stale = []
    sources = {p.name: p for p in solution_paths(solutions_dir)}
    for name, path in sources.items():
        copy_path = Path(lessons_dir) / name
        if not copy_path.is_file():
            stale.append(name)
            continue
        meta = json.loads(copy_path.read_text()).get("metadata", {}).get("leo_book", {})
        if meta.get("source_sha1") != source_sha1(nbformat.read(path, as_version=4)):
            stale.append(name)
    stale += [p.name for p in sorted(Path(lessons_dir).glob("*.ipynb")) if p.name not in sources]
    return stale


def code_sources(nb) -> list[str]:
    """The sources of a notebook's code cells, in order: what its outputs were computed from."""
    return [cell.source for cell in nb.cells if cell.cell_type == "code"]


def update_prose(source: Path, out_dir: Path = LESSONS) -> Path:
    """Give a lesson's executed copy the solution's markdown cells, without re-executing it.

    Why: a change to a lesson's prose alone leaves every output of its copy valid, and
    executing a full-mode lesson takes up to 10 minutes. The copy keeps its code cells and
    outputs; its markdown cells become the solution's and ``source_sha1`` is recomputed. Raises
    ValueError, naming the lesson, when the copy is missing, when any code cell differs (the
    outputs would then be stale: re-execute it) or when the cells do not line up."""
    source = Path(source)
    dest = Path(out_dir) / source.name
    if not dest.is_file():
        raise ValueError(f"{source.name}: no executed copy at {dest}; execute it: "
                         f".venv/bin/python book/lessons.py solutions/{source.name}")
    nb = nbformat.read(source, as_version=4)
    executed = nbformat.read(dest, as_version=4)
    if code_sources(nb) != code_sources(executed) or \
            [c.cell_type for c in nb.cells] != [c.cell_type for c in executed.cells]:
        raise ValueError(f"{source.name}: its code cells differ from those of {dest.name}, so the copy's "
                         f"outputs would be stale; re-execute it: .venv/bin/python book/lessons.py "
                         f"solutions/{source.name}")
    for cell, new in zip(executed.cells, nb.cells):
        if cell.cell_type == "markdown":
            cell.source = new.source
    executed.metadata.setdefault("leo_book", {})["source_sha1"] = source_sha1(nb)
    nbformat.write(executed, dest)
    return dest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("notebooks", nargs="*", type=Path,
                        help="solution notebooks to execute (default: all of solutions/)")
    parser.add_argument("--stale", action="store_true", help="only those whose copy is out of date")
    parser.add_argument("--timeout", type=int, default=900, help="seconds per cell")
    parser.add_argument("--quick", action="store_true",
                        help=f"quick mode for every lesson, also those run in full mode by default ({sorted(FULL_MODE)})")
    parser.add_argument("--prose-only", action="store_true",
                        help="only copy the solutions' markdown into their executed copies (no kernel); "
                             "refused for a lesson whose code cells changed")
    args = parser.parse_args(argv)
    paths = args.notebooks or solution_paths()
    if args.prose_only:
        for path in paths:
            dest = update_prose(Path(path))
            print(f"[book] {Path(path).name}: prose -> {dest.relative_to(ROOT)}")
        return 0
    if args.stale:
        stale = set(stale_lessons())
        paths = [p for p in paths if Path(p).name in stale]
    for orphan in sorted(LESSONS.glob("*.ipynb")):
        if not (SOLUTIONS / orphan.name).exists():
            orphan.unlink()
            print(f"[book] removed {orphan.relative_to(ROOT)} (no such solution)")
    for path in paths:
        start = time.perf_counter()
        dest = execute_lesson(Path(path), timeout=args.timeout, quick=True if args.quick else None)
        print(f"[book] {Path(path).name} -> {dest.relative_to(ROOT)} ({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
