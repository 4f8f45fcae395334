"""The course book (``book/``): its lesson copies are current, it builds offline without
running a notebook, with no warnings, and every page, figure and internal link is there.

The build runs on a copy of ``book/`` (plus ``README.md``, which the set-up page includes, and
``results/``, which the pages read) in a temporary folder, with one extra made-up result figure
and record, to check the appendix of every result file picks up new files by itself, and that
the build writes nothing but its output and the git-ignored ``book/_generated/``.
"""
import hashlib
import base64
import json
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"
sys.path.insert(0, str(BOOK))
import lessons  # noqa: E402  (book/lessons.py)
import make_results_page  # noqa: E402  (book/make_results_page.py)

JUPYTER_BOOK = Path(sys.executable).with_name("jupyter-book")
PAGES = ["intro", "setup", "results", "measurements", "sweeps", "instructor-guide", "glossary",
         "_generated/all-results"]
APPENDIX = "_generated/all-results"  #: the page make_results_page.py writes at build time
# A 1 x 1 PNG: the made-up learning curve added to the copied results/.
TINY_PNG = base64.b64decode(
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNk+M9QDwADhgGAWjR9awAAAABJRU5ErkJggg==")


class _Refs(HTMLParser):
    """Collects href/src targets and element ids of one HTML page."""

    def __init__(self):
        super().__init__()
        self.refs, self.ids, self.imgs = [], set(), []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if attrs.get("id"):
            self.ids.add(attrs["id"])
        if tag == "a" and attrs.get("name"):
            self.ids.add(attrs["name"])
        for key in ("href", "src"):
            if attrs.get(key):
                self.refs.append((tag, attrs[key]))
        if tag == "img" and attrs.get("src"):
            self.imgs.append(attrs["src"])


def _parse(path: Path) -> _Refs:
    parser = _Refs()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def test_lesson_copies_are_current():
    stale = lessons.stale_lessons()
    assert not stale, (f"book/lessons/ is out of date for {stale}: run "
                       "`bash scripts/execute_solutions.sh --stale` and commit book/lessons/")


def test_prose_only_updates_markdown_and_refuses_code_changes(tmp_path):
    """``--prose-only`` swaps the copy's markdown and sha for the solution's, keeps its outputs,
    and refuses a lesson whose code changed (its outputs would be stale)."""
    import nbformat
    from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

    solution, copies = tmp_path / "07_x.ipynb", tmp_path / "lessons"
    copies.mkdir()
    executed = new_notebook(cells=[new_markdown_cell("old prose"), new_code_cell("print(1)")])
    executed.cells[1].outputs = [new_output("stream", name="stdout", text="1\n")]
    executed.metadata["leo_book"] = {"source_sha1": "old", "quick_mode": False}
    nbformat.write(executed, copies / solution.name)
    nbformat.write(new_notebook(cells=[new_markdown_cell("new prose"), new_code_cell("print(1)")]), solution)
    lessons.update_prose(solution, copies)
    updated = nbformat.read(copies / solution.name, as_version=4)
    assert updated.cells[0].source == "new prose" and updated.cells[1].outputs[0].text == "1\n"
    assert updated.metadata.leo_book.source_sha1 == lessons.source_sha1(nbformat.read(solution, as_version=4))
    assert updated.metadata.leo_book.quick_mode is False
    nbformat.write(new_notebook(cells=[new_markdown_cell("new prose"), new_code_cell("print(2)")]), solution)
    with pytest.raises(ValueError, match="07_x.ipynb: its code cells differ.*re-execute it"):
        lessons.update_prose(solution, copies)
    assert nbformat.read(copies / solution.name, as_version=4).cells[1].source == "print(1)"


def test_full_mode_lessons_were_run_in_full_mode():
    """Lessons whose quick mode compares nothing (04, 07) are shown as a student runs them."""
    for path in sorted(lessons.LESSONS.glob("*.ipynb")):
        meta = json.loads(path.read_text())["metadata"]["leo_book"]
        assert meta["quick_mode"] is (path.name not in lessons.FULL_MODE), (
            f"{path.name} was executed with quick_mode={meta['quick_mode']}: run "
            f"`.venv/bin/python book/lessons.py --timeout 3600 solutions/{path.name}`")


def test_lesson_copies_have_outputs_and_no_widget_state():
    for path in sorted(lessons.LESSONS.glob("*.ipynb")):
        nb = json.loads(path.read_text())
        assert "widgets" not in nb["metadata"], f"{path.name} carries widget state"
        outputs = [o for c in nb["cells"] if c["cell_type"] == "code" for o in c.get("outputs", [])]
        assert outputs, f"{path.name} has no outputs: was it executed?"
        assert not [o for o in outputs if o["output_type"] == "error"], f"{path.name} has an error output"
        assert not [o for o in outputs if lessons.WIDGET_MIME in o.get("data", {})], \
            f"{path.name} still has a widget output a static page cannot show"


def test_appendix_reads_every_record(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "a.json").write_text(json.dumps([{"agent": "LEO", "success": 0.9, "env": {"seed": 1}}]))
    (tmp_path / "b.jsonl").write_text('{"x": 1}\n{"x": 2, "curve": [1, 2, 3, 4, 5, 6, 7, 8]}\n')
    (tmp_path / "broken.json").write_text("{not json")
    (tmp_path / "c.png").write_bytes(TINY_PNG)
    text = make_results_page.render(tmp_path, tmp_path / "page.md")
    assert "| agent | success | env.seed |" in text and "| LEO | 0.9 | 1 |" in text
    assert "8 values, last 8" in text
    assert "could not read this file: broken.json" in text
    assert "```{figure} c.png" in text
    top, sub = text.index("::::{dropdown} `results/` (top level): 3 files"), text.index("::::{dropdown} `results/sub/`")
    assert top < sub and text.count("::::{dropdown}") == 2 and text.count("\n::::\n") == 2
    wide = make_results_page.table([{f"k{i}": i for i in range(12)}])
    assert wide.splitlines()[0] == "| field | value |" and "| k11 | 11 |" in wide
    long = make_results_page.table([{"step": i} for i in range(50)])
    assert "50 records; the last 20" in long and "| 49 |" in long and "| 0 |" not in long
    with pytest.raises(ValueError, match="expected JSON objects"):
        (tmp_path / "list.json").write_text("[1, 2]")
        make_results_page.read_records(tmp_path / "list.json")


def _digests(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def built_book(tmp_path_factory):
    """Build a copy of the book (with one extra made-up result) into a temporary folder."""
    if not JUPYTER_BOOK.exists():
        pytest.skip(f"jupyter-book is not installed next to {sys.executable} (pip install -e '.[book]')")
    work = tmp_path_factory.mktemp("book")
    shutil.copytree(BOOK, work / "book", ignore=shutil.ignore_patterns("_build", "__pycache__", ".ipynb_checkpoints"))
    shutil.copy(ROOT / "README.md", work / "README.md")
    if (ROOT / "results").is_dir():
        shutil.copytree(ROOT / "results", work / "results")
    extra = work / "results" / "zz_book_test"
    extra.mkdir(parents=True)
    (extra / "learning_curve.png").write_bytes(TINY_PNG)
    (extra / "summary.json").write_text(json.dumps({"agent": "book-test", "success_rate": 0.5}))
    (extra / "log.jsonl").write_text("".join(json.dumps({"step": 100 * k, "eval_success": k / 4, "loss": None}) + "\n"
                                             for k in range(5)))
    before = _digests(work)
    out = work / "out"
    res = subprocess.run([str(JUPYTER_BOOK), "build", str(work / "book"), "--path-output", str(out), "-W", "-q"],
                         cwd=work, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"book build failed:\n{res.stdout[-6000:]}\n{res.stderr[-4000:]}"
    html = out / "_build" / "html"
    assert html.is_dir(), res.stdout[-3000:]
    after = _digests(work)
    written = sorted(k for k in after if before.get(k) != after[k] and not k.startswith(("out/", "book/_generated/")))
    assert not written, f"the build wrote outside its output and book/_generated/ (a clean clone gets dirty): {written}"
    return work, html


@pytest.mark.slow
def test_every_page_and_lesson_is_built(built_book):
    work, html = built_book
    expected = PAGES + [f"lessons/{p.stem}" for p in sorted((work / "book" / "lessons").glob("*.ipynb"))]
    assert len(expected) >= len(PAGES) + 3
    missing = [name for name in expected if not (html / f"{name}.html").is_file()]
    assert not missing, f"pages missing from the build: {missing}"
    assert (html / "index.html").is_file()
    # Every lesson is reachable from the navigation of the front page.
    front = _parse(html / "intro.html")
    for name in expected:
        if name != "intro":
            assert any(urlsplit(r).path.endswith(f"{name}.html") for _, r in front.refs), f"{name} not linked from intro"


@pytest.mark.slow
def test_lesson_figures_are_in_the_build(built_book):
    work, html = built_book
    for path in sorted((work / "book" / "lessons").glob("*.ipynb")):
        nb = json.loads(path.read_text())
        n_pictures = sum("image/png" in o.get("data", {}) for c in nb["cells"] if c["cell_type"] == "code"
                         for o in c.get("outputs", []))
        page = html / "lessons" / f"{path.stem}.html"
        imgs = [s for s in _parse(page).imgs if "_images/" in s]
        assert len(imgs) >= n_pictures > 0, f"{page.name}: {len(imgs)} pictures for {n_pictures} image outputs"
        for src in imgs:
            target = (page.parent / unquote(urlsplit(src).path)).resolve()
            assert target.is_file() and target.stat().st_size > 0, f"{page.name}: picture {src} missing"


@pytest.mark.slow
def test_appendix_shows_every_result(built_book):
    work, html = built_book
    page = html / f"{APPENDIX}.html"
    text = page.read_text(encoding="utf-8")
    results = work / "results"
    for path in sorted(results.rglob("*")):
        rel = path.relative_to(results).as_posix()
        if path.suffix in (".json", ".jsonl"):
            assert f"results/{rel}" in text, f"the appendix does not show {rel}"
    imgs = [s for s in _parse(page).imgs]
    n_figures = len([p for p in results.rglob("*") if p.suffix.lower() in make_results_page.FIGURE_SUFFIXES])
    assert len(imgs) >= n_figures >= 1
    for src in imgs:
        assert (page.parent / unquote(urlsplit(src).path)).resolve().is_file(), f"appendix figure {src} missing"
    assert "book-test" in text and "success_rate" in text and "results/zz_book_test/log.jsonl" in text
    assert "<details" in text  # folded


@pytest.mark.slow
def test_results_page_shows_the_figure_and_a_table_per_task(built_book):
    _, html = built_book
    page = html / "results.html"
    text = page.read_text(encoding="utf-8")
    imgs = [s for s in _parse(page).imgs if "paper_figure" in s]
    assert imgs and all((page.parent / unquote(urlsplit(s).path)).resolve().is_file() for s in imgs)
    assert text.count("<table") >= 6  # one per task and HB4's kinds of run
    assert "Learning curve drawn from" not in text and "All result files" not in text


@pytest.mark.slow
def test_internal_links_resolve(built_book):
    _, html = built_book
    broken, checked, ids = [], 0, {}
    # The theme's template fragments under _static/ are not pages.
    pages = [p for p in sorted(html.rglob("*.html")) if p.relative_to(html).parts[0] not in ("_static", "_sources")]
    for page in pages:
        ids[page.resolve()] = _parse(page).ids
    for page in pages:
        for tag, ref in _parse(page).refs:
            parts = urlsplit(ref)
            if parts.scheme or ref.startswith("//"):
                continue  # external (https:, mailto:, data:, javascript:)
            target = page if not parts.path else (page.parent / unquote(parts.path)).resolve()
            if target.is_dir():
                target = target / "index.html"
            checked += 1
            if not target.exists():
                broken.append(f"{page.relative_to(html)}: <{tag}> {ref}")
            elif parts.fragment and target.suffix == ".html" and target.resolve() in ids:
                if unquote(parts.fragment) not in ids[target.resolve()]:
                    broken.append(f"{page.relative_to(html)}: <{tag}> {ref} (no such anchor)")
    assert checked > 50
    assert not broken, "broken internal links:\n" + "\n".join(broken[:40])
