"""``leo demo``: the main job of the course in a few minutes on a CPU.

1. Expert episodes of a task, saved, and a picture of the structure being built step by step.
2. A short, real training run of LEO-SDQfD on that task at the default preset (``cpu-film``), with the
   invariant state abstractor shipped in ``results/abstractors/`` (the true abstract state when
   that file is missing), evaluated greedily on held-out seeds. The first ``timed_updates``
   updates are timed first: the demo then says how long the whole run will take on this
   machine, and says so in one line when the machine runs far slower than a CPU of its kind did
   in the training-speed benchmark (:data:`SPEED_REFERENCES`), e.g. because another job holds
   the cores.
3. The learning curve as a PNG, the final evaluation success printed, and the demo's record
   (:data:`RECORD`: what :func:`run_demo` returns, with the CPU kind, seconds per update and wall
   seconds) written as JSON into the out folder.
"""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from leo_tutorial import planner, plots

ROOT = Path(__file__).resolve().parents[1]

#: The demo's record in its out folder (``results/demo/`` keeps a measured one).
RECORD = "leo_demo_run.json"
#: Updates timed before the expected time of the whole run is printed.
TIMED_UPDATES = 10
#: A machine whose seconds per update exceed this many times its CPU kind's is called slow.
SLOW_FACTOR = 3.0
#: Per CPU kind (``"bf16"``: native bf16 kernels, bf16 autocast; ``"fp32"``: none, fp32), the
#: training-speed benchmark of the default preset, one torch thread, idle machine
#: (``benchmarks/train_speed.py``): the result file and the keys of its seconds per update.
SPEED_REFERENCES = {
    "bf16": ("results/bench_train_speed_HB2_cpu-film_2core-epyc-bf16.json", ("sync_envs", "seconds_per_update")),
    "fp32": ("results/fidelity/bench_train_speed_HB2_cpu-film_2core-epyc-fp32.json", ("sync_envs_s_per_update",)),
}


def shipped_abstractor(task: str) -> Path | None:
    """The committed invariant abstractor checkpoint of ``task`` (cpu preset), if present."""
    path = ROOT / "results" / "abstractors" / f"{task.upper()}_cpu_invariant.pt"
    return path if path.exists() else None


def cpu_kind() -> str:
    """``"bf16"`` when this CPU trains the presets in native bf16, ``"fp32"`` when it has no
    native bf16 kernels and the presets run fp32 (:func:`~leo_tutorial.networks.presets.cpu_has_fast_bf16`)."""
    from leo_tutorial.networks.presets import cpu_has_fast_bf16

    return "bf16" if cpu_has_fast_bf16() else "fp32"


def reference_speed(kind: str, root: Path = ROOT) -> dict | None:
    """``{"seconds_per_update", "source"}`` of CPU kind ``kind`` from its benchmark result file
    (:data:`SPEED_REFERENCES`), or None when that file is not there."""
    relative, keys = SPEED_REFERENCES[kind]
    path = Path(root) / relative
    if not path.exists():
        return None
    value = json.loads(path.read_text())
    for key in keys:
        value = value[key]
    return {"seconds_per_update": float(value), "source": relative}


def seconds_per_update(timed_seconds: float, timed_updates: int, evaluations: int, eval_seconds: float) -> float:
    """Seconds per update of ``timed_updates`` updates that took ``timed_seconds`` together with
    ``evaluations`` evaluations of ``eval_seconds`` each. The evaluations' time is an estimate (the
    step-0 evaluation's length); where it is not below ``timed_seconds`` (evaluations varied more than
    the updates took), the evaluations cannot be told apart and the whole time counts: an upper
    bound, never 0."""
    if timed_updates < 1:
        raise ValueError(f"timed_updates={timed_updates!r}: time at least one update")
    updates_only = timed_seconds - evaluations * eval_seconds
    return (updates_only if updates_only > 0 else timed_seconds) / timed_updates


def evaluations_after(done: int, updates: int, eval_every: int) -> int:
    """How many evaluations a run evaluating every ``eval_every`` updates and at its last update
    still makes after update ``done``."""
    return updates // eval_every - done // eval_every + (1 if updates % eval_every else 0)


def expected_seconds(elapsed: float, done: int, updates: int, eval_every: int, per_update: float,
                     eval_seconds: float) -> float:
    """The whole training run's seconds: ``elapsed`` so far (``done`` updates), plus the updates
    and evaluations still to come at the measured speed."""
    return (elapsed + (updates - done) * per_update
            + evaluations_after(done, updates, eval_every) * eval_seconds)


def speed_lines(per_update: float, total_seconds: float, updates: int, timed_updates: int,
                kind: str, reference: dict | None) -> list[str]:
    """What the demo says about its speed: the expected time of the run, and, when the measured
    seconds per update exceed :data:`SLOW_FACTOR` times the reference of this CPU kind, one line
    saying the machine is slow, with both numbers and what to do."""
    lines = [f"expected: about {total_seconds / 60:.1f} min for {updates} updates on this machine "
             f"({per_update:.2f} s per update over the first {timed_updates})"]
    if reference is not None and per_update > SLOW_FACTOR * reference["seconds_per_update"]:
        lines.append(f"this machine is slow for its CPU kind ({kind}): {per_update:.2f} s per update measured, "
                     f"{reference['seconds_per_update']:.2f} s expected (idle, one thread: {reference['source']}); "
                     "another job is probably using the cores: let it finish or stop it (see `top`), "
                     "or train fewer updates with --updates")
    return lines


def machine() -> str:
    """This machine in words: cores and CPU model."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()}-core {model}"


class _Timer:
    """The report callback of the training run: times the first ``timed_updates`` updates from
    the log rows (the step-0 row's ``wall_time`` is the length of one evaluation) and says the
    expected time once."""

    def __init__(self, updates: int, eval_every: int, timed_updates: int, say: Callable[[str], None]):
        self.updates, self.eval_every, self.timed_updates, self.say = updates, eval_every, timed_updates, say
        self.kind = cpu_kind()
        self.reference = reference_speed(self.kind)
        self.started = time.perf_counter()
        self.first = None  # (perf_counter, eval seconds) at the step-0 row
        self.evaluations = 0
        self.per_update = None

    def __call__(self, row: dict) -> None:
        now = time.perf_counter()
        if row["step"] == 0:
            self.first = (now, row["wall_time"])
            return
        if self.first is None or self.per_update is not None:
            return
        self.evaluations += 1
        if row["step"] < self.timed_updates:
            return
        start, eval_seconds = self.first
        self.per_update = seconds_per_update(now - start, row["step"], self.evaluations, eval_seconds)
        if row["step"] < self.updates:
            total = expected_seconds(now - self.started, row["step"], self.updates, self.eval_every,
                                     self.per_update, eval_seconds)
            for line in speed_lines(self.per_update, total, self.updates, row["step"], self.kind, self.reference):
                self.say(line)


def _say(line: str) -> None:
    from tqdm.auto import tqdm

    tqdm.write(line)


def run_demo(task: str = "HB1", episodes: int = 3, out: str | Path = "out/demo", seed: int = 0, updates: int = 300,
             eval_every: int = 100, eval_episodes: int = 20, threads: int | None = None,
             timed_updates: int = TIMED_UPDATES, say: Callable[[str], None] = _say) -> dict:
    """Expert pictures, then ``updates`` LEO-SDQfD updates (0: skip training); ``say`` gets the
    expected time (and the slow-machine line) after the first ``timed_updates`` updates. Writes
    the returned record to ``out/leo_demo_run.json``."""
    if not isinstance(updates, int) or updates < 0:
        raise ValueError(f"updates={updates!r}: use an integer >= 0 (0 skips the training run)")
    if isinstance(timed_updates, bool) or not isinstance(timed_updates, int) or timed_updates < 1:
        raise ValueError(f"timed_updates={timed_updates!r}: use a positive integer")
    began = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    eps = planner.generate(task, episodes, seed=seed)
    seconds = time.perf_counter() - t0
    data = planner.save_episodes(eps, out / f"{task}_expert.npz", seed=seed)
    pictures = []
    for i, ep in enumerate(eps):
        fig = plots.episode_strip(ep, title=f"{task}: expert episode {i} (seed {seed})")
        path = out / f"{task}_episode{i}.png"
        fig.savefig(path, dpi=110)
        pictures.append(str(path))
    result = {"task": task, "episodes": episodes, "expert_seconds": round(seconds, 2), "dataset": str(data),
              "pictures": pictures}
    if updates > 0:
        result.update(_train(task, out, seed, updates, eval_every, eval_episodes, threads, timed_updates, say))
    result.update(command=f"leo demo --task {task} --episodes {episodes} --seed {seed} --out {out} "
                          f"--updates {updates} --eval-every {eval_every} --eval-episodes {eval_episodes}"
                          + (f" --threads {threads}" if threads is not None else ""),
                  cpu=cpu_kind(), machine=machine(), wall_s_total=round(time.perf_counter() - began, 2))
    record = out / RECORD
    record.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return dict(result, record=str(record))


def _train(task: str, out: Path, seed: int, updates: int, eval_every: int, eval_episodes: int, threads: int | None,
           timed_updates: int, say: Callable[[str], None]) -> dict:
    """The training run of :func:`run_demo`. When its first evaluation comes after
    ``timed_updates``, it trains those updates first (one extra evaluation and checkpoint at
    that update; the exploration schedule is the whole run's), then resumes the same run to
    ``updates`` with the planned evaluations and checkpoints."""
    from leo_tutorial.atomic import atomic_write_text
    from leo_tutorial.training import TrainConfig, read_log, resume, run_label, train

    abstractor = shipped_abstractor(task)
    run_dir = out / f"{task}_leo-sdqfd_s{seed}_{time.strftime('%Y%m%d-%H%M%S')}"
    config = TrainConfig(task=task, agent="leo-sdqfd", demos=5, seed=seed, updates=updates,  # the default preset
                         eval_every=eval_every, eval_episodes=eval_episodes, checkpoint_every=max(eval_every, 100),
                         abstractor="invariant" if abstractor else "true",
                         abstractor_path=str(abstractor) if abstractor else None, threads=threads,
                         out=str(run_dir)).resolved()  # TrainConfig's defaults: the authors' protocol
    timer = _Timer(updates, eval_every, min(timed_updates, updates), say)
    t0 = time.perf_counter()
    if min(eval_every, updates) <= timed_updates:
        train(config, report=timer)
    else:
        say(f"timing the first {timed_updates} updates, to tell how long the {updates} will take")
        first = dataclasses.replace(config, updates=timed_updates, eval_every=timed_updates,
                                    checkpoint_every=timed_updates,
                                    epsilon_decay_updates=config.epsilon_decay_updates or max(updates // 2, 1))
        train(first, report=timer)
        atomic_write_text(run_dir / "config.json", json.dumps(dataclasses.asdict(config), indent=2))
        resume(run_dir, report=timer, threads=threads)
    train_seconds = time.perf_counter() - t0
    rows = [r for r in read_log(run_dir) if r["step"] % eval_every == 0 or r["step"] == updates]  # as planned
    steps, success = [r["step"] for r in rows], [r["eval_success"] for r in rows]
    fig = plots.learning_curves({run_label(config): [(np.array(steps), np.array(success, dtype=float))]},
                                title=f"{task}: LEO-SDQfD-5, {config.preset} preset, seed {seed}")
    curve = out / f"{task}_learning_curve.png"
    fig.savefig(curve, dpi=130)
    preset = config.network_preset()
    training = {"epsilon_start": config.epsilon_start, "epsilon_end": config.epsilon_end, "lr": preset.lr,
                "weight_decay": preset.weight_decay, "grad_clamp": preset.grad_clamp,
                "margin_average": preset.margin_average, "leo_miss": config.leo_miss}
    return {"run_dir": str(run_dir), "learning_curve": str(curve), "updates": updates, "training": training,
            "abstractor": config.abstractor, "train_seconds": round(train_seconds, 1),
            "eval_success": list(zip(steps, success)), "final_eval_success": success[-1],
            "seconds_per_update": None if timer.per_update is None else round(timer.per_update, 3),
            "timed_updates": min(timed_updates, updates),
            "expected_seconds_per_update": timer.reference and timer.reference["seconds_per_update"],
            "expected_from": timer.reference and timer.reference["source"]}
