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
        rows.append({"probe": f"P{number}", "name": trial.name, "settings": describe(trial.config), "updates": trial.config.updates,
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


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=RUNS, help="the probes' run directories (default: %(default)s)")
    rows = probe_rows(parser.parse_args().runs)
    atomic_write_text(ROOT / "results" / "fidelity" / "probes.json", json.dumps(rows, indent=2))
    atomic_write_text(ROOT / "results" / "fidelity" / "probes.md", markdown(rows))
    print(markdown(rows))


if __name__ == "__main__":
    main()
