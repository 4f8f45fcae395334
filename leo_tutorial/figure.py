"""The paper's figure and table from run directories, beside the authors' own curves.

    leo figure results/sweeps/paper_figure_2core results/runs/hb4-*/run \\
        results/sweeps/course_recorded/HB1_dqn-0_s0_* results/sweeps/course_recorded/HB1_leo-dqn-0-invariant_s0_* \\
        --out results/paper_figure.png --table results/paper_figure.md --json results/paper_figure.json

* The figure: always five panels, one per task (BS, HB1, HB2, HB3, HB4, as in the paper), on a
  2 x 3 grid whose sixth axis holds the legend of the line styles. In a panel: every curve of
  ours on that task, solid, mean over seeds with one standard error shaded
  (``plots.learning_curves``); the authors' mean curve matched to each
  (``results/authors/authors_curves.csv``, made by ``studies/authors/reduce_authors_logs.py``),
  dashed in the same colour, drawn normally up to our last update in the panel and faint for its
  full length, so that the eye compares at the same update and still sees where the authors
  went. The authors' curves of the paper's cells we have not run are drawn faint; a panel with
  no run of ours says so in its title.
* The labels: ``train.run_label``, except that on the tasks of :data:`ABSTRACTOR_WORDS_TASKS`
  (HB4, where abstractors trained on different data were tried) a curve with a learned
  abstractor says what that abstractor was trained on (:func:`abstractor_words`).
* The table: one row per (task, our curve) and one per cell of the paper's figure that has no
  run (:data:`EXPECTED`, marked "not run"): the seeds, ours against the authors' at the updates
  of :data:`UPDATES` (ours: mean ± standard error over the seeds that reached it), the held-out
  test success (``test_eval.json``, mean over the seeds that have one), the authors' value at
  their own budget, and notes: which authors' curve was used where the names differ, and
  "short of the paper by X" where ours is more than ``SHORTFALL`` below theirs at the same
  update. Its Markdown keeps the cells short; long notes are numbered footnotes below it.

Matching our curves to the authors': by label, without our networks (``{...}``); an agent with
the learned invariant abstractor (``LEO-SDQfD-5``) that has no authors' curve of that name (the
authors' repository has the equivariant-classifier runs only for HB3, HB4 and HB1 at 10 demos)
is compared with the authors' learned CNN-classifier curve (``LEO-SDQfD-5 [cnn abstractor]``),
and the table says so. The paper's cells are matched on the label's base (the part before
" {" and " [").
"""
from __future__ import annotations

import csv
import functools
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import matplotlib.figure

    from leo_tutorial.training.config import TrainConfig

TASK_ORDER = ("BS", "HB1", "HB2", "HB3", "HB4")
#: the paper's figure at this budget: the curves of each panel (label bases, as ``run_label`` spells them)
EXPECTED = {
    "BS": ("LEO-SDQfD-5", "SDQfD-5", "SDQfD-100"),
    "HB1": ("LEO-SDQfD-5", "SDQfD-5", "SDQfD-100", "DQN-0", "LEO-DQN-0"),
    "HB2": ("LEO-SDQfD-5", "SDQfD-5", "SDQfD-100", "DQN-0", "LEO-DQN-0"),
    "HB3": ("LEO-SDQfD-15", "SDQfD-15", "SDQfD-100"),
    "HB4": ("LEO-SDQfD-25", "SDQfD-25", "SDQfD-100"),
}
UPDATES = (500, 1000, 3000)  #: the table compares ours with the authors' at these updates
SHORTFALL = 0.1  # a cell this far below the paper gets a note
ABSTRACTOR_WORDS_TASKS = ("HB4",)  #: tasks whose learned-abstractor curves say what the abstractor saw
SIMULATOR_LABELLED = {"near-miss", "off-path", "on-policy"}  #: abstractor data labelled by the task's checks
FAINT = 0.35  #: alpha of the authors' curves beyond our last update
#: inches: about 1,000 px at ``leo figure``'s 110 dpi, so a page column of ~770 px shows its text at ~12 px
FIGSIZE = (9.0, 15.5)
SUBFIGURE_HEIGHTS = (9.3, 6.2)  #: the paper's four panels with the line styles, and HB4's figure
TITLE_FONTSIZE, LABEL_FONTSIZE = 12, 11  #: points
HB4_WRAP = 46  #: characters per legend line in HB4's two-column legend
NETWORKS_CELL = 20  #: longer networks ({...}) of a curve label become a footnote in the Markdown table
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_AUTHORS = ROOT / "results" / "authors" / "authors_curves.csv"
TEST_FILE = "test_eval.json"  #: a finished sweep trial's held-out test evaluation (``leo_tutorial.training.sweep``)


def run_dirs_of(paths: list[str | Path]) -> list[Path]:
    """Run directories among ``paths``: each path is a run directory (has ``config.json``) or a
    folder of them (a sweep's ``--out``); folders without either raise ValueError."""
    found = []
    for path in map(Path, paths):
        if (path / "config.json").exists():
            found.append(path)
            continue
        children = sorted(p for p in path.iterdir() if (p / "config.json").exists()) if path.is_dir() else []
        if not children:
            raise ValueError(f"{path}: neither a run directory (config.json) nor a folder of run directories")
        found += children
    return [d for d in found if (d / "log.jsonl").exists() and (d / "log.jsonl").stat().st_size > 0]


def load_authors(path: str | Path | None = None) -> dict:
    """``{(task, label): (x (n,), mean (n,), sem (n,))}`` from the authors' reduced CSV."""
    path = Path(path) if path is not None else DEFAULT_AUTHORS
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: give the authors' curves with --authors CSV (columns "
                                f"task, agent, x, env_steps, mean, sem, n_seeds), or restore the course's copy: "
                                f"git checkout -- {DEFAULT_AUTHORS.relative_to(DEFAULT_AUTHORS.parents[2])}")
    table: dict = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            table.setdefault((row["task"], row["agent"]), []).append(
                (int(row["x"]), float(row["mean"]), float(row["sem"]) if row["sem"] else 0.0))
    return {key: tuple(np.array(col) for col in zip(*sorted(rows))) for key, rows in table.items()}


def authors_match(task: str, label: str, authors: dict) -> tuple[str, str] | None:
    """``(authors' label, note)`` of the authors' curve to compare ``label`` with, or None. Our
    network preset (the ``{...}`` part of a label) is left out: the authors ran the paper's networks."""
    base = label.split(" {")[0]
    if (task, base) in authors:
        return base, ""
    if base.startswith("LEO-") and "[" not in base:
        cnn = f"{base} [cnn abstractor]"
        if (task, cnn) in authors:
            return cnn, "paper: learned CNN classifier (no run with the equivariant one at these demos)"
    return None


def reference_note(task: str, authors_label: str, sources: str | Path | None = None) -> str | None:
    """What the authors' curve ``authors_label`` of ``task`` was trained with where it differs from
    our runs of that agent (``authors_sources.csv`` beside the curves: their planner episodes and
    workspace, from each run's ``parameters.json``), or None. Their "SDQfD-100" runs, for
    instance, used 200 planner episodes in a 0.4 m workspace."""
    import inspect

    from leo_tutorial.env.block_env import BlockConstructionEnv

    path = Path(sources) if sources is not None else DEFAULT_AUTHORS.with_name("authors_sources.csv")
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        row = next((r for r in csv.DictReader(f) if r["task"] == task and r["agent"] == authors_label), None)
    if row is None:
        return None
    ours_demos = authors_label.split(" [")[0].rsplit("-", 1)[-1]
    ours_workspace = inspect.signature(BlockConstructionEnv.__init__).parameters["workspace_size"].default
    differences = []
    planned = sorted(row.get("planner_episode", "").split(), key=int)
    if planned and ours_demos.isdigit() and planned != [ours_demos]:
        where = " across its seeds" if len(planned) > 1 else ""
        differences.append(f"{' or '.join(planned)} planner episodes{where} (ours {ours_demos})")
    workspace = row.get("workspace_size") or ""
    if workspace and workspace != "None" and float(workspace) != float(ours_workspace):
        differences.append(f"a {float(workspace):g} m workspace (ours {ours_workspace:g} m)")
    return ("the authors' curve: " + " and ".join(differences)) if differences else None


def label_base(label: str) -> str:
    """The paper's name of a curve: ``label`` before its networks (" {") and abstractor (" [")."""
    return label.split(" {")[0].split(" [")[0]


# --------------------------------------------------------------------------- labels
@functools.lru_cache(maxsize=None)
def _trained_on(path: str) -> str | None:
    """What the abstractor checkpoint at ``path`` (as given, or relative to the repository root,
    as sweep files write it) was trained on: "expert", "near-miss", "off-path" or "on-policy"
    (``train.off_path_kind`` reads its meta); None when there is no such file."""
    from leo_tutorial.training.runlog import off_path_kind

    found = next((p for p in (Path(path), ROOT / path) if p.is_file()), None)
    if found is None:
        return None
    kind = off_path_kind(str(found))
    return "expert" if kind is None else kind.removesuffix(" abstractor")


def abstractor_words(config: TrainConfig) -> str:
    """What the abstract states of ``config``'s agent come from, in words for a legend:
    "true abstract state", "expert states only (paper)" (a checkpoint whose meta names no
    near-miss, perturbed or visited data: the paper's recipe), "near-miss (simulator labels)",
    "off-path ...", "on-policy ..." (states labelled by the simulator's true abstract state), or
    "committee: expert + near-miss + off-path (simulator labels)" for several checkpoints; an
    abstractor that also saw wrong stacks (``--wrong-stacks``, labelled by construction, issue #21)
    is "wrong-stack (expert observations only)"."""
    from leo_tutorial.agent.goals import abstractor_paths

    if config.abstractor == "true":
        return "true abstract state"
    paths = abstractor_paths(config.abstractor_path)
    kinds = [_trained_on(p) for p in paths]
    if not paths or None in kinds:
        missing = [p for p, k in zip(paths, kinds) if k is None]
        return f"abstractor checkpoint not found ({', '.join(missing) or 'none given'})"
    simulator = set(kinds) & SIMULATOR_LABELLED
    extra = " (simulator labels)" if simulator else " (expert observations only)" if set(kinds) != {"expert"} else ""
    if len(kinds) > 1:
        return "committee: " + " + ".join(kinds) + extra
    return f"{kinds[0]}{extra}" if extra else "expert states only (paper)"


def curve_label(config: TrainConfig) -> str:
    """The figure's and the table's label of a run: ``train.run_label``, and on the tasks of
    :data:`ABSTRACTOR_WORDS_TASKS` an agent with an abstractor says what it was trained on
    (``LEO-SDQfD-25: committee: expert + near-miss + off-path (simulator labels) {cpu-film-wide}``)
    instead of run_label's "[true abstractor]" / "committee of 3 abstractors" words. Runs with
    different labels are never averaged into one curve."""
    from leo_tutorial.training.config import TrainConfig
    from leo_tutorial.training.runlog import off_path_kind, run_label

    label = run_label(config)
    if config.task.upper() not in ABSTRACTOR_WORDS_TASKS or config.agent in ("dqn", "sdqfd"):
        return label
    name, _, networks = label.partition(" {")
    kind = off_path_kind(config.abstractor_path)
    items = [item for item in networks.removesuffix("}").split(", ") if item and item != kind]
    if items == [TrainConfig.preset]:
        items = []
    name = name.replace(" [true abstractor]", "")
    return f"{name}: {abstractor_words(config)}" + (" {" + ", ".join(items) + "}" if items else "")


# --------------------------------------------------------------------------- runs, by cell
def _load_run(run_dir: Path) -> dict:
    from leo_tutorial.training.config import load_config
    from leo_tutorial.training.runlog import read_log, run_label

    config = load_config(run_dir)
    test_file = run_dir / TEST_FILE
    test = json.loads(test_file.read_text()).get("success_rate") if test_file.is_file() else None
    rows = read_log(run_dir)
    return {"dir": run_dir, "task": config.task.upper(), "run_label": run_label(config),
            "label": curve_label(config), "seed": config.seed, "test": test,
            "steps": np.array([r["step"] for r in rows]),
            "success": np.array([r["eval_success"] for r in rows], dtype=float)}


def _cells(run_dirs) -> dict:
    """``{task: [cell, ...]}`` for every task of :data:`TASK_ORDER`: each cell a dict with the
    curve ``label``, its ``run_label`` (None for a cell of the paper we have not run), the
    ``base`` (:func:`label_base`), ``expected`` (a cell of the paper's figure) and its ``runs``
    (:func:`_load_run`, one per seed). The paper's cells come first, in :data:`EXPECTED` order;
    an expected cell without a run is there with no runs. Two runs of one curve with the same
    seed raise ValueError (they would be averaged as two seeds)."""
    groups: dict = {}
    for run in map(_load_run, map(Path, run_dirs)):
        if run["task"] not in TASK_ORDER:
            raise ValueError(f"{run['dir']}: task {run['task']!r} is none of the figure's {TASK_ORDER}; "
                             "leave that run out of leo figure")
        runs = groups.setdefault((run["task"], run["label"]), [])
        twin = next((r for r in runs if r["seed"] == run["seed"]), None)
        if twin is not None:
            raise ValueError(f"{twin['dir']} and {run['dir']} are both seed {run['seed']} of {run['label']!r}: "
                             "pass only one of them (or give the second another seed)")
        runs.append(run)
    cells: dict = {}
    for task in TASK_ORDER:
        cells[task] = [{"label": label, "run_label": runs[0]["run_label"], "base": label_base(runs[0]["run_label"]),
                        "runs": sorted(runs, key=lambda r: r["seed"])}
                       for (t, label), runs in groups.items() if t == task]
        done = {cell["base"] for cell in cells[task]}
        cells[task] += [{"label": base, "run_label": None, "base": base, "runs": []}
                        for base in EXPECTED[task] if base not in done]
        for cell in cells[task]:
            cell["expected"] = cell["base"] in EXPECTED[task]
        cells[task].sort(key=lambda c: (_expected_rank(task, c["base"]), c["label"]))
    return cells


def _expected_rank(task: str, base: str) -> int:
    return EXPECTED[task].index(base) if base in EXPECTED[task] else len(EXPECTED[task])


# --------------------------------------------------------------------------- the figure
def _authors_line(ax, curve, last: int | None, colour, label: str) -> None:
    """The authors' ``curve`` (x, mean, sem) dashed: normal with its s.e. up to ``last`` (our
    last update in the panel), faint for its full length; all faint when ``last`` is None."""
    x, mean, sem = curve
    near = x <= last if last is not None else np.zeros(len(x), bool)
    faint, = ax.plot(x, mean, linestyle="--", linewidth=1.1, color=colour, alpha=FAINT,
                     label="_faint" if near.any() else label)
    if near.any():
        ax.plot(x[near], mean[near], linestyle="--", linewidth=1.6, color=faint.get_color(), label=label)
        ax.fill_between(x[near], (mean - sem)[near], (mean + sem)[near], color=faint.get_color(), alpha=0.1)


def _style_legend(ax) -> None:
    """An axis of its own: what solid, dashed and faint mean (the panels' own legends name the curves)."""
    from matplotlib.lines import Line2D

    from leo_tutorial.plots import LEGEND_FONTSIZE

    ax.axis("off")
    handles = [Line2D([], [], color="k", label="ours: mean over seeds,\n1 standard error shaded"),
               Line2D([], [], color="k", linestyle="--", label="the authors' curve, same colour as\n"
                                                                "ours, up to our last update"),
               Line2D([], [], color="k", linestyle="--", alpha=FAINT, label="the authors' curve,\nfull length")]
    ax.legend(handles=handles, loc="center", ncol=3, fontsize=LEGEND_FONTSIZE, frameon=False,
              title="dashed: the authors' published curve for the same agent (hmhuy2000/LEO-data); "
                    "black dashed: one authors' curve for several of ours", title_fontsize=LEGEND_FONTSIZE)


def _panel(ax, task: str, cells: list[dict], authors: dict, ncol: int, wrap: int = 60) -> None:
    """One task's panel: our curves solid (``plots.learning_curves``), the authors' matched to each
    dashed in its colour (black when one authors' curve matches several of ours), and a legend
    below the axes (``ncol`` columns, labels wrapped at ``wrap`` characters) that names our curves
    and the authors' curves no colour names."""
    from leo_tutorial.plots import LEGEND_FONTSIZE, learning_curves

    ours = {c["label"]: [(r["steps"], r["success"]) for r in c["runs"]] for c in cells if c["runs"]}
    xlabel, ylabel = "training steps (updates)", "eval success rate"
    if ours:
        learning_curves(ours, ax=ax, title=task, xlabel=xlabel, ylabel=ylabel, legend=False)
    else:
        ax.set_title(f"{task}: no run of ours (the authors' curves only)")
        ax.set(xlabel=xlabel, ylabel=ylabel, ylim=(-0.02, 1.02)), ax.grid(alpha=0.3)
    lines = {" ".join(line.get_label().split()): line for line in ax.get_lines()}
    names = {c["label"]: " ".join(f"{c['label']} (n={len(c['runs'])})".split()) for c in cells}
    colours = {label: lines[name].get_color() for label, name in names.items() if name in lines}
    last = max((int(line.get_xdata()[-1]) for line in lines.values()), default=None)
    handles = list(ax.get_lines())
    matched: dict = {}
    for cell in cells:
        match = authors_match(task, cell["run_label"] or cell["base"], authors)
        if match is not None:
            matched.setdefault(match[0], []).append(cell)
    for name, by in matched.items():
        ran = [c for c in by if c["runs"]]
        colour = colours.get(ran[0]["label"]) if len(ran) == 1 else "k" if ran else None
        suffix = "" if ran else " (not run by us)"
        before = len(ax.get_lines())
        _authors_line(ax, authors[(task, name)], last if ran else None, colour, f"authors: {name}{suffix}")
        if len(ran) != 1:  # no colour of ours names it: the legend does
            handles.append(ax.get_lines()[-1] if ran else ax.get_lines()[before])
    ax.title.set_fontsize(TITLE_FONTSIZE)
    ax.xaxis.label.set_fontsize(LABEL_FONTSIZE), ax.yaxis.label.set_fontsize(LABEL_FONTSIZE)
    ax.tick_params(labelsize=LEGEND_FONTSIZE)
    if handles:
        texts = [_legend_text(line.get_label(), wrap) for line in handles]
        ax.legend(handles, texts, fontsize=LEGEND_FONTSIZE, loc="upper left", bbox_to_anchor=(0.0, -0.16),
                  frameon=False, ncol=ncol, columnspacing=1.2, handlelength=2.2)


def _legend_text(label: str, wrap: int) -> str:
    """``label`` for a legend, on lines of at most ``wrap`` characters."""
    import textwrap

    return textwrap.fill(" ".join(label.split()), wrap, break_on_hyphens=False, break_long_words=False)


def paper_figure(run_dirs: list[Path], authors: dict) -> matplotlib.figure.Figure:
    """The figure (a matplotlib Figure, sized to be read at a page's column width): on top the
    paper's panels of BS, HB1, HB2 and HB3 with a legend of the line styles, below it a figure of
    its own for HB4 (every abstractor tried, one panel). ``fig.axes`` lists the five task panels in
    :data:`TASK_ORDER` order, then the line styles' axis (see the module docstring)."""
    import matplotlib.pyplot as plt

    cells = _cells(run_dirs)
    fig = plt.figure(figsize=FIGSIZE, layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=SUBFIGURE_HEIGHTS)
    grid = top.add_gridspec(3, 2, height_ratios=[0.2, 1, 1])
    panels = [top.add_subplot(grid[1 + k // 2, k % 2]) for k in range(4)] + [bottom.add_subplot(1, 1, 1)]
    for ax, task in zip(panels[:4], TASK_ORDER):
        _panel(ax, task, cells[task], authors, ncol=2)
    _panel(panels[4], "HB4", cells["HB4"], authors, ncol=2, wrap=HB4_WRAP)
    _style_legend(top.add_subplot(grid[0, :]))
    top.suptitle("The paper's figure at our budget: eval success against training steps", fontsize=TITLE_FONTSIZE)
    bottom.suptitle("HB4: LEO-SDQfD-25 with every abstractor tried, and the SDQfD baselines",
                    fontsize=TITLE_FONTSIZE)
    return fig


# --------------------------------------------------------------------------- the table
#: what the cells of :func:`table_markdown` hold
TABLE_KEY = ("ours: mean ± standard error over seeds (n: the seeds that reached that update, when fewer); "
             "authors: their mean over 4 seeds at the same update; test: the held-out test episodes of the "
             "final checkpoint, mean over the n seeds that played them.")
def _at(x: np.ndarray, values: np.ndarray, step: int) -> float | None:
    """The value at exactly ``step`` (None when ``x`` has no such point)."""
    index = np.flatnonzero(x == step)
    return float(values[index[0]]) if len(index) else None


def _rounded(value):
    return None if value is None else round(float(value), 4)


def paper_table(run_dirs: list[Path], authors: dict) -> list[dict]:
    """One row per (task, curve) of :func:`_cells`: every curve of ours and every cell of the
    paper's figure (:data:`EXPECTED`), "not run" where no run has it (see the module docstring).

    Columns: ``task``, ``agent`` (our curve label, or the paper's name when not run),
    ``run_label``, ``expected``, ``status`` ("run" / "not run"), ``n_seeds``, ``seeds``,
    ``update`` (the update every seed reached); for each update u of :data:`UPDATES`:
    ``ours_u``, ``ours_sem_u`` (None with one seed), ``n_u`` (seeds with an evaluation at u),
    ``paper_u`` and ``diff_u`` (ours - paper); ``test`` (held-out test success, mean over the
    ``test_n`` seeds that have a ``test_eval.json``); ``paper_agent``, ``paper_final`` and
    ``paper_budget`` (the authors' curve, its last value and x); ``notes`` (a list of strings)."""
    rows = []
    for task, cells in _cells(run_dirs).items():
        for cell in cells:
            runs = cell["runs"]
            tests = [r["test"] for r in runs if r["test"] is not None]
            row = {"task": task, "agent": cell["label"], "run_label": cell["run_label"], "expected": cell["expected"],
                   "status": "run" if runs else "not run", "n_seeds": len(runs), "seeds": [r["seed"] for r in runs],
                   "update": min((int(r["steps"][-1]) for r in runs), default=None),
                   "test": _rounded(np.mean(tests)) if tests else None, "test_n": len(tests),
                   "paper_agent": None, "paper_final": None, "paper_budget": None, "notes": []}
            match = authors_match(task, cell["run_label"] or cell["base"], authors)
            x = mean = None
            if match is None:
                row["notes"].append("no authors' curve for this agent")
            else:
                x, mean, _ = authors[(task, match[0])]
                row.update(paper_agent=match[0], paper_final=_rounded(mean[-1]), paper_budget=int(x[-1]))
                row["notes"] += [match[1]] if match[1] else []
                reference = reference_note(task, match[0])
                row["notes"] += [reference] if reference else []
            short = []
            for update in UPDATES:
                values = [v for r in runs if (v := _at(r["steps"], r["success"], update)) is not None]
                ours = float(np.mean(values)) if values else None
                paper = _at(x, mean, update) if x is not None else None
                diff = ours - paper if ours is not None and paper is not None else None
                row.update({f"ours_{update}": _rounded(ours), f"n_{update}": len(values),
                            f"ours_sem_{update}": _rounded(np.std(values, ddof=1) / np.sqrt(len(values)))
                            if len(values) > 1 else None,
                            f"paper_{update}": _rounded(paper), f"diff_{update}": _rounded(diff)})
                if diff is not None and diff < -SHORTFALL:
                    short.append(f"{-diff:.2f} at {'update ' * (not short)}{update:,}")
            if short:
                row["notes"].append("short of the paper by " + ", ".join(short))
            rows.append(row)
    return rows


def _num(value) -> str:
    return "–" if value is None else f"{value:.2f}"


def _ours_cell(row: dict, update: int) -> str:
    """``0.80 ± 0.10 / 0.95``: ours (with n when fewer than all seeds) / the authors'."""
    if row[f"ours_{update}"] is None:
        ours = "–"
    else:
        sem = row[f"ours_sem_{update}"]
        ours = _num(row[f"ours_{update}"]) + (f" ± {sem:.2f}" if sem is not None else "")
        ours += f" (n={row[f'n_{update}']})" if row[f"n_{update}"] < row["n_seeds"] else ""
    return f"{ours} / {_num(row[f'paper_{update}'])}"


def table_markdown(rows: list[dict], task_column: bool = True, key: bool = True) -> str:
    """The table as Markdown, narrow enough for a browser page: short cells, the notes (and the
    networks of a curve label when longer than :data:`NETWORKS_CELL`) as numbered footnotes below
    the table, one number per distinct text. ``task_column=False`` leaves out the task (a table
    of one task's rows); ``key=False`` the line below the table that says what the cells hold
    (:data:`TABLE_KEY`, for a page that says it once)."""
    footnotes: list[str] = []

    def mark(text: str) -> str:
        if text not in footnotes:
            footnotes.append(text)
        return f"[{footnotes.index(text) + 1}]"

    head = ["task"] * task_column + ["curve", "seeds"] + [f"{u:,}: ours / authors" for u in UPDATES] + \
        ["test (held out)", "authors at their budget", "notes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        curve, _, networks = r["agent"].partition(" {")
        if len(networks) > NETWORKS_CELL:
            curve += " " + mark("networks and options: " + networks.removesuffix("}"))
        elif networks:
            curve += " {" + networks
        seeds = "not run" if r["status"] == "not run" else str(r["n_seeds"])
        test = "" if r["test"] is None else f"{r['test']:.2f} (n={r['test_n']})"
        budget = "" if r["paper_final"] is None else f"{r['paper_final']:.2f} @ {r['paper_budget']:,}"
        cells = [r["task"]] * task_column + [curve.replace("|", "\\|"), seeds] + [_ours_cell(r, u) for u in UPDATES] + \
            [test, budget, " ".join(mark(n) for n in r["notes"])]
        lines.append("| " + " | ".join(cells) + " |")
    if key:
        lines += ["", TABLE_KEY]
    if footnotes:
        lines.append("")
        lines += [f"{k}. {text}" for k, text in enumerate(footnotes, 1)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the command


