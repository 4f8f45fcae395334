"""The probe table of ``results/fidelity/README.md``, read from the probes' own logs.

    .venv/bin/python studies/fidelity/probe_table.py            # writes results/fidelity/probes.{md,json}

One row per probe of ``results/fidelity/probes_first.toml`` and ``probes.toml`` (numbered by their
``# P<n>.`` comments) that has a log under
``results/fidelity/probes/``: what the probe changes from the sweep's protocol, its eval success
at each logged update (50 greedy episodes on the eval seeds 1,000,000 + i), the largest drop
between two evaluations, the training episodes per 250 updates and the seconds per update.
The sweep's old protocol and the authors' curves are the reference rows the README quotes
beside it (``results/sweeps/paper_figure_2core``, ``results/authors``).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.training import read_log
from leo_tutorial.training.sweep import load_spec

ROOT = Path(__file__).resolve().parents[2]
#: the sweep files of the probes, in the order they ran (each ``[[trials]]`` block is one probe)
SPECS = (ROOT / "results" / "fidelity" / "probes_first.toml", ROOT / "results" / "fidelity" / "probes.toml")
RUNS = ROOT / "results" / "fidelity" / "probes"
#: what each probe's options say, in words (keys: options that differ from the sweep file's defaults)
WORDS = {
    "abstractor": lambda v: {"true": "perfect abstractor", "invariant": "learned invariant abstractor",
                             "cnn": "learned CNN abstractor"}[v],
    "leo_miss": lambda v: {"bootstrap": "miss bootstraps from the reset", "terminal": "miss terminal"}[v],
    "lr": lambda v: f"lr {v:g}",
    "epsilon_decay_episodes": lambda v: f"epsilon over {v:,} episodes",
    "preset": lambda v: f"preset {v}",
    "target_update": lambda v: f"target every {v}",
}


def describe(config) -> str:
    """The probe's settings in words: agent, demos, abstractor, exploration, miss rule, lr."""
    parts = [f"{config.task} {config.agent}-{config.demos}", f"seed {config.seed}"]
    if config.agent.startswith("leo"):
        parts.append(WORDS["abstractor"](config.abstractor))
        if config.abstractor_path and "wrongpicks" in str(config.abstractor_path):
            parts[-1] += " retrained on wrong-pick scenes"
        parts.append(WORDS["leo_miss"](config.leo_miss))
    if config.epsilon_start == config.epsilon_end:
        parts.append(f"epsilon {config.epsilon_start:g}")
    else:
        unit = (f"{config.epsilon_decay_episodes:,} episodes" if config.epsilon_decay_episodes
                else f"{config.epsilon_decay_updates or config.updates // 2:,} updates")
        parts.append(f"epsilon {config.epsilon_start:g} -> {config.epsilon_end:g} over {unit}")
    preset = config.network_preset()
    parts.append(f"lr {preset.lr:g}")
    if preset.name != "cpu-film":
        parts.append(f"preset {preset.name}")
    if config.target_update != 100:
        parts.append(f"target every {config.target_update}")
    if config.eval_episodes != 50:
        parts.append(f"{config.eval_episodes} evaluation episodes")
    return ", ".join(parts)


def numbered_trials() -> list[tuple[int, object]]:
    """``(n, trial)`` for every probe of :data:`SPECS`: ``n`` is the number its ``# P<n>.`` comment gives."""
    out = []
    for spec in SPECS:
        numbers = [int(n) for n in re.findall(r"^# P(\d+)\.", spec.read_text(), flags=re.M)]
        trials = load_spec(spec)
        if len(numbers) != len(trials):
            raise ValueError(f"{spec}: {len(trials)} trials but {len(numbers)} '# P<n>.' comments; give each "
                             "[[trials]] block one")
        out += list(zip(numbers, trials))
    return sorted(out, key=lambda item: item[0])


def probe_rows(runs: Path = RUNS) -> list[dict]:
    """One dict per probe with a log in ``runs``: its number in the sweep file, name, settings,
    curve, largest drop, episodes, s/update."""
    rows = []
    for number, trial in numbered_trials():
        run_dir = runs / trial.name
        if not (run_dir / "log.jsonl").exists():
            continue
        log = read_log(run_dir)
        curve = [(int(r["step"]), float(r["eval_success"])) for r in log]
        drops = [a[1] - b[1] for a, b in zip(curve, curve[1:])]
        trained = [r for r in log if r["step"] > 0]
        seconds = (log[-1]["wall_time"] - log[0]["wall_time"]) / max(log[-1]["step"] - log[0]["step"], 1)
        goals = sorted(int(k.rsplit("_", 1)[1]) for k in log[0] if k.startswith("goal_success_"))
        by_goal = {g: [(int(r["step"]), r[f"goal_success_{g}"]) for r in log] for g in goals}
        rows.append({"probe": f"P{number}", "name": trial.name, "settings": describe(trial.config), "updates": trial.config.updates,
                     "agent": trial.config.agent, "goal_curves": by_goal,
                     "curve": curve, "largest_drop": round(max(max(drops), 0.0), 2) if drops else None,
                     "episodes_per_eval": [int(r["train_episodes"]) for r in trained],
                     "seconds_per_update_with_evals": round(seconds, 2),
                     "finished": curve[-1][0] >= trial.config.updates})
    return rows


def markdown(rows: list[dict]) -> str:
    """The table: one line per probe, the evaluations at 250 ... 1,500 updates."""
    steps = [250, 500, 750, 1000, 1250, 1500]
    lines = ["| probe | settings | " + " | ".join(f"{s:,}" for s in steps) + " | largest drop | s / update |",
             "|---|---|" + "---|" * len(steps) + "---|---|"]
    for row in rows:
        at = dict(row["curve"])
        cells = [f"{at[s]:.2f}" if s in at else ("-" if s > row["updates"] else "…") for s in steps]
        lines.append(f"| {row['probe']} `{row['name']}` | {row['settings']} | " + " | ".join(cells)
                     + f" | {row['largest_drop'] if row['largest_drop'] is not None else '-'} "
                     f"| {row['seconds_per_update_with_evals']} |")
    return "\n".join(lines) + "\n"


def goal_table(rows: list[dict]) -> str:
    """LEO-DQN-0's probes goal by goal: the greedy evaluation's success at each goal it reached
    (goal g = g steps left; the first goal of an episode is the largest), at 250 ... 1,500 updates.
    "-": no evaluation episode got as far as that goal."""
    steps = [0, 250, 500, 750, 1000, 1250, 1500]
    lines = ["| probe | goal (steps left after it) | " + " | ".join(f"{s:,}" for s in steps) + " |",
             "|---|---|" + "---|" * len(steps)]
    for row in rows:
        if row["agent"] != "leo-dqn":
            continue
        for goal in sorted(row["goal_curves"], reverse=True):
            at = dict(row["goal_curves"][goal])
            cells = [("-" if at[s] is None else f"{at[s]:.2f}") if s in at else
                     ("-" if s > row["updates"] else "…") for s in steps]
            lines.append(f"| {row['probe']} | {goal} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


FIDELITY = ROOT / "results" / "fidelity"
FIGURE_SWEEP = ROOT / "results" / "sweeps" / "paper_figure_authors.toml"
#: the idle seconds per update that scale the plan from this machine's probes to a bf16 CPU and to HB4
BENCH = {"fp32": (FIDELITY / "bench_train_speed_HB2_cpu-film_2core-epyc-fp32.json", "sync_envs_s_per_update"),
         "bf16": (ROOT / "results" / "bench_train_speed_HB2_cpu-film_2core-epyc-bf16.json", "sync_envs"),
         "hb4_bf16": (ROOT / "results" / "bench_train_speed_HB4_cpu-film-wide_2core-epyc-bf16.json", "async_envs")}


def _bench(name: str) -> float:
    path, key = BENCH[name]
    value = json.loads(path.read_text())[key]
    return float(value["seconds_per_update"] if isinstance(value, dict) else value)


def wrong_pick_table() -> str:
    """One row per ``wrong_picks_<TASK>.json``: the shipped and the retrained abstractor on held-out scenes."""
    lines = ["| task | abstractor | trained on | held-out wrong-pick scenes read as nothing built | what it reads instead | held-out expert accuracy |",
             "|---|---|---|---|---|---|"]
    for path in sorted(FIDELITY.glob("wrong_picks_*.json")):
        record = json.loads(path.read_text())
        for key in ("shipped", "retrained"):
            part = record[key]
            reads = part["wrong_picks"]
            others = ", ".join(f"{n} x {k}" for k, n in sorted(reads["readings"].items())
                               if int(k) != record["held_out_scenes"]["label"]) or "-"
            lines.append(f"| {record['task']} | `{Path(part['checkpoint']).name}` | {part['trained_on']} "
                         f"| {round(reads['read_as_nothing_built'] * reads['n'])} of {reads['n']} | {others} "
                         f"| {part['held_out_expert_accuracy']:.3f} |")
    return "\n".join(lines) + "\n"


def plan_text(rows: list[dict]) -> str:
    """The figure's compute plan: its trials and updates (the sweep file), seconds per update measured by
    the probes here, scaled to a bf16 CPU and to HB4's wider networks by the idle benchmarks."""
    if not FIGURE_SWEEP.exists():
        return "(the figure's sweep file is not written yet)\n"
    trials = load_spec(FIGURE_SWEEP)
    hb4 = sum(t.config.updates for t in trials if t.config.task == "HB4")
    other = sum(t.config.updates for t in trials) - hb4
    measured = [r["seconds_per_update_with_evals"] for r in rows if r["finished"] and "preset" not in r["settings"]]
    if not measured:
        return "(no finished probe to measure seconds per update on yet)\n"
    fp32 = sorted(measured)[len(measured) // 2]
    bf16 = fp32 * _bench("bf16") / _bench("fp32")
    hb4_factor = _bench("hb4_bf16") / _bench("bf16")
    lines = [f"`{FIGURE_SWEEP.relative_to(ROOT)}`: {len(trials)} trials, {other + hb4:,} updates "
             f"({hb4:,} of them HB4 with `cpu-film-wide`).", "",
             "| CPU | s / update, `cpu-film`, with evaluations | core-hours | wall hours, 2 at a time | 3-hour sittings |",
             "|---|---|---|---|---|"]
    for kind, seconds in (("no native bf16 (fp32), measured by the probes above (median)", fp32),
                          ("native bf16, scaled by the idle benchmarks", bf16)):
        core_h = (other + hb4 * hb4_factor) * seconds / 3600
        lines.append(f"| {kind} | {seconds:.2f} | {core_h:.0f} | {core_h / 2:.0f} | {core_h / 2 / 3:.0f} |")
    lines += ["", f"HB4's update costs {hb4_factor:.1f} times a `cpu-film` one (the bf16 benchmarks, "
              "`benchmarks/train_speed.py`). The probes' seconds include whatever else ran on the machine "
              "while they trained; on an idle one they are lower."]
    return "\n".join(lines) + "\n"


def figure_progress(out: Path = ROOT / "results" / "sweeps" / "paper_figure_authors") -> str:
    """The figure sweep's trials that have a log so far: eval success every 500 updates and the
    held-out test (100 episodes on the seeds 2,000,000 + i) of the finished ones."""
    if not FIGURE_SWEEP.exists():
        return "(the figure's sweep file is not written yet)\n"
    steps = [0, 500, 1000, 1500, 2000, 2500, 3000]
    lines = ["| trial | " + " | ".join(f"{s:,}" for s in steps) + " | test |", "|---|" + "---|" * (len(steps) + 1)]
    started = 0
    for trial in load_spec(FIGURE_SWEEP):
        run_dir = out / trial.name
        if not (run_dir / "log.jsonl").exists():
            continue
        started += 1
        at = {int(r["step"]): float(r["eval_success"]) for r in read_log(run_dir)}
        test = run_dir / "test_eval.json"
        test_cell = f"{json.loads(test.read_text())['success_rate']:.2f}" if test.exists() else "…"
        lines.append(f"| `{trial.name}` | " + " | ".join(f"{at[s]:.2f}" if s in at else "…" for s in steps)
                     + f" | {test_cell} |")
    total = len(load_spec(FIGURE_SWEEP))
    return f"{started} of {total} trials started.\n\n" + "\n".join(lines) + "\n"


def fill_readme(rows: list[dict]) -> None:
    """Write the five generated parts of ``results/fidelity/README.md`` between their markers."""
    readme = FIDELITY / "README.md"
    text = readme.read_text()
    for marker, body in (("probe table", markdown(rows)), ("goal table", goal_table(rows)),
                         ("wrong-pick table", wrong_pick_table()), ("plan", plan_text(rows)),
                         ("figure progress", figure_progress())):
        start = text.index(f"<!-- {marker}: written by")
        start = text.index("-->", start) + 3
        end = text.index(f"<!-- end of {marker} -->")
        text = text[:start] + "\n" + body + text[end:]
    atomic_write_text(readme, text)


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=RUNS, help="the probes' run directories (default: %(default)s)")
    rows = probe_rows(parser.parse_args().runs)
    atomic_write_text(ROOT / "results" / "fidelity" / "probes.json", json.dumps(rows, indent=2))
    atomic_write_text(ROOT / "results" / "fidelity" / "probes.md", markdown(rows))
    fill_readme(rows)
    print(markdown(rows))


if __name__ == "__main__":
    main()
