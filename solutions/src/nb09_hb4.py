"""Source of solutions/09_full_hb4_training.ipynb (run: python solutions/src/nb09_hb4.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, recorded, solution, write_notebook

RUNS = "results/runs/hb4-leo-sdqfd-25-"
# 100 held-out episodes (seeds 2,000,000 + i) of the recorded agents, under the task's current rule
COMMITTEE_S0, COMMITTEE_S1 = (f"{RUNS}committee-s{s}-filmwide/eval100_step1000_pairrule.json" for s in (0, 1))
ONPOLICY2_S0, ONPOLICY2_S1 = (f"{RUNS}committee-s{s}-filmwide/eval100_step1000_onpolicy2.json" for s in (0, 1))
EXPERT_S0, EXPERT_S1 = (f"{RUNS}expertonly-s{s}-filmwide/run/test_eval.json" for s in (0, 1))
COMMITTEE_LOG_S0, COMMITTEE_LOG_S1 = (f"{RUNS}committee-s{s}-filmwide/run/log.jsonl" for s in (0, 1))


ONPOLICY3_S0, ONPOLICY3_S1 = (f"{RUNS}committee-s{s}-filmwide/eval100_step1000_onpolicy3.json" for s in (0, 1))
EXPERT_LOG_S0, EXPERT_LOG_S1 = (f"{RUNS}expertonly-s{s}-filmwide/run/log.jsonl" for s in (0, 1))
TRUE_LOG = f"{RUNS}true-s0-filmwide/run/log.jsonl"
TRUE_EVAL = "results/hb4/eval100_true_s0_step10000.json"
SDQFD_25, SDQFD_100 = (f"results/runs/hb4-sdqfd-{d}-s0-filmwide/eval100_step3000.json" for d in (25, 100))
SELECT_S1 = "results/hb4/select_committee_s1_onpolicy2.json"
DIAGNOSIS = "results/runs/hb4-leo-sdqfd-25-inv-s0/diagnosis/diagnosis.json"
AMBIGUOUS = "results/hb4/ambiguous_pairs.json"
CPU_LOG = "results/runs/hb4-leo-sdqfd-25-inv-s0/run/log.jsonl"  # the first HB4 run (`cpu` preset), 51 rows
SOURCES = "results/hb4/expert_only_sources.json"  # studies/hb4_expert_only_sources.py


def rate(path):
    """The success rate of a 100-episode evaluation, as the prose quotes it (0.85)."""
    return recorded(path, "success_rate")


def agreement(path, fmt="{:.2f}"):
    """How often the abstractor was right on the states of an evaluation's episodes."""
    return recorded(path, "abstractor_agreement", fmt)


def seconds(log, row):
    """A log row's ``wall_time`` in seconds (a float), for the table's times and per-update costs."""
    return float(recorded(log, f"{row}.wall_time", "{}"))


def run_time(log, row=-1):
    """A log row's ``wall_time`` as the table writes it: '3,974 s (1 h 6 min)'."""
    s = seconds(log, row)
    hours, minutes = divmod(round(s / 60), 60)
    return f"{s:,.0f} s ({hours} h {minutes} min)" if hours else f"{s:,.0f} s ({minutes} min)"


# Seconds per update of the two committee runs (no native bf16) and of the perfect-label run (bf16).
COST_FAST, COST_SLOW = sorted(seconds(log, 2) / 1000 for log in (COMMITTEE_LOG_S0, COMMITTEE_LOG_S1))
COST_BF16 = seconds(TRUE_LOG, 20) / float(recorded(TRUE_LOG, "20.step", "{}"))


cells = [
    md("""
    # 09 · The full HB4 training run

    Everything comes together: LEO-SDQfD-25 on **HB4** (the hardest task: 11 abstract states, 10
    actions for the expert, 20 allowed), with the invariant state abstractor of notebook 04
    choosing the goals and 25 expert episodes, for the paper's 25 000 updates. This notebook
    *is* the run: set the parameters in the next cell, run everything, and come back later.

    * **resumable**: every run writes atomic checkpoints; if the out folder already holds a run,
      the training cell resumes it (after a crash, a closed laptop, a killed kernel) instead of
      starting over;
    * **live**: training goes in chunks of `EVAL_EVERY` updates, and after each chunk a progress
      line and the learning curve are updated in place;
    * at the end your curve is drawn beside the runs recorded in `results/runs/` (SDQfD and LEO),
      on the same budget, and beside the paper authors' own mean curves (from their public logs).

    **Learning goals.** Run a multi-hour experiment the way researchers do (measure the cost
    first, train in resumable chunks, continue in the background); read a learning curve against
    the paper's; measure where the state abstractor goes wrong, the limitation the paper names.

    **Time** (measured on the course's 2-core laptops-class CPUs, table under "How long will it
    take?"): the class option, `UPDATES = 1_000`, takes 40-66 min on a CPU without native bf16 and
    about 16 min on one with it (3,000 updates took 49 min there); the full 25,000 updates take
    16-28 h, or about 5 h with bf16. The cell after the parameters measures your machine.

    **Graded**: the configuration (1 point), your handed-in run, complete and replayable (1), the abstractor-agreement
    exercise (2), and your trained agent (3), played by the grader on held-out scenes: hand in
    the run folder with the notebook (the section "What is graded" says how).

    In quick mode (`LEO_QUICK=1`, as in CI) the same cells run a toy version in seconds.
    """),
    md("""
    ## Parameters

    Change them here and only here. `SEEDS`: one run per seed (the paper averages 4 or more;
    on a laptop start with one). `OUT`: the folder of the runs, one sub-folder per seed,
    relative to this notebook's folder.
    """),
    code("""
    TASK = "HB4"
    AGENT = "leo-sdqfd"
    DEMOS = 25                      # expert episodes (the paper: 25 for LEO on HB4, 100 for the baselines)
    SEEDS = [0]
    PRESET = "cpu-film-wide"        # network preset (notebook 05; chosen by the HB4 probe, results/probe/)
    UPDATES = 25_000                # training steps (gradient updates), as the paper counts them
    #         class option: UPDATES = 1_000 (both recorded committee runs passed 0.80 on 100 held-out
    #         episodes there; 40-66 min on a 2-core AVX2 CPU: the table under "How long will it take?")
    EVAL_EVERY = 500                # updates between evaluations = one chunk
    EVAL_EPISODES = 20              # greedy episodes per evaluation
    ABSTRACTOR = "invariant"        # "invariant" (notebook 04's), "cnn", or "true" (perfect labels)
    COMMITTEE = "expert-only"       # three abstractors must agree, else "nothing built" and LEO resets (see below):
    #         "expert-only" (expert observations only), "simulator-labelled" (a course extension that needs
    #         the simulator's task checks), or None (one abstractor, the paper's recipe)
    OUTLIER_DETECTOR = False        # or: flag scenes unlike any expert state (results/outliers/); used without COMMITTEE
    EPSILON = 0.0                   # exploration; the authors' HB4 runs use 0 throughout
    ASYNC_ENVS = True               # step the 5 envs in a second process while the update runs
    OUT = "runs/hb4"

    from leo_tutorial import quick
    if quick.is_quick():            # CI: a toy run of the same cells, in seconds
        import tempfile
        UPDATES, EVAL_EVERY, EVAL_EPISODES, ABSTRACTOR = 4, 2, 1, "true"
        OUT = tempfile.mkdtemp(prefix="hb4_")
    TINY = quick.pick(full={}, quick=dict(heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2,
                                          max_steps=4, target_update=2))
    ASYNC_ENVS = quick.pick(full=ASYNC_ENVS, quick=False)
    DEMOS = quick.pick(full=DEMOS, quick=1)
    """),
    code("""
    import json, os, time
    from pathlib import Path
    import numpy as np
    import matplotlib.pyplot as plt
    from IPython.display import Markdown, display
    import leo_tutorial
    from leo_tutorial import checks, plots
    from leo_tutorial.train import (TrainConfig, curves_of, latest_checkpoint, load_config, read_log, resume,
                                    run_label, train)

    REPO = Path(leo_tutorial.__file__).resolve().parents[1]
    # abstractors go with image sizes, not network presets: every cpu* preset uses 64 x 64 heightmaps
    abstractor_path = REPO / "results" / "abstractors" / f"{TASK}_cpu_invariant.pt"
    detector_path = REPO / "results" / "abstractors" / f"{TASK}_cpu_invariant_ood.npz"
    if ABSTRACTOR == "invariant" and not abstractor_path.exists():
        print(f"{abstractor_path} not found (train it in notebook 04): using the perfect labels instead")
        ABSTRACTOR = "true"
    MEMBERS = {"expert-only": ("", "_wrongstacks", "_expert_s1"),       # trained on expert observations only
               "simulator-labelled": ("", "_nearmiss", "_offpath")}       # + scenes the task's checks labelled
    if COMMITTEE not in (None, False, *MEMBERS):
        raise ValueError(f"COMMITTEE={COMMITTEE!r}: use 'expert-only', 'simulator-labelled' or None")
    committee = [REPO / "results" / "abstractors" / f"{TASK}_cpu_invariant{kind}.pt" for kind in MEMBERS.get(COMMITTEE, ())]
    if committee and ABSTRACTOR == "invariant" and all(p.exists() for p in committee):
        abstractor_path = ",".join(str(p) for p in committee)   # one answer only where all three agree
    use_detector = OUTLIER_DETECTOR and ABSTRACTOR != "true" and detector_path.exists() and "," not in str(abstractor_path)

    # the optimiser and missed-goal rule of the course's recorded HB4 runs (the table below): the preset's Adam
    # (no weight decay, no clamp, the margin averaged over the expert rows) and a missed goal that is terminal
    RECIPE = dict(weight_decay=None, grad_clamp=None, margin_average=None, leo_miss="terminal")

    def make_config(seed):
        return TrainConfig(task=TASK, agent=AGENT, demos=DEMOS, seed=seed, preset=PRESET, updates=UPDATES,
                           eval_every=EVAL_EVERY, eval_episodes=EVAL_EPISODES, checkpoint_every=EVAL_EVERY,
                           epsilon_start=EPSILON, epsilon_end=EPSILON, epsilon_decay_updates=max(UPDATES // 2, 1),
                           abstractor=ABSTRACTOR, abstractor_path=str(abstractor_path) if ABSTRACTOR != "true" else None,
                           outlier_detector=str(detector_path) if use_detector else None, async_envs=ASYNC_ENVS,
                           threads=1, progress=False, out=str(Path(OUT) / f"seed{seed}"), **TINY, **RECIPE)

    configs = [make_config(seed) for seed in SEEDS]
    print(f"{len(configs)} run(s): {run_label(configs[0])} on {TASK}, {UPDATES} updates, abstractor {ABSTRACTOR}, "
          f"out {OUT}")
    """),
    check("checks.nb09.check_config(configs)", grade_id="check_config", points=1),
    md("""
    > **Paper vs this course** (what differs here, and why)
    >
    > | | the paper / the authors' code (`hmhuy2000/LEO`) | this course |
    > |---|---|---|
    > | budget | "25,000 environment steps" in the text; in the authors' code and logs these are 25,000 *training steps*, one gradient update per step of 5 parallel environments, so 125,000 environment transitions | the same: `UPDATES = 25_000` updates, 125,000 transitions |
    > | Q_xy | 128 x 128 heightmap, D4 U-Net with 16-32-64-128 regular fields; the goal enters as an equivariant dynamic filter over the 16 regular fields before both heads | 64 x 64, 4-8-16-16 fields (`cpu-film-wide`); the goal scales and shifts every regular field of the bottleneck and decoder (FiLM): cheaper on a CPU, and on the HB4 probe (`results/probe/`) it imitates the demos far better than the first course version's small dynamic filter |
    > | learning rate | Adam 1e-4 (+ weight decay 1e-5, gradients clamped to +-1) | Adam 1e-3, no decay, no clamp: at 1e-4 our 250 times smaller networks did not fit the 25 demos in 1000 updates (the probe) |
    > | exploration | the authors' HB4 runs: epsilon 0 throughout (their `parameters.json`) | `EPSILON = 0.0`, the same |
    > | a missed goal | reward -1, the environment resets; the transition bootstraps from the reset state | reward -1, reset, and the transition is terminal (nothing to bootstrap: the goal is over) |
    > | state abstractor | trained 12,000 steps; no outlier handling ("cannot currently handle outliers", future work) | trained 6,000 steps (99.8 % on held-out expert states) and by default a committee of three that must agree, else the scene counts as "nothing built" and LEO resets there, as the paper proposes for outliers. `COMMITTEE = "expert-only"`: the paper's recipe, a second seed, and one also trained on *wrong stacks* (objects stacked in relations the expert never builds, labelled "nothing built" by construction); no label from the simulator's task checks. `"simulator-labelled"`: the paper's recipe, plus near misses, plus near misses and random picks and places, labelled by the task's checks, which a real robot would not have. Or an outlier detector on the abstractor's features (`OUTLIER_DETECTOR`, `results/outliers/`) |
    > | evaluation | 100 episodes every 500 steps, 4 seeds | 20 episodes every 500 updates (each costs minutes here), 100 at the end; one or two seeds |
    """),
    md("""
    Two fields matter for training in chunks. `checkpoint_every = EVAL_EVERY`, so every chunk
    ends with an evaluation row and a checkpoint. And `epsilon_decay_updates = UPDATES // 2`:
    by default ε decays over half of `config.updates`, and we raise `updates` chunk by chunk
    (below), so the schedule must be pinned to the whole run.

    ## How long will it take?

    Before committing to hours, measure: a short run of the same configuration in a scratch
    folder, timed. The log's `wall_time` column separates the evaluation at step 0 from the
    updates; setup (planning the expert episodes, building the networks) is the rest.
    """),
    code("""
    import dataclasses, tempfile
    bench_updates = quick.pick(full=10, quick=2)
    bench = dataclasses.replace(configs[0], updates=bench_updates, eval_every=bench_updates,
                                checkpoint_every=bench_updates, out=tempfile.mkdtemp(prefix="bench_"))
    started = time.perf_counter()
    train(bench)
    total = time.perf_counter() - started
    rows = read_log(bench.out)
    eval_s = rows[0]["wall_time"]                                  # one evaluation of EVAL_EPISODES episodes
    update_s = max(rows[-1]["wall_time"] - 2 * eval_s, 1e-6) / bench_updates
    setup_s = total - rows[-1]["wall_time"]                        # planning the demos, building nets and envs
    n_evals = UPDATES // EVAL_EVERY + 1
    estimate = UPDATES * update_s + n_evals * eval_s + (UPDATES // EVAL_EVERY) * setup_s
    print(f"measured on this machine ({os.cpu_count()} cores): {update_s:.2f} s per update, "
          f"{eval_s:.1f} s per evaluation ({EVAL_EPISODES} episodes), {setup_s:.1f} s setup (at most that per chunk)")
    print(f"estimate for {len(SEEDS)} x {UPDATES} updates with {n_evals} evaluations: "
          f"{len(SEEDS) * estimate / 3600:.1f} h ({len(SEEDS) * estimate:.0f} s)")
    """),
    md(f"""
    Measured on the course's 2-core CPUs with these settings (`cpu-film-wide`, a committee, one
    torch thread, the environments in a second process, the other core busy with a second run;
    the first two rows used the simulator-labelled committee, the last two the expert-only one):

    | recorded run | CPU | updates | run time (log's `wall_time`) | 100 held-out episodes |
    |---|---|---|---|---|
    | `hb4-leo-sdqfd-25-committee-s0-filmwide` | AMD EPYC, AVX2 only (fp32) | {recorded(COMMITTEE_LOG_S0, "2.step", "{:,}")} | {run_time(COMMITTEE_LOG_S0, 2)} | {rate(COMMITTEE_S0)} |
    | `hb4-leo-sdqfd-25-committee-s1-filmwide` | AMD EPYC, AVX2 only (fp32) | {recorded(COMMITTEE_LOG_S1, "2.step", "{:,}")} | {run_time(COMMITTEE_LOG_S1, 2)} | {rate(COMMITTEE_S1)} |
    | `hb4-leo-sdqfd-25-true-s0-filmwide` (perfect labels) | a CPU with bf16 | {recorded(TRUE_LOG, "20.step", "{:,}")} | {run_time(TRUE_LOG, 20)} | {rate(TRUE_EVAL)} |
    | `hb4-leo-sdqfd-25-expertonly-s0-filmwide` (expert-only committee) | AMD EPYC with bf16 | {recorded(EXPERT_S0, "update", "{:,}")} | {run_time(EXPERT_LOG_S0)} | {rate(EXPERT_S0)} |
    | `hb4-leo-sdqfd-25-expertonly-s1-filmwide` (expert-only committee) | AMD EPYC with bf16 | {recorded(EXPERT_S1, "update", "{:,}")} | {run_time(EXPERT_LOG_S1)} | {rate(EXPERT_S1)} |

    So on a CPU without native bf16 an update costs {COST_FAST:.1f}-{COST_SLOW:.1f} s here: the default 25,000 updates
    would take {25_000 * COST_FAST / 3600:.0f}-{25_000 * COST_SLOW / 3600:.0f} h, and the class option of 1,000 updates {1000 * COST_FAST / 60:.0f}-{1000 * COST_SLOW / 60:.0f} min. On a CPU with bf16 an
    update of the perfect-label run took about {COST_BF16:.1f} s (25,000 in about {25_000 * COST_BF16 / 3600:.0f} h). Oversubscribing the cores (two runs with two
    torch threads each) makes everything several times slower. The estimate above is for *this*
    machine as it is now (the evaluation at step 0 is slow: an untrained agent uses all 20 steps
    of every episode). A GPU or more cores shortens it a lot; so do a smaller `UPDATES` or fewer
    `EVAL_EPISODES` (noisier points).

    ## Train: in chunks, resumable, live

    There is no callback in `train`, but there does not need to be one: `resume(run_dir,
    updates=N)` continues a run from its checkpoint, exactly where it stopped (same RNG states,
    same episodes), and trains it on to N updates in all. So each chunk resumes to the next
    multiple of `EVAL_EVERY`; between chunks we read the log and redraw. Interrupt the cell
    whenever you like (or lose the kernel): running it again picks up from the last checkpoint.
    Or leave the notebook: the cell after the next prints the terminal command that continues
    the same run in the background, and this notebook shows its curve when you come back.
    """),
    code("""
    from leo_tutorial.train import updates_done as steps_done   # updates in the run's newest checkpoint

    def same_run(config, run_dir):
        \"\"\"The folder's run has this notebook's settings (all but the moving target `updates`).\"\"\"
        old = dataclasses.asdict(load_config(run_dir))
        new = dataclasses.asdict(config)
        return [k for k in new if k not in ("updates", "progress") and old[k] != new[k]]

    def terminal_command(config):
        \"\"\"The shell command that trains this run to UPDATES in the background (logs beside the run).\"\"\"
        run_dir = Path(config.out).resolve()
        if (run_dir / "config.json").exists():
            args = f"--resume {run_dir} --updates {UPDATES}"
        else:
            defaults = TrainConfig()
            changed = {k: v for k, v in dataclasses.asdict(config).items()
                       if v != getattr(defaults, k) and k not in ("progress", "out", "updates")}
            args = " ".join(f"--{k.replace('_', '-')} {'none' if v is None else v}" for k, v in changed.items())
            args += f" --updates {UPDATES} --out {run_dir}"
        return f"nohup {REPO / '.venv' / 'bin' / 'leo'} train {args} > {run_dir}.log 2>&1 &"

    def figure_of(run_dirs):
        fig = plots.learning_curves({f"yours: {k}": v for k, v in curves_of(run_dirs).items()},
                                    title=f"{TASK}: your run(s), live")
        fig.axes[0].set_xlim(0, UPDATES)
        return fig
    """),
    md("""
    To train in the background instead (close the notebook, come back tomorrow), run this in a
    terminal; the loop below then only finds the updates already done and draws them.
    """),
    code("""
    for config in configs:
        print(terminal_command(config))
    """),
    code("""
    run_dirs = [Path(c.out) for c in configs]
    progress = display(Markdown("starting..."), display_id=True)
    curve = None
    for config, run_dir in zip(configs, run_dirs):
        if (run_dir / "config.json").exists():
            changed = same_run(config, run_dir)
            if changed:
                raise ValueError(f"{run_dir} holds a run with other settings ({changed}): choose another OUT")
    while min(steps_done(d) for d in run_dirs) < UPDATES:
        for config, run_dir in zip(configs, run_dirs):
            done = steps_done(run_dir)
            if done >= UPDATES:
                continue
            target = min((done // EVAL_EVERY + 1) * EVAL_EVERY, UPDATES)
            started = time.perf_counter()
            if not (run_dir / "config.json").exists():
                train(dataclasses.replace(config, updates=target))
            else:
                resume(run_dir, updates=target)
            chunk_s = time.perf_counter() - started
            last = read_log(run_dir)[-1]
            left = sum(UPDATES - steps_done(d) for d in run_dirs)
            progress.update(Markdown(f"seed {config.seed}: update {last['step']}/{UPDATES} "
                            f"({100 * last['step'] / UPDATES:.0f}%), eval success {last['eval_success']:.2f}, "
                            f"{chunk_s / max(target - done, 1):.2f} s/update in the last chunk, "
                            f"about {left * chunk_s / max(target - done, 1) / 3600:.1f} h left"))
            fig = figure_of(run_dirs)
            if curve is None:
                curve = display(fig, display_id=True)
            else:
                curve.update(fig)
            plt.close(fig)
    print("all runs at", UPDATES, "updates:", [str(d) for d in run_dirs])
    """),
    check("checks.nb09.check_run_complete(run_dirs, UPDATES)", grade_id="check_run_complete", points=1),
    md("""
    ## What is graded: your trained agent

    The points of this notebook come mostly from what your agent can do, not from the notebook
    having run. Hand in the run folders beside the notebook, as the training cell left them:

    ```
    <your folder>/09_full_hb4_training.ipynb
    <your folder>/runs/hb4/seed0/config.json, log.jsonl, checkpoints/latest.json,
                                checkpoints/step_<last update>/state.pt
    ```

    (`replay.npz` next to `state.pt` is the replay buffer, only needed to train on: you may leave
    it out.) The grader first checks that each folder is the course's run (the class option of
    1,000 updates or the full 25,000), then replays the log's last evaluation from the checkpoint
    on the same seeds: it must come out as logged, so a log and a checkpoint that do not belong
    together score nothing. Then it plays your agent greedily on held-out scenes it draws itself
    and gives the points by the success rate (thresholds set by your instructor). The check
    below does the same on seeds of its own, so you see what to expect.
    """),
    check("checks.nb09.check_trained_agent(run_dirs, episodes=quick.pick(full=20, quick=1))",
          grade_id="check_trained_agent", points=3),
    md("""
    ## Your curve beside the recorded runs

    `results/runs/<name>/run/` holds the logs of the runs recorded for this course (SDQfD and
    LEO on HB1 and HB4, some still running or stopped early: each is drawn as far as its log
    goes, and a folder without a readable log is skipped). Your runs are drawn on the same axes,
    each recorded run cut at your budget of `UPDATES` updates. Recorded runs are drawn one curve
    per seed, since they stopped at different steps; your seeds are averaged on the steps they
    share (shaded: one standard error). Dashed: the paper authors' own mean curves over 4 seeds,
    from their public training logs (`hmhuy2000/LEO-data`, reduced to
    `results/authors/authors_curves.csv` by `studies/authors/reduce_authors_logs.py`), with one
    standard error shaded. Their x axis counts gradient updates too (5 environment steps each).
    """),
    code("""
    def recorded_curves(task, budget=None):
        \"\"\"{label: [(steps, success), ...]} of the recorded runs of `task` under results/runs/.\"\"\"
        curves = {}
        for run_dir in sorted((REPO / "results" / "runs").glob(f"{task.lower()}-*/run")):
            try:
                config = load_config(run_dir)
                (label, runs), = curves_of([run_dir]).items()
            except Exception as exc:                       # partial or missing log: skip it, say so
                print(f"skipped {run_dir.parent.name}: {type(exc).__name__}")
                continue
            steps, success = runs[0]
            if budget is not None:
                steps, success = steps[steps <= budget], success[steps <= budget]
            if len(steps):
                print(f"{run_dir.parent.name}: {label}, {len(steps)} evaluations up to update {steps[-1]}")
                curves[f"recorded: {label}, seed {config.seed}"] = [(steps, success)]
        return curves

    from leo_tutorial.figure import DEFAULT_AUTHORS, load_authors
    authors = load_authors() if DEFAULT_AUTHORS.exists() else {}
    AUTHORS_SHOWN = ("LEO-SDQfD-25", "LEO-SDQfD-25 [true abstractor]", "SDQfD-100",
                     "LEO-SDQfD-5 [cnn abstractor]", "LEO-SDQfD-5 [true abstractor]", "SDQfD-5")
    budget = quick.pick(full=UPDATES, quick=None)          # quick mode: the toy run is too short to cut at
    tasks = [TASK] + (["HB1"] if TASK != "HB1" else [])
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        curves = recorded_curves(task, budget)
        if task == TASK:
            curves.update({f"yours: {k}": v for k, v in curves_of(run_dirs).items()})
        if not any(k.startswith("recorded: SDQfD") for k in curves):
            print(f"{task}: no recorded SDQfD run yet (results/runs/{task.lower()}-sdqfd-*)")
        if curves:
            plots.learning_curves(curves, ax=ax, title=task)
        else:
            ax.set_title(f"{task}: no runs recorded yet", fontsize=10)
        for (t, label), (x, mean, sem) in sorted(authors.items()):
            if t == task and label in AUTHORS_SHOWN:
                keep = x <= (budget or x.max())
                line, = ax.plot(x[keep], mean[keep], "--", lw=1.2, label=f"authors: {label}")
                ax.fill_between(x[keep], (mean - sem)[keep], (mean + sem)[keep], color=line.get_color(), alpha=0.1)
        ax.legend(fontsize=6)
    fig.tight_layout()
    """),
    md(f"""
    What to look for (the paper's Fig. 5): on HB4 LEO-SDQfD-25 climbs well before SDQfD-100,
    which on the same budget stays near zero for a long time — one expert episode gives LEO ten
    reachable goals, while SDQfD waits for the sparse reward of a finished structure. The
    authors' dashed curves reach about 0.6 after 500 updates and 0.8-0.9 by the end.

    The course's first HB4 runs (the `cpu` preset, lr 1e-4) did not get there: LEO-SDQfD-25's
    eval success never passed {max(float(recorded(CPU_LOG, f"{i}.eval_success")) for i in range(51)):.2f} in its 51 evaluations and a 100-episode evaluation of the finished run gave {recorded(DIAGNOSIS, "success_learned_abstractor")}.
    Two things were wrong. The networks could not even copy the 25 demonstrations (the imitation
    probe, `results/probe/README.md`: a larger learning rate and the goal as FiLM fixed that);
    and the abstractor, trained on expert states only, was right on just {100 * float(recorded(DIAGNOSIS, "abstractor_on_policy_accuracy", "{}")):.0f} % of the scenes that
    agent visited (`results/runs/hb4-leo-sdqfd-25-inv-s0/diagnosis/`), so base goals were
    rewarded on wrong labels (the outlier detector, `results/outliers/README.md`, flags most of
    those scenes). With both fixed, the recorded runs at these settings read, on 100 held-out episodes (seeds
    2,000,000 + i, `leo eval CHECKPOINT --episodes 100`): perfect abstract states {rate(TRUE_EVAL)} at update
    {recorded(TRUE_LOG, "20.step", "{:,}")}; the learned committee {rate(COMMITTEE_S0)} and {rate(COMMITTEE_S1)} (two seeds) at update 1,000; SDQfD-25 and
    SDQfD-100 on the same networks {rate(SDQFD_25)} and {rate(SDQFD_100)} at update 3,000, three times that budget. The
    log's `abstractor_agreement` column says how often the abstractor was right on the states the
    greedy agent visited ({agreement(COMMITTEE_S0)} / {agreement(COMMITTEE_S1)} on the 100 test episodes of the two committee agents).
    Look at the goal-success columns
    of the log (`goal_success_<g>`) too: which step of the house fails. To record
    your run next to the others for the course, copy its folder (without `checkpoints/`) into
    `results/runs/<task>-<agent>-<demos>-s<seed>/run/`; `studies/runs/launch.sh` starts such
    recorded runs in the background from a terminal.
    """),
    md(f"""
    ## The recorded agent, step by step

    The committee agent of `results/runs/hb4-leo-sdqfd-25-committee-s0-filmwide/` at update 1,000
    ({rate(COMMITTEE_S0)} on 100 held-out episodes) on test scene 2,000,000: its greedy actions one by one, with the
    abstract state s̄ the committee reads and the goal it sets. It loads and plays in about 9 s
    (one thread).
    """),
    code("""
    from leo_tutorial import pictures

    started = time.perf_counter()
    hb4_agent, hb4_config = pictures.load_repo_agent(
        "results/runs/hb4-leo-sdqfd-25-committee-s0-filmwide/run/checkpoints/step_00001000")
    hb4_strip = pictures.agent_strip(hb4_agent, "HB4", seed=2_000_000)
    print(f"loaded and played in {time.perf_counter() - started:.1f} s: "
          f"{'built' if hb4_strip.episode['result']['success_rate'] else 'not built'} "
          f"in {len(hb4_strip.episode['steps'])} actions")
    """),
    md("""
    ## Exercise · how often is the abstractor right where the agent goes?

    LEO rewards a goal when the *state abstractor* says it was reached, so an abstractor that is
    right on expert states but wrong on the states a learning agent visits rewards the wrong
    goals. Measure it: write `abstractor_agreement(predicted, true, n_classes)` that takes the
    abstractor's labels and the env's true abstract states for the same observations and returns
    `(agreement, confusion)`: the fraction of observations labelled right (a float) and the
    `(n_classes, n_classes)` integer confusion matrix, **row = true abstract state, column =
    predicted**. Raise a `ValueError` when the two label lists differ in length.
    """),
    solution("""
    def abstractor_agreement(predicted, true, n_classes):
        \"\"\"(fraction of labels equal to the true abstract state, confusion counts: row true, column predicted).\"\"\"
        ### BEGIN SOLUTION
        predicted = np.asarray(predicted, dtype=np.int64).ravel()
        true = np.asarray(true, dtype=np.int64).ravel()
        if predicted.shape != true.shape:
            raise ValueError(f"{predicted.size} predicted labels but {true.size} true ones: give one of each per state")
        confusion = np.zeros((n_classes, n_classes), dtype=np.int64)
        np.add.at(confusion, (true, predicted), 1)
        agreement = float((predicted == true).mean()) if true.size else float("nan")
        return agreement, confusion
        ### END SOLUTION
    """, grade_id="abstractor_agreement"),
    check("checks.nb09.check_abstractor_agreement(abstractor_agreement)", grade_id="check_abstractor_agreement",
          points=2),
    md("""
    Now on real labels: the course's recorded HB4 run (`results/runs/hb4-leo-sdqfd-25-inv-s0/`)
    logged, for the states its greedy agent visited, the abstractor's label beside the env's true
    abstract state (`diagnosis/diagnosis.json`); the abstractor's own training report
    (`results/abstractors/HB4_cpu_invariant.json`) has the same on held-out *expert* states.
    """),
    code("""
    from leo_tutorial import abstractor as abstractor_mod

    def labels_from_counts(counts):
        \"\"\"{true: {predicted: n}} -> (predicted, true) label arrays.\"\"\"
        pairs = [(int(p), int(t)) for t, row in counts.items() for p, n in row.items() for _ in range(int(n))]
        return np.array([p for p, _ in pairs], dtype=np.int64), np.array([t for _, t in pairs], dtype=np.int64)

    diagnosis = REPO / "results" / "runs" / "hb4-leo-sdqfd-25-inv-s0" / "diagnosis" / "diagnosis.json"
    trained = REPO / "results" / "abstractors" / "HB4_cpu_invariant.json"
    if diagnosis.exists() and trained.exists():
        visited = json.loads(diagnosis.read_text())["predicted_labels_per_true_state"]
        held_out = json.loads(trained.read_text())["held_out_confusion"]
        expert = {str(t): {str(p): n for p, n in enumerate(row) if n} for t, row in enumerate(held_out)}
        n_classes = len(held_out)
        results = {name: abstractor_agreement(*labels_from_counts(counts), n_classes)
                   for name, counts in (("expert states (held out)", expert), ("states the agent visited", visited))}
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, (name, (agreement, confusion)) in zip(axes, results.items()):
            print(f"{name}: agreement {agreement:.1%} over {confusion.sum()} states")
            abstractor_mod.plot_confusion(confusion, ax=ax, title=f"{name}: {agreement:.0%}")
        fig.tight_layout()
    else:
        print("no recorded HB4 diagnosis here (results/ is not next to the package): nothing to compare")
    """),
    md(f"""
    On expert states the abstractor is right almost always (99.8 %); on the states the agent
    visits, about a third of the time, and the misses sit in the rows of the base goals (true
    states 8 to 10), whose scenes a learning agent gets wrong in ways no expert did. The paper
    names this as LEO's limitation: the abstractor "must be sufficiently good, ideally trained
    from optimal experts", and "it cannot currently handle outliers" -- it always answers one of
    the expert's abstract states, even for a scene that is none of them. An abstractor that
    recognised outliers could say "none of these" instead of a wrong goal, and, as the paper
    suggests, signal a reset when the agent is in a bad or unrecoverable state.

    A learning agent is an optimiser, and it also finds the scenes an abstractor misreads: one
    recorded HB4 run learned to stack a cube on a brick lying on the ground, a scene that the
    abstractor trained with near misses reads as "two cubes side by side", and was paid for it
    (`results/hb4/README.md`). `COMMITTEE = "expert-only"` (the default here) answers that with
    three abstractors that must agree, else the scene counts as "nothing built" and LEO resets:
    the paper's recipe, a second seed of it, and one also trained on *wrong stacks*: from an
    expert's first scene (nothing built), an object placed on another in a relation the expert
    never builds, such as a cube on a brick lying on the ground. Such a scene is "nothing built"
    by construction, so no task check labels it: the committee learns from expert observations
    only, the paper's setting. The paper's abstractor reads {recorded(SOURCES, "sources.argmax.per_set.wrong stacks held out.false_progress", "{:.0%}")} of those scenes as progress;
    the wrong-stack one reads {recorded(SOURCES, "sources.argmax (invariant_wrongstacks).per_set.wrong stacks held out.agreement", "{:.1%}")} of held-out ones as "nothing built". Both recorded runs with
    it (`results/runs/hb4-leo-sdqfd-25-expertonly-s{{0,1}}-filmwide/`, 3,000 updates, a snapshot
    chosen on 50 validation episodes with `leo select`) succeed on **{rate(EXPERT_S0)} and {rate(EXPERT_S1)}** of 100
    held-out episodes. `COMMITTEE = "simulator-labelled"` is the earlier committee (plus near
    misses, plus near misses and random picks and places, labelled by the simulator's task
    checks, which a real robot does not have): {rate(COMMITTEE_S0)} and {rate(COMMITTEE_S1)} at update 1,000. Both are course
    extensions, not the paper's method; `results/hb4/README.md` compares them, and the paper's
    recipe, on the same states.

    Where is the abstractor still wrong? On the states the two committee agents visit (100
    episodes each, goals from the on-policy abstractor named below) it is right on {recorded(AMBIGUOUS, "0.agreement_in_successful_episodes")} / {recorded(AMBIGUOUS, "1.agreement_in_successful_episodes")} (seed 0 / seed 1) of the
    states of episodes that end built, and on {recorded(AMBIGUOUS, "0.agreement_in_failed_episodes")} / {recorded(AMBIGUOUS, "1.agreement_in_failed_episodes")} of those of episodes that fail (`studies/hb4/ambiguous_pairs.py`): a failing episode repeats its mistake until the
    20-step limit, so agreement is mostly a measure of how often the agent fails. Part of it is
    the task itself: a reset spaces cubes at least 0.072 m apart, and the task counts two bare
    cubes as a base pair up to 0.070 m, so many scenes start with a pair half a pixel to a pixel
    past the tolerance (a pixel is 4.7 mm at 64 px). On them the abstractor sometimes reads "base
    built", and the agent builds the house on that pair. As in BulletArm's own labels, the task
    counts a pair that carries the brick at any distance, and bounds only the bare pair. With that rule and an abstractor also
    trained on states that trained agents visited (two rounds, a course extension:
    `HB4_cpu_invariant_onpolicy2.pt`), the two recorded committee agents score {rate(ONPOLICY2_S0)} / {rate(ONPOLICY2_S1)} on 100
    held-out episodes, with agreement {agreement(ONPOLICY2_S0, "{:.3f}")} / {agreement(ONPOLICY2_S1, "{:.3f}")} at update 1,000 (a third round of labels did
    worse: {rate(ONPOLICY3_S0)} / {rate(ONPOLICY3_S1)} success, agreement {agreement(ONPOLICY3_S0, "{:.3f}")} / {agreement(ONPOLICY3_S1, "{:.3f}")}). Seed 1's remaining errors were not at the pair boundary: they were its
    failing episodes, a wrong object in hand read as the brick, a brick not resting on both cubes
    read as placed. Trained on to update 2,000 and chosen on validation episodes (update {recorded(SELECT_S1, "selected.step", "{:,}")}),
    seed 1 scores {recorded(SELECT_S1, "selected.success_rate")} with agreement {recorded(SELECT_S1, "selected.abstractor_agreement", "{:.3f}")} on the same 100 episodes. A better agent makes fewer
    of the scenes the abstractor misreads.

    The other answer is `OUTLIER_DETECTOR = True` above: a Mahalanobis distance on the abstractor's
    last hidden layer, calibrated to flag 1 % of held-out expert states, flags 31 % of perturbed
    HB4 scenes and cuts the labels that claim progress that was not made from 15 % to 3 % of them
    (`results/outliers/README.md`); a flagged scene counts as no progress, so LEO resets there.
    """),
    md("""
    ## Questions

    1. Agreement on the visited states is 0.99 in the episodes that end built and about 0.6 in
       those that fail. Why does one failing episode weigh so much in a per-state agreement, and
       what would you report instead to compare two abstractors fairly?
    2. The committee answers "nothing built" where its members disagree, and LEO resets there.
       What does that cost when the disagreement was on a good scene, and what does it save when
       the scene was one the agent had learned to exploit? (`results/hb4/README.md` has both.)
    3. The task counts two bare cubes 0.036-0.070 m apart as a base, and a reset puts cubes at
       least 0.072 m apart. Would you change the tolerance, the reset spacing or the heightmap's
       resolution? What would each do to the abstractor's training data and to the paper's
       comparison?
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/09_full_hb4_training.ipynb")
