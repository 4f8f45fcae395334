"""Render the README, CONTRIBUTING and the book's measured pages from templates and result files.

Every figure these pages quote is read from a file in ``results/`` when they are rendered, never
typed, so a page cannot drift from what was measured. A template is Markdown with placeholders
``{{ expression }}``; an expression calls the functions of :class:`Sources`, e.g.
``{{ rec("results/bench_env.json", "tasks.HB4.random_steps_per_s", "{:.0f}") }}`` (the value
at that key of that file, formatted). The templates live in ``book/pages/``; :data:`TARGETS` says
which file each one renders. Run it after a result file changed (and commit what it wrote)::

    .venv/bin/python book/render_pages.py          # writes the pages that changed
    .venv/bin/python book/render_pages.py --check  # exit 1 if a committed page differs

``tests/test_docs_render.py`` renders every page again and fails when a committed page differs
from its rendering, or when a page carries an issue number or the history of the work
(:data:`ISSUE`, :data:`HISTORY`). The book's build never writes these pages; it writes only into
``book/_build/`` and the git-ignored ``book/_generated/`` (``make_results_page.py``).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

BOOK = Path(__file__).resolve().parent
ROOT = BOOK.parent
TEMPLATES = BOOK / "pages"
#: rendered file (relative to the repository) -> its template in ``book/pages/``
TARGETS = {
    "README.md": "README.md.in",
    "CONTRIBUTING.md": "CONTRIBUTING.md.in",
    "book/results.md": "results.md.in",
    "book/measurements.md": "measurements.md.in",
    "book/sweeps.md": "sweeps.md.in",
}
#: pages written by hand, checked for issue numbers and history like the rendered ones
HAND_WRITTEN = ("book/intro.md", "book/setup.md", "book/glossary.md")
NOT_MEASURED = "not measured yet"  #: what a page says for a measurement whose file does not exist yet
ISSUE = re.compile(r"(?<![\w&/])#\d+\b")  #: an issue number ("#19"); not a colour, an anchor or a path
#: words of a lab notebook's history: issues, sittings, dates, what an earlier run was
HISTORY = re.compile(r"\bissues?\b|\bsittings?\b|\b20\d\d-\d\d-\d\d\b|\bsince 20\d\d\b|\bwas in fact\b", re.I)
BUILTINS = {"float": float, "int": int, "round": round, "min": min, "max": max}  #: what an expression may use
PLACEHOLDER = re.compile(r"\{\{(.+?)\}\}", re.S)
HEADER = ("<!-- Rendered by book/render_pages.py from book/pages/{template} and the files in results/: "
          "edit the template, then run `.venv/bin/python book/render_pages.py`. -->\n")
TASK_WORDS = {"BS": "block stacking", "HB1": "house building 1", "HB2": "house building 2",
              "HB3": "house building 3", "HB4": "house building 4"}
PAPER_ROWS = "results/paper_figure.json"  #: the figure's table, written by ``leo figure --json``
NOTES = "results/paper_figure_notes.json"  #: {task: why a cell differs from the paper, as measured}
SWEEP = "results/sweeps/paper_figure_2core.toml"  #: the trials of the paper's figure


#: a note's reference to a tracker issue (", issue #21"), which the pages leave out
ISSUE_REFERENCE = re.compile(r",?\s*\bissues? #\d+")


class Sources:
    """What a template may call: values read from the result files under ``root``."""

    #: the held-out test of the paper's recipe on HB4 (a sweep trial of the paper's figure)
    HB4_PAPER_TEST = "results/sweeps/paper_figure_2core/HB4_leo-sdqfd-25-invariant_s0_3d4234/test_eval.json"
    #: ``leo select`` of the expert-only committee runs, ``.format(seed)``
    EXPERT_ONLY = "results/runs/hb4-leo-sdqfd-25-expertonly-s{0}-filmwide/select_expertonly_s{0}.json"
    ON_POLICY_S0 = "results/runs/hb4-leo-sdqfd-25-committee-s0-filmwide/eval100_step1000_onpolicy2.json"
    TRUE_STATE = "results/hb4/eval100_true_s0_step10000.json"  #: the true abstract state, 100 held-out episodes
    SDQFD = "results/runs/hb4-sdqfd-{0}-s0-filmwide/eval100_step3000.json"  #: ``.format(demos)``

    DEMO = "results/demo/leo_demo_run.json"  #: ``leo demo``'s record on a CPU with native bf16
    DEMO_FP32 = "results/demo/leo_demo_run_fp32.json"  #: the same on a CPU without (fp32)
    GRADING = "results/bench_grade_class30_2core-epyc-bf16.json"  #: ``benchmarks/grade_class.py``'s record

    def __init__(self, root: Path = ROOT):
        self.root = Path(root)

    # ------------------------------------------------------------------ single values
    def rec(self, path: str, key: str, fmt: str = "{:.2f}") -> str:
        """The value at ``key`` (dotted; integers index lists) of the result file ``path``,
        formatted with ``fmt`` (``leo_tutorial.course.authoring.recorded``)."""
        from leo_tutorial.course.authoring import recorded

        return recorded(str(self.root / path), key, fmt)

    def ratio(self, path_a: str, key_a: str, path_b: str, key_b: str, fmt: str = "{:.0f}") -> str:
        """``a / b`` of two recorded values."""
        return fmt.format(float(self.rec(path_a, key_a, "{}")) / float(self.rec(path_b, key_b, "{}")))

    def log_at(self, path: str, step: int, key: str = "eval_success", fmt: str = "{:.2f}") -> str:
        """``key`` of the row of a run's ``log.jsonl`` at update ``step``."""
        rows = self._log(path)
        row = next((r for r in rows if r.get("step") == step), None)
        if row is None:
            raise KeyError(f"{path}: no row at step {step}")
        return fmt.format(row[key])

    def step_in_name(self, path: str) -> str:
        """The update a result file's name gives (``eval100_step3000.json`` -> "3,000")."""
        found = re.search(r"step_?(\d+)", Path(path).name)
        if found is None or not (self.root / path).is_file():
            raise KeyError(f"{path}: no such file, or no step in its name")
        return f"{int(found.group(1)):,}"

    def hours(self, pattern: str, fmt: str = "{:.1f}") -> str:
        """The summed ``wall_time`` of the last rows of the run logs matching ``pattern``, in hours."""
        return fmt.format(sum(self._log(p)[-1]["wall_time"] for p in self._logs(pattern)) / 3600)

    def trials(self, spec: str = SWEEP) -> str:
        """The number of trials of a sweep file."""
        from leo_tutorial.training.sweep import load_spec

        return str(len(load_spec(self.root / spec)))

    def sweep_default(self, key: str, spec: str = SWEEP, fmt: str = "{:,}") -> str:
        """``[defaults]`` ``key`` of a sweep file."""
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            import tomli as tomllib

        return fmt.format(tomllib.loads((self.root / spec).read_text())["defaults"][key])

    # ------------------------------------------------------------------ tables
    def demo_table(self) -> str:
        """``leo demo`` on the two kinds of CPU: the bf16 record and the fp32 one (or "not measured yet")."""
        steps = " / ".join(f"{step:,}" for step, _ in json.loads((self.root / self.DEMO).read_text())["eval_success"])
        lines = [f"| CPU | `leo demo` (after set-up) | of it, training | eval success at updates {steps} "
                 "| trained with | record |", "|---|---|---|---|---|---|"]
        machines = []
        for kind, path in (("native bf16", self.DEMO), ("no native bf16 (fp32)", self.DEMO_FP32)):
            if not (self.root / path).is_file():
                lines.append(f"| {kind} | {NOT_MEASURED} | | | | `{path}` |")
                continue
            record = json.loads((self.root / path).read_text())
            success = " / ".join(f"{value:.2f}" for _, value in record["eval_success"])
            lines.append(f"| {kind} | {self.rec(path, 'wall_s_total', '{:.0f}')} s | "
                         f"{self.rec(path, 'train_seconds', '{:.0f}')} s | {success} | "
                         f"{self.training_words(record['training'])} | `{path}` |")
            machines.append(f"{kind}: {record['machine']}")
        return "\n".join(lines) + "\n\nThe machines: " + "; ".join(machines) + "."

    @staticmethod
    def training_words(training: dict) -> str:
        """A demo record's ``training`` (exploration, Adam, margin, missed goal) in a few words."""
        start, end = training["epsilon_start"], training["epsilon_end"]
        words = [f"ε {start:g}" if start == end else f"ε {start:g} → {end:g}", f"lr {training['lr']:g}"]
        if (training["weight_decay"], training["grad_clamp"], training["margin_average"]) == (1e-5, 1.0, "batch"):
            words.append("the authors' optimiser")
        elif not training["weight_decay"] and not training["grad_clamp"] and training["margin_average"] == "expert":
            words.append("Adam alone")
        else:
            words.append(f"weight decay {training['weight_decay'] or 0:g}, clamp {training['grad_clamp'] or 'off'}, "
                         f"{training['margin_average']} margin")
        words.append("a miss bootstraps" if training["leo_miss"] == "bootstrap" else "a terminal miss")
        return ", ".join(words)

    def env_table(self, bench: str = "results/bench_env.json",
                  verify: str = "results/expert_verify_200.jsonl") -> str:
        """The block world's speed per task (``leo bench env``) beside the expert's verification
        (``leo expert --verify``): one row per task."""
        speed = json.loads((self.root / bench).read_text())["tasks"]
        checked = {r["task"]: r for r in self._log(verify)}
        lines = ["| task | random env steps / s | expert steps / s | an expert episode | heightmap render "
                 "| expert replay success | label agreement |", "|---|---|---|---|---|---|---|"]
        for task, row in speed.items():
            ok = checked.get(task, {})
            lines.append(f"| {task} | {row['random_steps_per_s']:.0f} | {row['expert_steps_per_s']:.0f} | "
                         f"{row['expert_episode_s']:.2f} s | {row['render_ms']:.1f} ms | "
                         f"{ok.get('replay_success', float('nan')):.2f} | {ok.get('label_agreement', float('nan')):.2f} |")
        return "\n".join(lines)

    def model(self, path: str, preset: str, key: str, fmt: str = "{:.0f}", equivariant: bool = True) -> str:
        """``key`` of ``preset``'s row (equivariant or its plain twin) in a ``benchmarks/models_speed.py`` record."""
        rows = json.loads((self.root / path).read_text())["results"]
        row = next((r for r in rows if r["preset"] == preset and r["equivariant"] is equivariant), None)
        if row is None:
            raise KeyError(f"{path}: no row of preset {preset!r} (equivariant={equivariant})")
        return fmt.format(row[key])

    def paper_table(self, task: str) -> str:
        """The rows of ``task`` in the paper's table (``leo_tutorial.figure.table_markdown``)."""
        from leo_tutorial.figure import table_markdown

        return table_markdown([r for r in self._paper_rows() if r["task"] == task], task_column=False, key=False).strip()

    def task_paragraph(self, task: str) -> str:
        """One paragraph on ``task`` from the paper's table, the measured notes and the sweep file."""
        notes = json.loads((self.root / NOTES).read_text()) if (self.root / NOTES).is_file() else {}
        sweep, planned = self._planned()
        why = ISSUE_REFERENCE.sub("", notes.get(task, ""))
        return task_paragraph(task, [r for r in self._paper_rows() if r["task"] == task], planned.get(task, []),
                              why, sweep).strip()

    def paper_budget(self, task: str) -> str:
        """The authors' budget (updates) on ``task``, from the paper's table."""
        return f"{max(r['paper_budget'] or 0 for r in self._paper_rows() if r['task'] == task):,}"

    def paper_final(self, task: str, agent: str) -> str:
        """The authors' success at their budget for their curve ``agent`` on ``task``."""
        row = next((r for r in self._paper_rows() if r["task"] == task and r["paper_agent"] == agent), None)
        if row is None:
            raise KeyError(f"{PAPER_ROWS}: no row of {task} compared with the authors' {agent!r}")
        return f"{row['paper_final']:.2f}"

    def table_key(self) -> str:
        """What the cells of the paper's table hold (``leo_tutorial.figure.TABLE_KEY``)."""
        from leo_tutorial.figure import TABLE_KEY

        return TABLE_KEY

    def heading(self, task: str) -> str:
        return f"{task}: {TASK_WORDS[task]}"

    # ------------------------------------------------------------------ helpers
    def _log(self, path) -> list[dict]:
        text = (self.root / path).read_text()
        return [json.loads(line) for line in text.splitlines() if line.strip()]

    def _logs(self, pattern: str) -> list[Path]:
        found = sorted(self.root.glob(pattern))
        if not found:
            raise FileNotFoundError(f"no run log matches {pattern!r}")
        return found

    def _paper_rows(self) -> list[dict]:
        return json.loads((self.root / PAPER_ROWS).read_text())

    def _planned(self) -> tuple[str, dict]:
        return planned_trials(self.root / SWEEP, self.root)


def planned_trials(spec: Path, root: Path = ROOT) -> tuple[str, dict]:
    """The sweep file ``spec`` (relative to ``root``) and ``{task: [(curve label, seed), ...]}`` of
    its trials, labelled as ``leo figure`` labels them (``figure.curve_label``); ``("", {})``
    without the file. An abstractor path is read relative to ``root`` when there is such a file,
    as the sweep runs from there."""
    if not Path(spec).is_file():
        return "", {}
    import dataclasses

    from leo_tutorial.agent.goals import abstractor_paths
    from leo_tutorial.figure import curve_label
    from leo_tutorial.training.sweep import load_spec

    planned: dict = {}
    for trial in load_spec(spec):
        paths = [str(root / p) if (root / p).is_file() else p for p in abstractor_paths(trial.config.abstractor_path)]
        config = dataclasses.replace(trial.config, abstractor_path=",".join(paths) or None)
        planned.setdefault(config.task.upper(), []).append((curve_label(config), config.seed))
    return Path(spec).relative_to(root).as_posix(), planned


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'s' * (n != 1)}"


def _short_names(rows: list[dict]) -> dict:
    """``{agent: name}``: a curve's label without its networks (" {...}"), unless another curve
    of ``rows`` has the same shortened label."""
    short = [r["agent"].split(" {")[0] for r in rows]
    return {r["agent"]: name if short.count(name) == 1 else r["agent"] for r, name in zip(rows, short)}


def task_paragraph(task: str, rows: list[dict], planned: list[tuple[str, int]], why: str = "",
                   sweep: str = "") -> str:
    """One short paragraph on ``task`` (the table has the numbers): how much was measured, which
    of the paper's cells were not run, where ours differs from the authors by more than
    ``figure.SHORTFALL`` at the same update, why (``why``, the measured explanation from
    ``results/paper_figure_notes.json``), and which trials of the sweep file ``sweep`` that
    ``planned`` lists ((curve label, seed)) no row has yet."""
    from leo_tutorial.figure import SHORTFALL, UPDATES

    done = [r for r in rows if r["status"] != "not run"]
    names = _short_names(done)
    parts = []
    if done:
        updates = sorted({r["update"] for r in done})
        tested = sum(r.get("test") is not None for r in done)
        reach = f"{updates[0]:,}" + (f" to {updates[-1]:,}" if len(updates) > 1 else "")
        parts.append(f"Measured: {_plural(len(done), 'curve')} from {_plural(sum(r['n_seeds'] for r in done), 'run')}"
                     f", to update {reach}; "
                     + (f"held-out test success for {tested} of them." if tested else "no held-out test yet."))
        not_run = [r["agent"] for r in rows if r["status"] == "not run"]
        if not_run:
            parts.append("Not run: " + ", ".join(not_run) + ".")
    else:
        parts.append("Not measured here yet.")
    apart = []
    for r in done:
        gaps = [f"{r[f'diff_{u}']:+.2f} at {u:,}" for u in UPDATES
                if r.get(f"diff_{u}") is not None and abs(r[f"diff_{u}"]) > SHORTFALL]
        if gaps:
            apart.append(f"{names[r['agent']]} {', '.join(gaps)}")
    if apart:
        parts.append(f"More than {SHORTFALL:g} from the authors at the same update (ours − theirs): "
                     + "; ".join(apart) + ".")
    elif done:
        parts.append(f"Within {SHORTFALL:g} of the authors wherever both have a value.")
    if why:
        parts.append(f"Why, as far as measured: {why}")
    missing: dict = {}
    for label, seed in planned:
        if not any(r["agent"] == label and seed in r["seeds"] for r in done):
            missing.setdefault(label, []).append(str(seed))
    if missing:
        parts.append(f"Planned in `{sweep}`, not in the figure yet: " + ", ".join(
            f"{label} ({'seeds' if len(seeds) > 1 else 'seed'} {', '.join(seeds)})" for label, seeds in missing.items())
            + ".")
    return ' '.join(parts) + "\n"


def refuse_history(text: str, name: str) -> None:
    """Raise ValueError when ``text`` (the page ``name``) carries an issue number or history."""
    for pattern in (ISSUE, HISTORY):
        found = pattern.search(text)
        if found:
            line = text.count("\n", 0, found.start()) + 1
            raise ValueError(f"{name}:{line}: {found.group(0)!r} is an issue number or the history of the "
                             "work; pages speak to students and instructors about what is")


def render(target: str, root: Path = ROOT, templates: Path = TEMPLATES) -> str:
    """The text of ``target`` (a key of :data:`TARGETS`) rendered from its template with the
    result files under ``root``."""
    template = TARGETS[target]
    text = (Path(templates) / template).read_text(encoding="utf-8")
    sources = Sources(root)
    names = {name: getattr(sources, name) for name in dir(sources) if not name.startswith("_")}

    def value(match: re.Match) -> str:
        expression = match.group(1).strip()
        try:
            return str(eval(expression, {"__builtins__": BUILTINS}, names))  # our own templates, no outside input
        except Exception as err:
            raise ValueError(f"{template}: {{{{ {expression} }}}}: {err}") from err

    out = HEADER.format(template=template) + PLACEHOLDER.sub(value, text)
    refuse_history(out, target)
    return out


def stale(root: Path = ROOT) -> list[str]:
    """The targets whose committed file differs from its rendering."""
    return [t for t in TARGETS if not (root / t).is_file() or (root / t).read_text(encoding="utf-8") != render(t, root)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 when a page is out of date")
    args = parser.parse_args(argv)
    changed = []
    for target in TARGETS:
        text, path = render(target), ROOT / target
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            changed.append(target)
            if not args.check:
                path.write_text(text, encoding="utf-8")
    verb = "out of date" if args.check else "written"
    print(f"[render_pages] {verb}: {', '.join(changed) or 'none'}")
    return 1 if args.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
