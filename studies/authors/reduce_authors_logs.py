"""Reduce the LEO authors' public training logs (github.com/hmhuy2000/LEO-data) to a small CSV.

    python studies/authors/reduce_authors_logs.py /work/.mirror/hmhuy2000+LEO-data/repo
    python studies/authors/reduce_authors_logs.py path/to/a/checkout --out results/authors

SOURCE is either a bare git mirror (read with ``git show HEAD:path``) or an ordinary checkout
(read from the file system). It writes, next to this script unless ``--out`` says otherwise:

* ``authors_curves.csv`` -- one row per (task, agent, x): ``task, agent, x, env_steps, mean, sem,
  n_seeds``: mean over the seeds of the greedy evaluation success rate at training step ``x``
  and its standard error (sample std, ddof=1, over sqrt(n_seeds); empty when n_seeds == 1).
* ``authors_sources.csv`` -- one row per (task, agent): the folder or file it came from, the
  seeds found, and what the runs' own ``parameters.json`` say (expert episodes, classifier,
  training steps), so every label can be checked against the run's settings.

What the x axis counts (checked in every run, the script fails otherwise): the logs'
``eval_eps_rewards`` holds ``max_train_step / eval_freq`` evaluations of ``num_eval_episodes``
episodes each (plus an empty slot for the next one), made after every ``eval_freq`` (500)
*training steps*; ``num_training_steps`` is ``max_train_step`` (``+ 1`` in the newer runs) and
``num_steps`` is ``num_processes`` (5) times that (in some runs plus a few dozen, < 1 %): one training step = one gradient update after one step of
the 5 envs in lockstep, exactly what ``leo train`` counts as an update. Evaluation ``j``
(0-based) is at ``x = (j + 1) * eval_freq``; there is no evaluation at ``x = 0``. The
authors' own ``plot.py`` plots the same points (``x = 0.5, 1.0, ...`` thousand steps), after an
exponential smoothing (``lpf``, weight 0.8) that is *not* applied here. An evaluation's success
rate is the mean over all its recorded episodes, as in ``plot.py`` (the 5 parallel eval envs
sometimes record 101-104 episodes instead of 100).

HB3 has no per-run logs in that repository, only wandb exports ``h3/{dqn,sdqfd}_{equi,normal}/
h3.csv`` (columns ``s0 .. s3 - mean evaluate return`` per step); they are reduced the same way.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import pickle
import re
import subprocess
from pathlib import Path

import numpy as np

REPO_URL = "https://github.com/hmhuy2000/LEO-data"
TASK_FOLDERS = {"new_block_stacking": "BS", "new_house_building_1": "HB1", "new_house_building_2": "HB2",
                "new_house_building_4": "HB4"}  # new_1l2b2r is not one of the course's five tasks
HB3_CSVS = {"h3/dqn_equi/h3.csv": "LEO-DQN-15", "h3/dqn_normal/h3.csv": "LEO-DQN-15 [cnn abstractor]",
            "h3/sdqfd_equi/h3.csv": "LEO-SDQfD-15", "h3/sdqfd_normal/h3.csv": "LEO-SDQfD-15 [cnn abstractor]"}
#: the authors' classifier names -> the course's abstractor words (``leo train --abstractor``)
CLASSIFIERS = {"normal": "cnn", "old": "cnn", "equi": "invariant", "perfect": "true"}
FOLDER = re.compile(r"^(?P<leo>G-)?(?P<algo>DQN|SDQfD|DQfD)_(?P<kind>Original|Old_Classifier|Perfect_Classifier|"
                    r"equi_Classifier|Equi_Classifier)_(?P<demos>\d+)$")
COLUMNS = ["task", "agent", "x", "env_steps", "mean", "sem", "n_seeds"]


class Source:
    """Read files of the authors' repository from a bare git mirror or a checkout."""

    def __init__(self, path):
        self.path = Path(path)
        self.bare = (self.path / "HEAD").is_file() and (self.path / "objects").is_dir()
        if not self.bare and not self.path.is_dir():
            raise FileNotFoundError(f"{self.path}: neither a git mirror nor a checkout of {REPO_URL}")

    def _git(self, *args) -> bytes:
        flag = ["--git-dir", str(self.path)] if self.bare else ["-C", str(self.path)]
        return subprocess.run(["git", *flag, *args], check=True, capture_output=True).stdout

    def commit(self) -> str:
        return self._git("rev-parse", "HEAD").decode().strip()

    def files(self) -> list[str]:
        if self.bare:
            return self._git("ls-tree", "-r", "--name-only", "HEAD").decode().splitlines()
        return sorted(str(p.relative_to(self.path)) for p in self.path.rglob("*") if p.is_file()
                      and ".git" not in p.parts)

    def read(self, name: str) -> bytes:
        return self._git("show", f"HEAD:{name}") if self.bare else (self.path / name).read_bytes()


def label_of(task: str, folder: str) -> str | None:
    """The course's run label (``train.run_label``) for one of the authors' run folders, or None
    for folders that are not a curve of the paper (``bad_*``, unknown names)."""
    match = FOLDER.match(folder)
    if match is None:
        return None
    algo = {"DQN": "DQN", "SDQfD": "SDQfD", "DQfD": "DQfD"}[match["algo"]]
    demos = int(match["demos"])
    if not match["leo"]:
        return f"{algo}-{demos}"
    abstractor = CLASSIFIERS[match["kind"].split("_")[0].lower()]
    return f"LEO-{algo}-{demos}" + ("" if abstractor == "invariant" else f" [{abstractor} abstractor]")


def _seed_curve(log: dict, params: dict, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``(x, success)`` of one run's ``log_data.pkl``; checks what the x axis counts."""
    every, total = int(params["eval_freq"]), int(params["max_train_step"])
    evals = [np.asarray(e, dtype=float) for e in log["eval_eps_rewards"] if len(e)]
    if len(evals) != total // every or log["num_eval_intervals"] != total // every:
        raise ValueError(f"{where}: {len(evals)} evaluations, expected max_train_step / eval_freq = {total // every}")
    trained = log["num_training_steps"]  # total (older runs) or total + 1 (newer ones count from 1)
    if trained not in (total, total + 1) or not 1 <= log["num_steps"] / (trained * int(params["num_processes"])) < 1.01:
        raise ValueError(f"{where}: num_training_steps={log['num_training_steps']}, num_steps={log['num_steps']} "
                         f"do not match max_train_step={total} x num_processes={params['num_processes']}")
    wanted, parallel = int(params["num_eval_episodes"]), int(params.get("num_eval_processes", 5))
    if any(not wanted <= len(e) < wanted + parallel for e in evals):  # parallel envs may overshoot by a few
        raise ValueError(f"{where}: an evaluation without num_eval_episodes={wanted} episodes")
    return every * np.arange(1, len(evals) + 1), np.array([e.mean() for e in evals])


def _reduce(task: str, agent: str, seeds: list[tuple[np.ndarray, np.ndarray]], n_envs: int = 5) -> list[dict]:
    """Mean and standard error over seeds at the steps every seed has."""
    common = sorted(set.intersection(*[set(x.tolist()) for x, _ in seeds]))
    rows = []
    for x in common:
        values = np.array([dict(zip(xs.tolist(), ys.tolist()))[x] for xs, ys in seeds])
        sem = values.std(ddof=1) / math.sqrt(len(values)) if len(values) > 1 else None
        rows.append({"task": task, "agent": agent, "x": int(x), "env_steps": int(x) * n_envs,
                     "mean": round(float(values.mean()), 4), "sem": None if sem is None else round(float(sem), 4),
                     "n_seeds": len(values)})
    return rows


def reduce(source: Source, every: int = 500) -> tuple[list[dict], list[dict]]:
    """``(curve rows, source rows)`` for the course's five tasks; ``every``: keep x multiples of it."""
    files = source.files()
    runs: dict = {}  # (task, folder) -> [run folder]
    for name in files:
        parts = name.split("/")
        if len(parts) == 4 and parts[0] in TASK_FOLDERS and parts[3] == "log_data.pkl":
            runs.setdefault((TASK_FOLDERS[parts[0]], parts[0], parts[1]), []).append("/".join(parts[:3]))
    curves, sources = [], []
    for (task, task_folder, folder), run_folders in sorted(runs.items()):
        agent = label_of(task, folder)
        if agent is None:
            continue
        seeds, params_seen = [], []
        for run in sorted(run_folders):
            params = json.loads(source.read(f"{run}/parameters.json"))
            log = pickle.loads(source.read(f"{run}/log_data.pkl"))  # plain dict of lists and ints
            seeds.append(_seed_curve(log, params, run))
            params_seen.append(params)
        curves += _reduce(task, agent, seeds, n_envs=int(params_seen[0]["num_processes"]))
        sources.append({"task": task, "agent": agent, "path": f"{task_folder}/{folder}/*/log_data.pkl",
                        "n_seeds": len(seeds), "seeds": " ".join(str(p["seed"]) for p in params_seen),
                        "planner_episode": " ".join(sorted({str(p["planner_episode"]) for p in params_seen})),
                        "classifier_name": " ".join(sorted({str(p.get("classifier_name")) for p in params_seen})),
                        "workspace_size": " ".join(sorted({str(p.get("workspace_size")) for p in params_seen})),
                        "max_train_step": params_seen[0]["max_train_step"],
                        "num_eval_episodes": params_seen[0]["num_eval_episodes"]})
    for name, agent in HB3_CSVS.items():
        table = list(csv.DictReader(io.StringIO(source.read(name).decode())))
        columns = [c for c in table[0] if c.endswith("mean evaluate return")]
        seeds = [(np.array([int(r["Step"]) for r in table if r[c] != ""]),
                  np.array([float(r[c]) for r in table if r[c] != ""])) for c in columns]
        curves += _reduce("HB3", agent, seeds)
        sources.append({"task": "HB3", "agent": agent, "path": name, "n_seeds": len(seeds),
                        "seeds": " ".join(c.split(" ")[0] for c in columns), "planner_episode": "",
                        "classifier_name": name.split("/")[1].split("_")[1], "max_train_step": max(seeds[0][0]),
                        "num_eval_episodes": ""})
    curves = [r for r in curves if r["x"] % every == 0]
    return curves, sources


def write_csv(path: Path, rows: list[dict], columns: list[str]) -> None:
    from leo_tutorial.atomic import atomic_write_text

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})
    atomic_write_text(path, buffer.getvalue())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("source", help="bare git mirror or checkout of " + REPO_URL)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[2] / "results" / "authors"))
    parser.add_argument("--every", type=int, default=500, help="keep training steps that are multiples of this")
    args = parser.parse_args(argv)
    source = Source(args.source)
    curves, sources = reduce(source, args.every)
    out = Path(args.out)
    write_csv(out / "authors_curves.csv", curves, COLUMNS)
    write_csv(out / "authors_sources.csv", sources, ["task", "agent", "path", "n_seeds", "seeds", "planner_episode",
                                                     "classifier_name", "workspace_size", "max_train_step",
                                                     "num_eval_episodes"])
    print(f"{REPO_URL} @ {source.commit()}: {len(curves)} rows, {len(sources)} curves -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
