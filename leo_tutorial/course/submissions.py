"""Finding the students' submissions in ``leo grade``'s SUBMISSIONS folder, and cleaning student-made text.

Layout of SUBMISSIONS -- either or both of:

* one folder per student: ``SUBMISSIONS/<student>/.../NN_name.ipynb`` (searched
  recursively, so nbgrader's ``submitted/<student>/<assignment>/`` layout works as is);
* notebooks directly: ``SUBMISSIONS/<student>__NN_name.ipynb`` -- the student id is the
  file stem before the first ``__``. A file without ``__`` is taken as ``<student>.ipynb``
  only when the course has a single notebook.

Notebooks are matched to ``solutions/NN_name.ipynb`` by file name (copies such as
``NN_name (1).ipynb`` count, see :func:`find_submissions`); skipped files are listed under
``"ignored"`` in the JSON report, and every student found gets a row. Files for one student
and notebook from two sources (a flat file next to the student's folder, two flat files) are
refused for both, never chosen by file time. Student ids, file names and reasons pass
through :func:`printable` wherever ``leo grade`` prints them or writes them into a CSV cell.
"""
from __future__ import annotations

import os
import re
import stat
import unicodedata
from pathlib import Path
from typing import Callable

from leo_tutorial.course.reading import MAX_NOTEBOOK_BYTES

__all__ = ["MAX_FOLDER_DEPTH", "MAX_FOLDER_ENTRIES", "find_submissions", "printable", "student_folder"]

MAX_FOLDER_DEPTH = 16  # folder levels searched below a student's folder
MAX_FOLDER_ENTRIES = 20_000  # files and folders looked at in one student's folder

_COPY_SUFFIX = re.compile(r"^(?P<stem>.+?)(?:-checkpoint|\s*\(\d+\)|-Copy\d*|[ _-]copy(?:[ _-]?\d+)?)+$", re.IGNORECASE)
_ESCAPES = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)?|[PX^_][^\x1b]*(?:\x1b\\)?|.?)")


def printable(text: object) -> str:
    """``text`` safe to print on a terminal or put in one CSV cell: one line, no escapes.

    Terminal escape sequences (ANSI CSI, OSC, DCS ...) are removed; every other character that
    is not printable -- newlines, carriage returns, tabs, other control characters, Unicode
    line/paragraph separators and format characters such as right-to-left overrides -- becomes
    U+FFFD. Applied to student ids, file names and reasons wherever ``leo grade`` prints them
    or writes them into ``grades.csv``.
    """
    text = _ESCAPES.sub("", unicodedata.normalize("NFC", str(text)))
    return "".join(ch if ch.isprintable() else "\ufffd" for ch in text)


def _student_id(raw: str) -> str:
    """A student id as it goes into the CSV: NFC-normalised, escapes removed, control characters replaced."""
    return printable(raw)


def _course_stem(name: str, known: set[str]) -> str | None:
    """The course notebook a file name stands for: exact, or a copy (``X (1)``, ``X-Copy1``, ``X-checkpoint``)."""
    stem = name[: -len(".ipynb")] if name.lower().endswith(".ipynb") else name
    stem = unicodedata.normalize("NFC", stem)
    if stem in known:
        return stem
    match = _COPY_SUFFIX.match(stem)
    return match.group("stem") if match and match.group("stem") in known else None


def _walk(top: Path, skip: Callable[[Path, str], None]) -> list[tuple[Path, list[str], list[str]]]:
    """``os.walk(top)`` without recursion, links or hidden folders (but ``.ipynb_checkpoints``), bounded.

    Returns (folder, sub-folder names, file names) for every folder searched, in name order.
    Folders deeper than :data:`MAX_FOLDER_DEPTH` and everything past
    :data:`MAX_FOLDER_ENTRIES` names are not searched; ``skip(path, why)`` is told, once each.
    A folder named like a notebook is listed with the files (so it can be refused by name).
    """
    out, stack, seen = [], [top], 0
    while stack:
        folder = stack.pop()
        try:
            with os.scandir(folder) as it:
                entries = sorted(it, key=lambda e: e.name)
        except OSError as exc:
            skip(folder, f"folder cannot be read ({type(exc).__name__})")
            continue
        seen += len(entries)
        if seen > MAX_FOLDER_ENTRIES:
            skip(top, f"more than {MAX_FOLDER_ENTRIES} files and folders: the rest is not searched")
            break
        dirs, files = [], []
        for e in entries:
            is_dir = e.is_dir(follow_symlinks=False)
            (dirs if is_dir else files).append(e.name)
        dirs = [d for d in dirs if not d.startswith(".") or d == ".ipynb_checkpoints"]
        out.append((Path(folder), dirs, files))
        below = [d for d in dirs if not d.lower().endswith(".ipynb")]
        if below and len(Path(folder).relative_to(top).parts) >= MAX_FOLDER_DEPTH:
            skip(Path(folder), f"folders nested deeper than {MAX_FOLDER_DEPTH} levels are not searched")
            continue
        stack.extend(Path(folder) / d for d in reversed(below))
    return out


class _Search:
    """One :func:`find_submissions`: the candidate files per student and notebook, and what was skipped.

    A candidate is ``(rank, path, source)``: ``source`` is the student folder (``"name/"``) or
    the flat file it came from; ``rank`` orders the candidates of one source (newest first).
    """

    def __init__(self, root: Path, known: set[str]) -> None:
        self.root, self.known = root, known
        self.candidates: dict[str, dict[str, list[tuple]]] = {}
        self.folders: dict[str, set[str]] = {}  # student id -> the folder names that give it
        self.ignored: list[dict] = []

    def skip(self, student: str | None, path: Path, why: str, **extra: object) -> None:
        self.ignored.append({"student": student, "path": str(path), "why": why, **extra})

    def consider(self, student: str, path: Path, name: str, checkpoint: bool, source: str) -> None:
        """Take ``path`` (file name ``name``) as a candidate of ``student`` if it is a gradable course notebook."""
        try:
            st = os.lstat(path)
        except OSError as exc:
            self.skip(student, path, f"cannot be read ({type(exc).__name__})")
            return
        stem = _course_stem(name, self.known)
        if stem is None:
            if name.lower().endswith(".ipynb"):
                self.skip(student, path, f"no course notebook named {printable(name)}")
            return
        if stat.S_ISLNK(st.st_mode):
            self.skip(student, path, "symbolic link: not graded (submit the notebook file itself)")
        elif not stat.S_ISREG(st.st_mode):
            self.skip(student, path, "not a regular file: not graded")
        elif st.st_size > MAX_NOTEBOOK_BYTES:
            self.skip(student, path, f"larger than {MAX_NOTEBOOK_BYTES >> 20} MB: not graded")
        else:
            rank = (0 if checkpoint else 1, st.st_mtime, name == f"{stem}.ipynb", -len(path.parts))
            self.candidates.setdefault(student, {}).setdefault(stem, []).append((rank, path, source))

    def add(self, entry: Path) -> None:
        """One entry of the submissions folder: a link, a student's folder or a flat notebook file."""
        if entry.name.startswith("."):
            return
        if entry.is_symlink():
            student = _student_id(entry.name.partition("__")[0] if "__" in entry.name else Path(entry.name).stem)
            self.candidates.setdefault(student, {})
            self.skip(student, entry, "symbolic link: not graded (submit the files themselves)")
        elif entry.is_dir():
            self._add_folder(entry)
        elif entry.name.lower().endswith(".ipynb"):
            self._add_flat(entry)

    def _add_folder(self, entry: Path) -> None:
        student = _student_id(entry.name)
        self.folders.setdefault(student, set()).add(entry.name)
        self.candidates.setdefault(student, {})
        for here, dirs, files in _walk(entry, lambda path, why: self.skip(student, path, why)):
            in_checkpoints = ".ipynb_checkpoints" in here.relative_to(entry).parts
            for name in sorted(files + [d for d in dirs if d.lower().endswith(".ipynb")]):
                self.consider(student, here / name, name, in_checkpoints, f"{entry.name}/")

    def _add_flat(self, entry: Path) -> None:
        stem_text = entry.name[: -len(".ipynb")]
        student_raw, sep, nb_name = stem_text.partition("__")
        if not sep:
            if len(self.known) != 1:
                self.skip(None, entry, "flat file name must be STUDENT__NN_name.ipynb")
                return
            nb_name = next(iter(self.known))
        student = _student_id(student_raw)
        self.candidates.setdefault(student, {})
        self.consider(student, entry, f"{nb_name}.ipynb", False, entry.name)

    def choose(self) -> dict[str, dict[str, Path]]:
        """Student -> {notebook stem -> the file graded}, by the rules of :func:`find_submissions`."""
        found: dict[str, dict[str, Path]] = {}
        for student, stems in self.candidates.items():
            found[student] = {}
            if len(self.folders.get(student, ())) > 1:
                names = sorted(printable(repr(n)) for n in self.folders[student])
                self.skip(student, self.root, f"student id collision: folders {', '.join(names)} all give the id "
                                              f"{student!r}; not graded, rename the folders so that ids differ")
                continue
            for stem, options in stems.items():
                chosen = self._choose_one(student, stem, options)
                if chosen is not None:
                    found[student][stem] = chosen
        return found

    def _choose_one(self, student: str, stem: str, options: list[tuple]) -> Path | None:
        """The newest candidate of one source; None (all refused) when there are two sources."""
        sources = sorted({source for _, _, source in options})
        if len(sources) > 1:
            shown = ", ".join(printable(s) for s in sources)
            for _, path, _ in options:
                self.skip(student, path, f"two submissions for {stem} ({shown}): neither is graded, whatever their "
                                         f"times; find out which one is {student}'s, remove the other and grade "
                                         "again", refused=stem)
            return None
        options.sort(key=lambda item: item[0], reverse=True)
        for _, other, _ in options[1:]:
            self.skip(student, other, f"another file for {stem} was graded: {options[0][1]} (the newest)")
        return options[0][1]


def find_submissions(
    submissions_dir: str | Path, notebooks: list[str]
) -> tuple[dict[str, dict[str, Path]], list[dict]]:
    """Map student -> {notebook stem -> submitted file}; also the files that were skipped.

    See the module docstring for the two layouts. Every student found (a folder, or a flat
    ``STUDENT__...`` file) is a key, even one with no gradable notebook (then ``{}``; the
    reasons are in ``ignored``, each with its ``student``). Only regular files are graded:
    symbolic links (to a classmate's work, to ``/etc/passwd``), folders, FIFOs and devices
    with a notebook's name are skipped with the reason. ``NAME (1).ipynb``, ``NAME-Copy1``
    and ``.ipynb_checkpoints/NAME-checkpoint.ipynb`` count as ``NAME``.

    Each student folder is one *source*, and so is each flat file. Within one folder (the
    student's own files) the most recently modified file for a notebook is graded (a
    checkpoint only when there is nothing else), the others are listed. When one student
    and notebook have files from two sources -- a flat ``victim__01_x.ipynb`` next to the
    folder ``victim/``, or two flat files -- *none* of them is graded, whatever their times:
    each is listed in ``ignored`` with ``"refused": stem`` and a reason naming the other files
    and what to do. Student ids are NFC-normalised, with terminal escapes removed and control
    characters replaced (:func:`printable`); two folders whose names give the same id are
    both refused (``ignored`` says so) and the id gets a row with no grade. Raises
    FileNotFoundError when the folder does not exist and ValueError when it holds no
    student at all.
    """
    root = Path(submissions_dir)
    if not root.is_dir():
        raise FileNotFoundError(
            f"submissions folder {str(root)!r} does not exist; pass the folder holding one "
            "folder per student (or STUDENT__NN_name.ipynb files)"
        )
    search = _Search(root, set(notebooks))
    for entry in sorted(root.iterdir()):
        search.add(entry)
    found = search.choose()
    if not found:
        raise ValueError(
            f"no submissions found in {str(root)!r}: expected STUDENT/NN_name.ipynb or "
            f"STUDENT__NN_name.ipynb for course notebooks {sorted(search.known)}"
        )
    return found, search.ignored


def student_folder(path: Path, root: Path) -> Path | None:
    """The student's own submission folder in ``root`` holding ``path`` (None for a flat file in ``root``)."""
    try:
        parts = path.relative_to(root).parts
    except ValueError:
        return None
    return root / parts[0] if len(parts) > 1 else None
