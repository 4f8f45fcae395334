"""`leo figure`: the paper's five panels and its table against the authors' curves; the book's
results page opens with them. Made-up logs and abstractor checkpoints (no training)."""
import dataclasses
import json
import sys
from pathlib import Path

import pytest

from leo_tutorial.figure import (EXPECTED, FAINT, authors_match, curve_label, load_authors, paper_figure,
                                 paper_table, run_dirs_of, table_markdown)
from leo_tutorial.training import TrainConfig, load_config

ROOT = Path(__file__).resolve().parents[1]
NO_RUN = "no run of ours (the authors' curves only)"


def _run(folder: Path, success: list[float], every: int = 500, test: float | None = None, **options) -> Path:
    folder.mkdir(parents=True)
    config = TrainConfig(**options, out=str(folder))
    (folder / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    rows = [dict(step=every * k, env_steps=5 * every * k, eval_success=v, wall_time=float(k))
            for k, v in enumerate(success)]
    (folder / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if test is not None:
        (folder / "test_eval.json").write_text(json.dumps({"success_rate": test, "episodes": 100, "seed": 2000000}))
    return folder


def _abstractor(path: Path, **meta) -> str:
    import torch

    torch.save({"meta": {"task": "HB4", **meta}}, path)
    return str(path)


@pytest.fixture()
def runs(tmp_path):
    """Two run folders: a sweep with HB1 runs, and HB4 runs whose abstractors saw different data."""
    sweep = tmp_path / "sweep"
    common = dict(task="HB1", preset="cpu-film", demos=5)
    _run(sweep / "a", [0.0, 0.6, 0.9, 0.9, 0.9, 0.9, 1.0], test=0.93, agent="leo-sdqfd", abstractor="invariant",
         seed=0, **common)
    _run(sweep / "b", [0.0, 0.4, 0.7], agent="leo-sdqfd", abstractor="invariant", seed=1, **common)
    _run(sweep / "c", [0.0, 0.0, 0.1, 0.1, 0.1, 0.1, 0.2], agent="sdqfd", seed=0, **common)
    expert = _abstractor(tmp_path / "expert.pt")
    near = _abstractor(tmp_path / "near.pt", near_miss_episodes=10)
    off = _abstractor(tmp_path / "off.pt", near_miss_episodes=10, perturbed_episodes=10)
    on = _abstractor(tmp_path / "on.pt", near_miss_episodes=10, visited_states=50)
    hb4 = dict(task="HB4", agent="leo-sdqfd", demos=25, preset="cpu-film-wide", abstractor="invariant")
    _run(tmp_path / "hb4" / "committee", [0.0, 0.5, 0.8], abstractor_path=f"{expert},{near},{off}", **hb4)
    _run(tmp_path / "hb4" / "on", [0.0, 0.3, 0.6], abstractor_path=on, **hb4)
    _run(tmp_path / "hb4" / "expert", [0.0, 0.1, 0.2], abstractor_path=expert, **hb4)
    _run(tmp_path / "hb4" / "true", [0.0, 0.7, 0.9], **{**hb4, "abstractor": "true"})
    authors = tmp_path / "authors.csv"
    authors.write_text("task,agent,x,env_steps,mean,sem,n_seeds\n"
                       "HB1,LEO-SDQfD-5 [cnn abstractor],500,2500,0.9,0.05,4\n"
                       "HB1,LEO-SDQfD-5 [cnn abstractor],1000,5000,0.95,0.01,4\n"
                       "HB1,LEO-SDQfD-5 [cnn abstractor],3000,15000,0.97,0.01,4\n"
                       "HB1,LEO-SDQfD-5 [cnn abstractor],10000,50000,0.99,0.01,4\n"
                       "HB1,SDQfD-5,500,2500,0.2,0.1,4\nHB1,SDQfD-5,1000,5000,0.3,,1\n"
                       "HB2,DQN-0,500,2500,0.0,0.0,4\nHB2,DQN-0,10000,50000,0.1,0.0,4\n"
                       "HB4,LEO-SDQfD-25,500,2500,0.6,0.1,4\nHB4,LEO-SDQfD-25,25000,125000,0.9,0.1,4\n")
    return tmp_path, sweep, tmp_path / "hb4", authors


def _dashed(ax, alpha=None) -> list:
    """The authors' lines of a panel: dashed, of that alpha (None: drawn normally)."""
    return [line for line in ax.get_lines() if line.get_linestyle() == "--" and line.get_alpha() == alpha]


def _labelled(lines) -> dict:
    return {line.get_label(): line for line in lines if not line.get_label().startswith("_")}


def test_figure_has_five_panels_whatever_runs_exist(runs):
    tmp_path, sweep, hb4, authors_csv = runs
    fig = paper_figure(run_dirs_of([sweep, hb4]), load_authors(authors_csv))
    assert [ax.get_title() for ax in fig.axes[:5]] == \
        [f"BS: {NO_RUN}", "HB1", f"HB2: {NO_RUN}", f"HB3: {NO_RUN}", "HB4"]
    assert not fig.axes[5].axison and fig.axes[5].get_legend() is not None  # the line styles' legend
    hb1 = fig.axes[1]
    assert {line.get_label() for line in hb1.get_lines() if line.get_linestyle() == "-"} == \
        {"LEO-SDQfD-5 (n=2)", "SDQfD-5 (n=1)"}
    only_hb1 = paper_figure(run_dirs_of([sweep / "c"]), load_authors(authors_csv))
    assert [ax.get_title() for ax in only_hb1.axes[:5]] == \
        [f"BS: {NO_RUN}", "HB1", f"HB2: {NO_RUN}", f"HB3: {NO_RUN}", f"HB4: {NO_RUN}"]


def test_authors_curve_is_normal_to_our_last_update_and_faint_for_its_full_length(runs):
    tmp_path, sweep, hb4, authors_csv = runs
    fig = paper_figure(run_dirs_of([sweep, hb4]), load_authors(authors_csv))
    hb1, hb2, hb4_panel = fig.axes[1], fig.axes[2], fig.axes[4]
    normal = _labelled(_dashed(hb1))["authors: LEO-SDQfD-5 [cnn abstractor]"]
    assert list(normal.get_xdata()) == [500, 1000, 3000]  # our last update in HB1: SDQfD-5 at 3000
    faint = [line for line in _dashed(hb1, alpha=FAINT) if line.get_color() == normal.get_color()]
    assert len(faint) == 1 and list(faint[0].get_xdata()) == [500, 1000, 3000, 10000]
    ours = next(line for line in hb1.get_lines() if line.get_label() == "LEO-SDQfD-5 (n=2)")
    assert normal.get_color() == ours.get_color()
    # a cell of the paper we did not run, in a panel without runs of ours: faint only, full length
    assert _dashed(hb2) == [] and list(_labelled(_dashed(hb2, alpha=FAINT))) == ["authors: DQN-0 (not run by us)"]
    assert list(_labelled(_dashed(hb4_panel))["authors: LEO-SDQfD-25"].get_xdata()) == [500]  # ours end at 1000


def test_hb4_curves_say_what_their_abstractor_was_trained_on(runs, tmp_path):
    _, sweep, hb4, authors_csv = runs
    labels = {folder.name: curve_label(load_config(folder)) for folder in hb4.iterdir()}
    assert labels == {
        "committee": "LEO-SDQfD-25: committee: expert + near-miss + off-path (simulator labels) {cpu-film-wide}",
        "on": "LEO-SDQfD-25: on-policy (simulator labels) {cpu-film-wide}",
        "expert": "LEO-SDQfD-25: expert states only (paper) {cpu-film-wide}",
        "true": "LEO-SDQfD-25: true abstract state {cpu-film-wide}"}
    assert curve_label(load_config(sweep / "a")) == "LEO-SDQfD-5"  # other tasks: train.run_label's words
    wrong = _abstractor(tmp_path / "wrong.pt", wrong_stack_episodes=10)  # labelled by construction (#21)
    expert_only = dataclasses.replace(load_config(hb4 / "expert"), abstractor_path=f"{wrong},{wrong}")
    assert curve_label(expert_only) == \
        "LEO-SDQfD-25: committee: wrong-stack + wrong-stack (expert observations only) {cpu-film-wide}"
    gone = dataclasses.replace(load_config(hb4 / "expert"), abstractor_path=str(tmp_path / "gone.pt"))
    assert curve_label(gone).startswith("LEO-SDQfD-25: abstractor checkpoint not found (")
    fig = paper_figure(run_dirs_of([hb4]), load_authors(authors_csv))
    legend = [" ".join(t.get_text().split()) for t in fig.axes[4].get_legend().get_texts()]
    assert {f"{label} (n=1)" for label in labels.values()} <= set(legend)


def test_table_compares_at_500_1000_3000_and_on_the_test_seeds(runs):
    tmp_path, sweep, hb4, authors_csv = runs
    run_dirs = run_dirs_of([sweep, hb4])
    assert len(run_dirs) == 7
    authors = load_authors(authors_csv)
    rows = paper_table(run_dirs, authors)
    leo = next(r for r in rows if r["task"] == "HB1" and r["agent"] == "LEO-SDQfD-5")
    assert (leo["n_seeds"], leo["seeds"], leo["update"], leo["status"]) == (2, [0, 1], 1000, "run")
    assert (leo["ours_500"], leo["ours_sem_500"], leo["n_500"], leo["paper_500"], leo["diff_500"]) == \
        (0.5, 0.1, 2, 0.9, -0.4)
    assert (leo["ours_1000"], leo["ours_sem_1000"], leo["paper_1000"]) == (0.8, 0.1, 0.95)
    assert (leo["ours_3000"], leo["ours_sem_3000"], leo["n_3000"], leo["paper_3000"]) == (1.0, None, 1, 0.97)
    assert (leo["test"], leo["test_n"]) == (0.93, 1)  # only seed 0 played the test episodes
    assert (leo["paper_agent"], leo["paper_final"], leo["paper_budget"]) == ("LEO-SDQfD-5 [cnn abstractor]", 0.99,
                                                                             10000)
    assert leo["notes"] == ["paper: learned CNN classifier (no run with the equivariant one at these demos)",
                            "short of the paper by 0.40 at update 500, 0.15 at 1,000"]
    sdqfd = next(r for r in rows if r["task"] == "HB1" and r["agent"] == "SDQfD-5")
    assert (sdqfd["ours_1000"], sdqfd["paper_1000"], sdqfd["paper_3000"], sdqfd["test"]) == (0.1, 0.3, None, None)
    text = table_markdown([leo])
    assert "| HB1 | LEO-SDQfD-5 | 2 | 0.50 ± 0.10 / 0.90 | 0.80 ± 0.10 / 0.95 | 1.00 (n=1) / 0.97 | " \
           "0.93 (n=1) | 0.99 @ 10,000 | [1] [2] |" in text
    assert "\n1. paper: learned CNN classifier" in text and "\n2. short of the paper by 0.40" in text
    assert authors_match("HB1", "SDQfD-5 {cpu}", authors) == ("SDQfD-5", "")  # our preset is not the paper's name


def test_table_marks_every_cell_of_the_paper_without_a_run_not_run(runs):
    tmp_path, sweep, hb4, authors_csv = runs
    rows = paper_table(run_dirs_of([sweep, hb4]), load_authors(authors_csv))
    not_run = {(r["task"], r["agent"]) for r in rows if r["status"] == "not run"}
    ran = {"HB1": {"LEO-SDQfD-5", "SDQfD-5"}, "HB4": {"LEO-SDQfD-25"}}
    assert not_run == {(task, base) for task, bases in EXPECTED.items() for base in bases
                       if base not in ran.get(task, set())}
    assert [r["task"] for r in rows] == sorted((r["task"] for r in rows), key=list(EXPECTED).index)
    assert sum(r["task"] == "HB4" and r["status"] == "run" for r in rows) == 4  # one row per abstractor
    bs = next(r for r in rows if (r["task"], r["agent"]) == ("BS", "SDQfD-100"))
    assert (bs["n_seeds"], bs["ours_500"], bs["notes"]) == (0, None, ["no authors' curve for this agent"])
    text = table_markdown(rows)
    assert "| BS | SDQfD-100 | not run | – / – | – / – | – / – |" in text
    assert "| HB2 | DQN-0 | not run | – / 0.00 |" in text
    assert "| HB4 | LEO-SDQfD-25: true abstract state {cpu-film-wide} | 1 | 0.70 / – |" in text
    twin = tmp_path / "twin"
    _run(twin, [0.0, 0.1], agent="sdqfd", seed=0, task="HB1", preset="cpu-film", demos=5)
    with pytest.raises(ValueError, match="both seed 0 of 'SDQfD-5'"):
        paper_table(run_dirs_of([sweep, twin]), load_authors(authors_csv))


def test_cli_writes_figure_table_and_json(runs, tmp_path):
    from leo_tutorial.cli import main

    _, sweep, hb4, authors_csv = runs
    out = tmp_path / "out"
    assert main(["figure", str(sweep), str(hb4), "--out", str(out / "fig.png"), "--table", str(out / "t.md"),
                 "--json", str(out / "t.json"), "--authors", str(authors_csv)]) == 0
    assert (out / "fig.png").stat().st_size > 10_000
    assert "| HB1 | SDQfD-5 | 1 |" in (out / "t.md").read_text()
    rows = json.loads((out / "t.json").read_text())
    assert len(rows) == sum(map(len, EXPECTED.values())) + 3  # the paper's cells, and HB4's 4 curves in one
    assert main(["figure", str(tmp_path / "nothing_here_"), "--out", str(out / "x.png")]) == 2


def test_results_page_has_a_paragraph_and_a_table_per_task_and_the_plan(runs, tmp_path):
    """book/render_pages.py's paragraph and table of a task, from the figure's rows, the measured
    notes and the sweep file of a made-up repository."""
    _, sweep, hb4, authors_csv = runs
    sys.path.insert(0, str(ROOT / "book"))
    import render_pages

    results = tmp_path / "repo" / "results"
    (results / "sweeps").mkdir(parents=True)
    (results / "paper_figure.json").write_text(json.dumps(paper_table(run_dirs_of([sweep]),
                                                                      load_authors(authors_csv))))
    (results / "paper_figure_notes.json").write_text(json.dumps({"HB1": "the made-up reason, issue #7."}))
    (results / "sweeps" / "paper_figure_2core.toml").write_text(
        '[[trials]]\ntasks = ["HB1"]\nagents = ["sdqfd"]\nseeds = [0, 1]\ndemos = 5\n')
    sources = render_pages.Sources(results.parent)
    hb1 = sources.task_paragraph("HB1")
    assert "Measured: 2 curves from 3 runs, to update 1,000 to 3,000; held-out test success for 1 of them." in hb1
    assert "Not run: SDQfD-100, DQN-0, LEO-DQN-0." in hb1
    assert "LEO-SDQfD-5 -0.40 at 500, -0.15 at 1,000" in hb1 and "SDQfD-5 -0.20 at 500, -0.20 at 1,000" in hb1
    assert "Why, as far as measured: the made-up reason." in hb1  # the tracker reference is left out
    assert "Planned in `results/sweeps/paper_figure_2core.toml`, not in the figure yet: SDQfD-5 (seed 1)." in hb1
    assert "Not measured here yet." in sources.task_paragraph("HB3")
    table = sources.paper_table("HB1")
    assert table.startswith("| curve | seeds | 500: ours / authors |")
    assert "| LEO-SDQfD-5 | 2 | 0.50 ± 0.10 / 0.90 |" in table and "ours: mean ±" not in table
    assert "\n1. paper: learned CNN classifier" in table
    assert sources.paper_budget("HB1") == "10,000"
    (results / "sweeps" / "paper_figure_2core.toml").unlink()
    assert "Planned in" not in sources.task_paragraph("HB1")


def test_the_table_says_what_each_authors_reference_was_trained_with():
    from leo_tutorial.figure import reference_note

    note = reference_note("HB2", "SDQfD-100")
    assert note is not None and "200 planner episodes (ours 100)" in note and "0.4 m workspace (ours 0.3 m)" in note
    assert reference_note("HB2", "SDQfD-5") is None
    assert reference_note("HB2", "no such curve") is None
