"""Finding the students' submissions in ``leo grade``'s SUBMISSIONS folder, and cleaning student-made text.

The layout of SUBMISSIONS is one folder per student: ``SUBMISSIONS/<student>/.../NN_name.ipynb``
(searched recursively, so nbgrader's ``submitted/<student>/<assignment>/`` layout works as is).
The student's id is the folder's name, exactly: two folders are two students, whatever their
names look like (``josé`` typed two ways, ``zoe`` and ``zoe<ESC>[0m``), so no folder can take
another student's row. Where the id is shown (the CSV, the terminal, ``grades.json``'s keys) it
is :func:`student_label`: the name with every character that is not plainly printable written
as a ``repr``-style escape (``victim\\x1b[m``, ``jose\\u0301``), which keeps ids apart.

Anything else directly in SUBMISSIONS -- a notebook file (``alice__01_x.ipynb``), a link to a
file -- is nobody's submission: it is listed under ``"ignored"`` (``"student": None``) and left
alone; it never adds to, replaces or blocks a student's work. With a roster (:func:`read_roster`,
``leo grade --roster ids.csv``) only the folders named like a roster id are graded (the others
are listed the same way), and every roster id without a folder gets a row saying "no submission".

Notebooks are matched to ``solutions/NN_name.ipynb`` by file name (copies such as
``NN_name (1).ipynb`` count, see :func:`find_submissions`); when one folder holds several
files for a notebook the newest is graded and the others are listed. File names and reasons
pass through :func:`printable` wherever ``leo grade`` prints them or writes them into a CSV cell.
"""
from __future__ import annotations

import csv
import os
import re
import stat
import unicodedata
from pathlib import Path
from typing import Callable

from leo_tutorial.course.reading import MAX_NOTEBOOK_BYTES

__all__ = ["MAX_FOLDER_DEPTH", "MAX_FOLDER_ENTRIES", "find_submissions", "look_alike_ids", "printable",
           "read_roster", "student_folder", "student_label"]

MAX_FOLDER_DEPTH = 16  # folder levels searched below a student's folder
MAX_FOLDER_ENTRIES = 20_000  # files and folders looked at in one student's folder
MAX_ROSTER_BYTES = 16 << 20

_COPY_SUFFIX = re.compile(r"^(?P<stem>.+?)(?:-checkpoint|\s*\(\d+\)|-Copy\d*|[ _-]copy(?:[ _-]?\d+)?)+$", re.IGNORECASE)
_ESCAPES = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)?|[PX^_][^\x1b]*(?:\x1b\\)?|.?)")
_ID_COLUMNS = ("id", "student", "student_id", "username", "login")


def printable(text: object) -> str:
    """``text`` safe to print on a terminal or put in one CSV cell: one line, no escapes.

    Terminal escape sequences (ANSI CSI, OSC, DCS ...) are removed; every other character that
    is not printable -- newlines, carriage returns, tabs, other control characters, Unicode
    line/paragraph separators and format characters such as right-to-left overrides -- becomes
    U+FFFD. Applied to file names and reasons wherever ``leo grade`` prints them or writes them
    into ``grades.csv``; a :func:`student_label` passes through unchanged.
    """
    text = _ESCAPES.sub("", unicodedata.normalize("NFC", str(text)))
    return "".join(ch if ch.isprintable() else "\ufffd" for ch in text)


_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(ch: str) -> str:
    if ch in _NAMED:
        return _NAMED[ch]
    code = ord(ch)
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def student_label(name: str) -> str:
    """The student id of the folder ``name`` as ``leo grade`` shows it: one-to-one, printable, one line.

    A backslash is doubled, and every character that is not printable (control characters,
    escapes, line breaks, format characters, undecodable bytes) is written as a ``repr``-style
    escape (``\\x1b``, ``\\u202e``, ``\\udcff``); in a name that is not in Unicode's NFC form the
    combining marks are escaped too (``jose\\u0301``, not a second ``josé``). Nothing is removed or
    merged, so two folders never share a label, and :func:`printable` leaves a label as it is.
    """
    composed = unicodedata.is_normalized("NFC", name)
    out, escaped = [], False
    for ch in name:
        if ch == "\\":
            out.append("\\\\")
            escaped = True
        elif not ch.isprintable() or (unicodedata.combining(ch) and (escaped or not composed)):
            out.append(_escape(ch))
            escaped = True
        else:
            out.append(ch)
            escaped = False
    label = "".join(out)
    if printable(label) != label:  # a mark that composes with an escape's last letter: escape every non-ASCII
        label = "".join(ch if ch.isascii() and ch.isprintable() and ch != "\\" else
                        "\\\\" if ch == "\\" else _escape(ch) for ch in name)
    return label


def _skeleton(name: str) -> str:
    """What a name looks like on screen, roughly: NFKC, escapes and invisible characters gone, case folded."""
    text = _ESCAPES.sub("", unicodedata.normalize("NFKC", name))
    return "".join(ch for ch in text if ch.isprintable() and not unicodedata.combining(ch)).casefold().strip()


def look_alike_ids(names: list[str]) -> list[list[str]]:
    """Groups of folder names (as :func:`student_label`) that look alike on screen, each graded as a
    student of its own (``josé`` and ``jose\\u0301``, ``zoe`` and ``zoe\\x1b[0m``): for the instructor's eyes."""
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(_skeleton(name), []).append(student_label(name))
    return [sorted(g) for _, g in sorted(groups.items()) if len(g) > 1]


def read_roster(path: str | Path) -> list[str]:
    """The student ids of the roster file ``path``, in its order (duplicates once).

    A CSV file (UTF-8): with a header naming an ``id`` column (or ``student``, ``student_id``,
    ``username``, ``login``; nbgrader's ``students.csv`` has ``id``), that column; otherwise the
    first column of every line. Blank lines and lines starting with ``#`` are skipped, spaces
    around an id are not part of it. The ids are compared with the folder names exactly.
    Raises FileNotFoundError, or ValueError for an empty roster or an id no folder can have.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"roster {str(path)!r} does not exist; pass a CSV file of student ids")
    if path.stat().st_size > MAX_ROSTER_BYTES:
        raise ValueError(f"roster {str(path)!r} is over {MAX_ROSTER_BYTES >> 20} MB: not a list of student ids")
    rows = [row for row in csv.reader(path.read_text(encoding="utf-8-sig").splitlines())
            if row and any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#")]
    header = [cell.strip().lower() for cell in rows[0]] if rows else []
    column = next((header.index(name) for name in _ID_COLUMNS if name in header), None)
    ids: list[str] = []
    for row in rows[1:] if column is not None else rows:
        value = row[column or 0].strip() if len(row) > (column or 0) else ""
        if not value:
            continue
        if "/" in value or "\0" in value or value in (".", ".."):
            raise ValueError(f"roster {str(path)!r}: {value!r} cannot be a folder name, so no student has it")
        if value not in ids:
            ids.append(value)
    if not ids:
        raise ValueError(f"roster {str(path)!r} lists no student id (one per line, or a column named 'id')")
    return ids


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


NOT_A_FOLDER = ("directly in the submissions folder, not in a student's folder: nobody's submission, not graded "
                "and left alone (hand in SUBMISSIONS/<student>/NN_name.ipynb)")


class _Search:
    """One :func:`find_submissions`: the candidate files per student and notebook, and what was skipped.

    A candidate is ``(rank, path)``; ``rank`` orders the candidates of one notebook (newest first).
    """

    def __init__(self, root: Path, known: set[str], roster: list[str] | None) -> None:
        self.root, self.known = root, known
        self.roster = None if roster is None else set(roster)
        self.candidates: dict[str, dict[str, list[tuple]]] = {}
        self.ignored: list[dict] = []

    def skip(self, student: str | None, path: Path, why: str, **extra: object) -> None:
        self.ignored.append({"student": student, "path": str(path), "why": why, **extra})

    def consider(self, student: str, path: Path, name: str, checkpoint: bool) -> None:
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
            self.candidates.setdefault(student, {}).setdefault(stem, []).append((rank, path))

    def add(self, entry: os.DirEntry) -> None:
        """One entry of the submissions folder: a student's folder (or a link named like one), or anything else."""
        if entry.name.startswith("."):
            return
        path = Path(entry.path)
        is_dir = entry.is_dir(follow_symlinks=False)
        folder_like = is_dir or (entry.is_symlink() and not entry.name.lower().endswith(".ipynb"))
        if not folder_like:
            if entry.name.lower().endswith(".ipynb") or entry.is_symlink():
                self.skip(None, path, f"a file {NOT_A_FOLDER}")
            return
        if self.roster is not None and entry.name not in self.roster:
            self.skip(None, path, self._not_on_roster(entry.name))
            return
        student = student_label(entry.name)
        self.candidates.setdefault(student, {})
        if not is_dir:
            self.skip(student, path, "symbolic link: not graded (submit the files themselves)")
            return
        for here, dirs, files in _walk(path, lambda where, why: self.skip(student, where, why)):
            in_checkpoints = ".ipynb_checkpoints" in here.relative_to(path).parts
            for name in sorted(files + [d for d in dirs if d.lower().endswith(".ipynb")]):
                self.consider(student, here / name, name, in_checkpoints)

    def _not_on_roster(self, name: str) -> str:
        why = "not on the roster: nobody's submission, not graded and left alone"
        alike = sorted(r for r in self.roster if _skeleton(r) == _skeleton(name))
        if alike:
            why += (f" (the roster has {', '.join(student_label(r) for r in alike)}, which looks the same but is "
                    "another name: rename the folder if it is that student's)")
        return why

    def add_absent(self, roster: list[str]) -> None:
        """A row for every roster id without a folder."""
        for student_id in roster:
            student = student_label(student_id)
            if student not in self.candidates:
                self.candidates[student] = {}
                self.skip(student, self.root / student_id, f"no submission (no folder {student}/ in the "
                                                           "submissions folder)")

    def choose(self) -> dict[str, dict[str, Path]]:
        """Student -> {notebook stem -> the file graded}: the newest of the student's files for each notebook
        (a checkpoint only when there is nothing else); the others are listed."""
        found: dict[str, dict[str, Path]] = {}
        for student, stems in self.candidates.items():
            found[student] = {}
            for stem, options in stems.items():
                options.sort(key=lambda item: item[0], reverse=True)
                for _, other in options[1:]:
                    self.skip(student, other, f"another file for {stem} was graded: {options[0][1]} (the newest)")
                found[student][stem] = options[0][1]
        return found


def find_submissions(submissions_dir: str | Path, notebooks: list[str],
                     roster: list[str] | None = None) -> tuple[dict[str, dict[str, Path]], list[dict]]:
    """Map student -> {notebook stem -> submitted file}; also the files that were skipped.

    Every folder of ``submissions_dir`` is a student, keyed by :func:`student_label` of its
    name, even one with no gradable notebook (then ``{}``; the reasons are in ``ignored``, each
    with its ``student``). With ``roster`` (ids, :func:`read_roster`) only folders named exactly
    like an id are students, and every id without a folder is one with ``{}`` and the note
    ``no submission``. Anything else in ``submissions_dir`` (a file, a folder not on the roster)
    is listed in ``ignored`` with ``"student": None`` and never changes a row. Only regular
    files are graded: symbolic links (to a classmate's work, to ``/etc/passwd``), folders, FIFOs
    and devices with a notebook's name are skipped with the reason. ``NAME (1).ipynb``,
    ``NAME-Copy1`` and ``.ipynb_checkpoints/NAME-checkpoint.ipynb`` count as ``NAME``; within
    one folder (the student's own files) the most recently modified file for a notebook is
    graded (a checkpoint only when there is nothing else), the others are listed.

    Raises FileNotFoundError when the folder does not exist and ValueError when it holds no
    student at all.
    """
    root = Path(submissions_dir)
    if not root.is_dir():
        raise FileNotFoundError(
            f"submissions folder {str(root)!r} does not exist; pass the folder holding one folder per student")
    search = _Search(root, set(notebooks), roster)
    with os.scandir(root) as entries:
        for entry in sorted(entries, key=lambda e: e.name):
            search.add(entry)
    if roster is not None:
        search.add_absent(roster)
    found = search.choose()
    if not found:
        raise ValueError(
            f"no submissions found in {str(root)!r}: expected one folder per student, STUDENT/NN_name.ipynb, "
            f"for course notebooks {sorted(search.known)}")
    return found, search.ignored


def student_folder(path: Path, root: Path) -> Path | None:
    """The student's own submission folder in ``root`` holding ``path`` (None for a file directly in ``root``)."""
    try:
        parts = path.relative_to(root).parts
    except ValueError:
        return None
    return root / parts[0] if len(parts) > 1 else None
