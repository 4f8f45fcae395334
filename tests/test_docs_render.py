"""The README, CONTRIBUTING and the book's measured pages say what their result files say now.

They are rendered from ``book/pages/*.in`` by ``book/render_pages.py``: every figure they quote
is read from a file in ``results/``. These tests render each page again and compare it with the
committed file, so a changed result file or a hand edit of a rendered page fails here until
``.venv/bin/python book/render_pages.py`` is run; and no page carries an issue number or the
history of the work. Fast: no notebook, no book build.
"""
import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "book"))
import render_pages  # noqa: E402  (book/render_pages.py)

#: the README's two commands, exactly: CI runs the second one (.ci/run)
MAIN_JOB = "bash scripts/setup.sh && .venv/bin/leo demo"
TEST_COMMAND = "bash scripts/setup.sh && .venv/bin/python -m pytest -q -n 2 --dist loadfile"
README_LINES = 150  #: a README read in three minutes


@pytest.mark.parametrize("target", sorted(render_pages.TARGETS))
def test_committed_page_equals_its_rendering(target):
    committed = (ROOT / target).read_text(encoding="utf-8")
    assert committed == render_pages.render(target), (
        f"{target} differs from its rendering from book/pages/{render_pages.TARGETS[target]} and results/: "
        "run `.venv/bin/python book/render_pages.py` and commit what it wrote (edit the template, not the page)")


@pytest.mark.parametrize("page", sorted(render_pages.HAND_WRITTEN))
def test_hand_written_pages_carry_no_issue_numbers_or_history(page):
    render_pages.refuse_history((ROOT / page).read_text(encoding="utf-8"), page)


def test_issue_numbers_and_history_are_refused():
    for text in ("the trial of #19", "since 2026-12-17 a pair counts", "see issue 9", "in sitting 3",
                 "an earlier fp32 run was in fact bf16"):
        with pytest.raises(ValueError, match="issue number or the history"):
            render_pages.refuse_history(f"line one\n{text}\n", "page.md")
    render_pages.refuse_history("colour #1f77b4, [a link](#the-figure), results/runs/x#2", "page.md")


def test_readme_is_short_and_keeps_its_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_LINES
    lines = [line.strip() for line in text.splitlines()]
    assert MAIN_JOB in lines and TEST_COMMAND in lines
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text()
    for link in ("CONTRIBUTING.md", "book/results.md", "book/measurements.md", "book/glossary.md",
                 "book/instructor-guide.md"):
        assert f"({link})" in text and (ROOT / link).is_file(), link


def _results_copy(tmp_path: Path) -> Path:
    """A repository copy with the templates and the result files the pages read (no weights)."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "results", root / "results",
                    ignore=shutil.ignore_patterns("checkpoints", "snapshots", ".tune", "*.pt", "*.npz", "*.png"))
    return root


def test_fp32_demo_says_not_measured_yet_until_its_record_exists(tmp_path):
    root = _results_copy(tmp_path)
    fp32 = root / render_pages.Sources.DEMO_FP32
    fp32.unlink(missing_ok=True)
    table = render_pages.Sources(root).demo_table()
    assert f"| no native bf16 (fp32) | {render_pages.NOT_MEASURED} |" in table
    record = json.loads((root / render_pages.Sources.DEMO).read_text())
    fp32.write_text(json.dumps({**record, "wall_s_total": 321.4, "train_seconds": 300.2, "cpu": "fp32 (no native bf16)"}))
    table = render_pages.Sources(root).demo_table()
    assert "| no native bf16 (fp32) | 321 s | 300 s |" in table and render_pages.NOT_MEASURED not in table
    readme = render_pages.render("README.md", root)
    assert "| no native bf16 (fp32) | 321 s |" in readme


def test_a_changed_result_file_changes_the_page_and_a_missing_one_names_itself(tmp_path):
    root = _results_copy(tmp_path)
    path = root / "results" / "bench_course_quick.json"
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "total_s": 4321.0}))
    assert "took\n4321 s on a" in render_pages.render("CONTRIBUTING.md", root)
    path.unlink()
    with pytest.raises(ValueError, match="bench_course_quick.json"):
        render_pages.render("CONTRIBUTING.md", root)


def test_the_results_page_has_a_section_a_paragraph_and_a_table_per_task():
    text = (ROOT / "book" / "results.md").read_text(encoding="utf-8")
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    for task in ("BS", "HB1", "HB2", "HB3", "HB4"):
        assert f"## {task}: " in "\n".join(headings)
        section = text.split(f"## {task}: ")[1].split("\n## ")[0]
        assert "Measured: " in section and "| curve | seeds |" in section
    assert "```{figure} ../results/paper_figure.png" in text and "leo figure results/sweeps/paper_figure_2core \\" in text
