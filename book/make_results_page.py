"""Write the book's appendix, every result file as it is, into ``book/_generated/all-results.md``.

The pages before it quote the result files (``book/render_pages.py`` renders them from
``book/pages/``); this page shows the files themselves, so that a reader can look anything up
and a new result appears in the book without anyone editing a page. One folded section per
folder of ``results/`` (a ``{dropdown}``, closed), and in it each file:

* ``*.png``, ``*.svg``, ``*.jpg`` -- shown as figures, captioned with their path;
* ``*.json`` -- one record (an object) or a list of records, shown as a table;
* ``*.jsonl`` -- records one after another (one per line, or pretty-printed one after
  another), shown as a table with one row per record.

Nested objects become dotted columns (``env.seed``), long lists are summarised as their length
and last value; a few wide records are shown transposed, long tables by their last rows. Files
git ignores (``runs/`` scratch output) are left out, so the page is the same on every checkout.
Files it cannot read are listed with the reason instead of failing the build.

It runs by itself at every ``jupyter-book build book/`` (a Sphinx local extension in
``_config.yml``, hooked on ``builder-inited``) and writes only into ``book/_generated/``, which
git ignores: a build leaves a checkout clean. By hand: ``.venv/bin/python book/make_results_page.py``.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

BOOK = Path(__file__).resolve().parent
ROOT = BOOK.parent
RESULTS = ROOT / "results"
PAGE = BOOK / "_generated" / "all-results.md"  #: git-ignored, like everything in book/_generated/
FIGURE_SUFFIXES = (".png", ".svg", ".jpg", ".jpeg")
TABLE_SUFFIXES = (".json", ".jsonl")
MAX_LIST = 6  #: lists longer than this are summarised in a table cell
MAX_ROWS = 20  #: longer tables show their last MAX_ROWS records
WIDE = 8  #: a few records with more columns than this are shown transposed (one column each)

INTRO = """\
# Appendix: every result file

Every figure and JSON record in `results/`, as it is. The {doc}`../results` and
{doc}`../measurements` pages say what the important ones mean and which command wrote them;
here you can look up any of them. Each folder is folded: open it to see its files. A folder
with a `README.md` (in the repository) explains its files there.
"""


def read_records(path: Path) -> list[dict]:
    """The records of a ``.json`` / ``.jsonl`` file as a list of dicts.

    ``.json``: an object (one record) or a list of objects. ``.jsonl``: objects one after
    another, one per line or pretty-printed across lines. Raises ValueError otherwise.
    """
    text = Path(path).read_text()
    decoder = json.JSONDecoder()
    values, pos = [], 0
    while True:
        while pos < len(text) and text[pos].isspace():
            pos += 1
        if pos >= len(text):
            break
        try:
            value, pos = decoder.raw_decode(text, pos)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path.name}: not JSON at line {err.lineno}: {err.msg}") from None
        values.append(value)
    if len(values) == 1 and isinstance(values[0], list):
        values = values[0]
    if not values or not all(isinstance(v, dict) for v in values):
        raise ValueError(f"{path.name}: expected JSON objects (records), got "
                         f"{sorted({type(v).__name__ for v in values}) or 'nothing'}")
    return values


def flatten(record: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; an empty nested object is dropped."""
    flat = {}
    for key, value in record.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def cell(value) -> str:
    """One table cell: numbers to 4 significant digits, long lists summarised, pipes escaped."""
    if isinstance(value, bool) or value is None:
        text = str(value)
    elif isinstance(value, float):
        text = f"{value:.4g}"
    elif isinstance(value, list) and len(value) > MAX_LIST:
        last = value[-1]
        text = f"{len(value)} values, last {cell(last) if not isinstance(last, list) else '…'}"
    elif isinstance(value, (list, dict)):
        text = json.dumps(value)
    else:
        text = str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def table(records: list[dict]) -> str:
    """A Markdown table, one row per record, columns in order of first appearance; a few wide
    records are transposed (one column per record), and only the last MAX_ROWS rows shown."""
    rows = [flatten(r) for r in records]
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    note = ""
    if len(rows) > MAX_ROWS:
        note = f"\n\n*{len(rows)} records; the last {MAX_ROWS} are shown.*"
        rows = rows[-MAX_ROWS:]
    if len(columns) > WIDE and len(rows) <= 4:
        heads = ["field"] + [f"record {i + 1}" for i in range(len(rows))] if len(rows) > 1 else ["field", "value"]
        lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        lines += ["| " + " | ".join([cell(c)] + [cell(row.get(c, "")) for row in rows]) + " |" for c in columns]
        return "\n".join(lines) + note
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(row.get(c, "")) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + note


def git_ignored(paths: list[Path], root: Path = ROOT) -> set[Path]:
    """The paths git ignores in ``root``'s checkout (none when it is not a checkout)."""
    import subprocess

    if not paths:
        return set()
    try:
        res = subprocess.run(["git", "-C", str(root), "check-ignore", "--stdin"], capture_output=True, text=True,
                             input="\n".join(str(p) for p in paths), timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return set()
    if res.returncode not in (0, 1):  # 128: not a git checkout
        return set()
    return {Path(line) for line in res.stdout.splitlines() if line}


def section_title(folder: Path, results: Path) -> str:
    rel = folder.relative_to(results)
    return "`results/` (top level)" if rel == Path(".") else f"`results/{rel.as_posix()}/`"


def _file_block(path: Path, results: Path, page: Path) -> str:
    """One file of the appendix: a figure, or the path and its records as a table."""
    rel = path.relative_to(results).as_posix()
    link = Path(os.path.relpath(path, page.parent)).as_posix()
    if path.suffix.lower() in FIGURE_SUFFIXES:
        return f"```{{figure}} {link}\n:alt: {rel}\n:width: 90%\n\n`results/{rel}`\n```\n"
    try:
        records = read_records(path)
    except (ValueError, OSError, UnicodeDecodeError) as err:
        return f"**`results/{rel}`**: *could not read this file: {err}*\n"
    return f"**`results/{rel}`**\n\n{table(records)}\n"


def render(results: Path = RESULTS, page: Path = PAGE) -> str:
    """The Markdown of the appendix; paths are written relative to ``page``."""
    results, page = Path(results), Path(page)
    parts = [INTRO]
    files = sorted(p for p in results.rglob("*") if p.is_file() and not p.name.startswith(".")
                   and p.suffix.lower() in FIGURE_SUFFIXES + TABLE_SUFFIXES) if results.is_dir() else []
    files = [p for p in files if p not in git_ignored(files, results)]
    if not files:
        parts.append("No results yet: `results/` holds no figures or JSON records.\n")
        return "\n".join(parts)
    by_folder: dict[Path, list[Path]] = {}
    for path in files:
        by_folder.setdefault(path.parent, []).append(path)
    for folder in sorted(by_folder, key=lambda f: (f != results, f.as_posix())):
        n = len(by_folder[folder])
        readme = " (explained in its `README.md`)" if (folder / "README.md").is_file() else ""
        parts.append(f"::::{{dropdown}} {section_title(folder, results)}: {n} file{'s' * (n != 1)}{readme}\n")
        parts += [_file_block(path, results, page) for path in by_folder[folder]]
        parts.append("::::\n")
    return "\n".join(parts)


def write_page(results: Path = RESULTS, page: Path = PAGE) -> bool:
    """Write the page if its content changed; True when it was written."""
    text = render(results, page)
    page = Path(page)
    if page.is_file() and page.read_text() == text:
        return False
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(text)
    return True


def _on_builder_inited(app) -> None:
    write_page(Path(app.srcdir).parent / "results", Path(app.srcdir) / PAGE.relative_to(BOOK))


def setup(app):
    """Sphinx hook (``sphinx: local_extensions`` in ``_config.yml``): write the appendix first."""
    app.connect("builder-inited", _on_builder_inited)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    changed = write_page()
    print(f"[book] {PAGE.relative_to(ROOT)} {'written' if changed else 'unchanged'}")
    sys.exit(0)
