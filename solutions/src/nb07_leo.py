"""Source of solutions/07_leo.ipynb (run: python solutions/src/nb07_leo.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, recorded, solution, write_notebook

LEO_DQN = "results/sweeps/course_recorded/HB1_leo-dqn-0-invariant_s0_a06ac3/log.jsonl"
DQN = "results/sweeps/course_recorded/HB1_dqn-0_s0_3879ff/log.jsonl"
SHIPPED = "results/checkpoints/HB1_leo-sdqfd-5_cpu-film_step500/record.json"
HB1_LEO = "results/runs/hb1-leo-sdqfd-5-inv-s0/run/log.jsonl"
CNN = "results/sweeps/course_recorded_noninv/HB1_leo-sdqfd-5-cnn_s0_db5ad3/log.jsonl"
FILM_S0 = "results/runs/hb1-leo-sdqfd-5-inv-s0-film/run/log.jsonl"
FILM_S1 = "results/runs/hb1-leo-sdqfd-5-inv-s1-film/run/log.jsonl"
CNN_ABS, INV_ABS = "results/abstractors/HB1_cpu_cnn.json", "results/abstractors/HB1_cpu_invariant.json"
HB1_SDQFD = "results/runs/hb1-sdqfd-5-s0/run/log.jsonl"


def curve(log, rows):
    """A log's eval success at the given rows, as the prose quotes it: '0.00 / 0.10 / 0.55'."""
    return " / ".join(recorded(log, f"{row}.eval_success") for row in rows)

cells = [
    md("""
    # 07 · LEO: learning from expert observations

    SDQfD (notebook 06) needs expert **actions**: the margin loss pushes Q(s, a_E) above the
    other actions. LEO also uses the expert's **observations**. Each state of an expert episode
    has a label s̄, the number of optimal steps still needed (notebook 02), and a state
    abstractor C(s) predicts that label for any state (notebook 04). LEO turns these labels
    into a sequence of small goals: from a state with s̄ = 6, reach a state with s̄ = 5, then
    4, and so on down to 0, the finished structure.

    **You will learn** the goal-conditioned MDP LEO builds from the expert's observations, its
    goal reward R_g, when LEO resets, and what goes into the replay buffer; **you write the LEO
    step**, the rule applied after every env step, and then train LEO-SDQfD on HB1 **with your
    step** beside SDQfD on the same budget. The recorded longer runs follow, and a trained
    LEO agent shipped with the course closes the notebook: its greedy episode step by step and
    its Q-maps at a real HB1 state (`QMapViewer`).

    **Time:** about 45 minutes of reading and writing, plus the short training run. On the
    quiet course machine `leo demo`, a LEO-SDQfD-5 run of 300 updates on HB1 at `cpu-film`
    (2 torch threads, 20 evaluation episodes every 100 updates), took 107 s after set-up
    (README, `results/demo/`); the training cell below runs it with one thread, then SDQfD-5 on
    the same budget, and prints each run's wall time. On a machine busy with other runs, 4.4 s per
    update were measured with the preset's 2 threads: oversubscribed
    threads crawl, hence `threads=1` here. Measured on the course's 2-core machine with one
    torch thread, another user's CPU-bound job on the other core: in full mode the training cell
    took 258 s for LEO-SDQfD-5 and 335 s for SDQfD-5, and the whole notebook 613 s, top to
    bottom in a fresh kernel (432 s in another run: the range in notebook 00's table); in quick mode (`LEO_QUICK=1`) the whole notebook took 23-30 s.
    The trained agent's two cells at the end take about 3-6 s and 1 s (loading the shipped
    checkpoint, one greedy episode, one Q-map), the same in both modes.
    """),
    code("""
    import glob
    import pathlib
    import tempfile
    import time
    import numpy as np
    import matplotlib.pyplot as plt
    import torch
    import leo_tutorial
    from leo_tutorial import checks, planner, plots, quick
    from leo_tutorial.agent import make_agent
    from leo_tutorial.diagram import system_diagram
    from leo_tutorial.env import make_env
    from leo_tutorial.train import TrainConfig, curves_of, load_config, read_log, train

    notebook_started = time.perf_counter()
    torch.set_num_threads(1)   # one torch thread per process: the times quoted here were measured so
    """),
    md("""
    The whole system in one picture. This notebook is about the top row's last box, the goal,
    and about what happens after the action: the abstractor reads the next state, and the LEO
    step decides the reward, the reset and what the replay buffer keeps.
    """),
    code("""
    fig = system_diagram()
    """),
    md("""
    ## The goal-conditioned MDP

    For a structure of N blocks, LEO keeps the states S, actions A and transitions T of the
    task. It adds abstract goals and a new reward:

    $$\\bar{\\mathcal G} = \\{0, 1, \\dots, 2N - 2\\}, \\qquad
    R_g(s, a, s', \\bar g) = \\begin{cases} r & \\text{if } \\bar s' = \\bar g \\text{ (goal achieved)} \\\\
    r - 1 & \\text{otherwise,} \\end{cases}$$

    where r is the environment reward (1 when the structure is finished, else 0) and
    s̄' = C(s') is the abstract state after the action. The top level is **fixed**: there is
    nothing to learn there.

    * **goal**: ḡ = max(s̄ − 1, 0), one step closer to done (HB1: 6 → goal 5, ..., 1 → goal 0,
      and 0 → goal 0);
    * **goal 0** is achieved when the structure is finished, that is when the env reward r > 0
      (the label alone is not trusted for the last step);
    * **goal ḡ > 0** is achieved when s̄' = ḡ;
    * **achieved** → reward r (0, or 1 on the final step) and LEO moves on to the next goal;
      **missed** → reward r − 1 (usually −1) and LEO **resets** the environment;
    * a goal reached **on the last step the episode allows** (the step that truncates it) counts
      as **missed**, unless that step finished the structure. There is no next step in which to
      pursue the next goal.

    Either way the transition is **terminal for its goal** (done = 1): the value of a goal is
    not bootstrapped past it. Q(s, a, ḡ) therefore learns to answer one question, "will this
    action reach ḡ in one step?". Its values stay in [−1, 1], and the TD target is simple.
    The networks receive the goal as [one-hot s̄, one-hot ḡ] (notebook 05).

    The authors' code does one thing differently, and the training loop does it too by default
    (`TrainConfig(leo_miss="bootstrap")`): a **missed** goal's transition is stored with done = 0
    and the observation *after the reset* as its next state, so its target is
    −1 + γ max Q(s_reset, ḡ'): a miss costs −1 plus the value of starting over.
    `leo_miss="terminal"` stores every transition exactly as the step below returns it.
    """),
    md("""
    ## How expert transitions are labelled

    `Agent.expert_transitions` turns expert episodes into replay transitions. Each expert
    state keeps its label s̄ and its goal is s̄ − 1, so every expert step *reaches* its goal
    (reward 0, done 1), and the last one finishes the structure (reward 1). A flat agent
    (SDQfD) stores the same steps with the env reward and done only at the end.
    """),
    code("""
    (episode,) = planner.generate("HB1", 1, seed=0, progress=False, heightmap_size=32, in_hand_size=8)
    for name in ("leo-sdqfd", "sdqfd"):
        t = make_agent(name, "HB1", "cpu", demos=1).expert_transitions([episode])
        print(f"{name:9s}  s̄ {t['abstract_state'].tolist()}  s̄' {t['next_abstract_state'].tolist()}  "
              f"goal {t['goal'].tolist()}  reward {t['reward'].tolist()}  done {t['done'].tolist()}")
    """),
    md("""
    ## Exercise · the LEO step

    After every env step the training loop (`leo_tutorial.train`) asks one question per
    environment: *what did that step mean for LEO?* Write the answer,
    `leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated)`:

    * `abstract_state`, `next_abstract_state`: ints, s̄ = C(s) before the action and
      s̄' = C(s') after it; `env_reward`: the env's 0.0 / 1.0; `terminated`, `truncated`: the
      env's flags for this step (truncated: this was the last step the episode allows).
    * Return a dict with seven keys:
      - `"goal"`: the goal the action was taken for, ḡ = max(s̄ − 1, 0) (an int);
      - `"achieved"` (a bool): goal 0 is achieved exactly when env_reward > 0, whatever the
        label says; a goal ḡ > 0 when s̄' == ḡ and the step did not truncate the episode;
      - `"reward"` (a float): R_g, env_reward if achieved, env_reward − 1 if not;
      - `"done"` (a float): 1.0, for reached and missed goals alike (terminal for its goal);
      - `"reset"` (a bool): reset this env before its next step: after a missed goal (LEO's
        rule), and whenever the episode is over (terminated or truncated);
      - `"abstract_state"`, `"next_abstract_state"`: s̄ and s̄' as given (ints). With `"goal"`,
        `"reward"` and `"done"` they are what the replay buffer stores beside (s, a, s'): the
        online values use the goal vector [s̄, ḡ], the TD target [s̄', ḡ].
    """),
    solution("""
    def leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated):
        \"\"\"LEO's rules for one env step: goal, goal reward, done, reset and the labels the buffer stores.\"\"\"
        ### BEGIN SOLUTION
        goal = max(int(abstract_state) - 1, 0)
        if goal == 0:
            achieved = float(env_reward) > 0
        else:
            achieved = int(next_abstract_state) == goal and not truncated
        reward = float(env_reward) if achieved else float(env_reward) - 1.0
        return {"abstract_state": int(abstract_state), "goal": goal, "next_abstract_state": int(next_abstract_state),
                "reward": reward, "done": 1.0, "achieved": bool(achieved),
                "reset": bool(not achieved or terminated or truncated)}
        ### END SOLUTION
    """, grade_id="leo_step"),
    check("checks.nb07.check_leo_step(leo_step)", grade_id="check_leo_step", points=4, hidden="""
          for _args, _key, _want in [((6, 5, 0.0, False, False), "goal", 5), ((0, 0, 0.0, False, False), "goal", 0),
                                     ((3, 2, 0.0, False, False), "reward", 0.0), ((3, 2, 0.0, False, False), "reset", False),
                                     ((3, 3, 0.0, False, False), "reward", -1.0), ((3, 3, 0.0, False, False), "reset", True),
                                     ((3, 2, 0.0, False, True), "achieved", False), ((1, 0, 1.0, True, True), "achieved", True),
                                     ((1, 0, 1.0, True, True), "reward", 1.0), ((4, 3, 0.0, False, False), "done", 1.0),
                                     ((4, 4, 0.0, False, False), "done", 1.0), ((0, 0, 0.0, False, False), "done", 1.0)]:
              _got = leo_step(*_args)[_key]
              assert (_got is _want) if isinstance(_want, bool) else (_got == _want), \\
                  f"leo_step{_args}[{_key!r}] should be {_want!r}, got {_got!r}"
          """),
    md("""
    ## Your step on one episode

    Here your rules are applied to a short rollout of random actions in HB1, the way an untrained
    agent starts (with the true labels as C(s)). A random pick almost always misses its goal:
    reward −1 and a reset. This is how LEO stops wasting steps in hopeless states. Then the
    expert's episode, labelled the way the replay buffer stores it (`expert_transitions` with
    your step): every goal is reached, one after the other, and the last step earns the
    structure's reward.
    """),
    code("""
    env = make_env("HB1", heightmap_size=32, in_hand_size=8)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    for step in range(4):
        s = info["abstract_state"]
        action = (int(rng.integers(32)), int(rng.integers(32)), int(rng.integers(16)))
        obs, r, terminated, truncated, info = env.step(action)
        out = leo_step(s, info["abstract_state"], r, terminated, truncated)
        print(f"random step {step}: s̄ {s} -> goal {out['goal']}, s̄' {out['next_abstract_state']}: "
              f"reward {out['reward']:+.0f}, done {out['done']:.0f}, "
              f"{'achieved' if out['achieved'] else 'missed'}{' -> reset' if out['reset'] else ''}")
        if out["reset"]:
            obs, info = env.reset(seed=step + 1)
    env.close()

    agent = make_agent("leo-sdqfd", "HB1", "cpu", demos=1)
    yours = agent.expert_transitions([episode], leo_step_fn=leo_step)
    library = agent.expert_transitions([episode])
    print("expert goals  ", yours["goal"].tolist(), " rewards", yours["reward"].tolist(), " done", yours["done"].tolist())
    print("the same as the library's step:", all(np.array_equal(yours[k], library[k]) for k in library))
    """),
    md("""
    ## A short HB1 run: LEO-SDQfD with your step vs SDQfD on the same budget

    `train(TrainConfig(...), leo_step_fn=leo_step)` runs the whole loop of `leo_tutorial.train`
    with **your** `leo_step` deciding every LEO transition (the expert's and the agent's own):
    5 environments in lockstep, epsilon-greedy actions, one update per vector step on a
    half-expert batch, hard target updates every 100 updates, greedy evaluation every
    `eval_every` updates. Both agents get **5 demonstrations**, the same number of updates and
    `TrainConfig`'s defaults, the authors' training protocol: Adam with weight decay 1e-5 and
    every gradient element clamped to ±1, the margin averaged over the whole batch, and each
    agent's own exploration (ε = 0 for LEO-SDQfD, 0.01 for SDQfD with LEO's few
    demonstrations). Beyond that, the difference is LEO's goals (goal-conditioned networks,
    goal reward, reset on a miss).

    By default (a student's run) each agent trains for 300 updates at the course's default
    preset (`cpu-film`: the goal as FiLM on every regular field, Adam lr 1e-3; notebook 05) with
    one torch thread (`threads=1`); the cell prints each run's wall time (the measured figures
    are at the top of this notebook). In quick mode (`LEO_QUICK=1`, CI) the run is
    cut to 3 updates on 32 × 32 heightmaps with 4-step episodes, so it only checks that the
    code runs; its curves are flat at 0. These short runs use the true labels as the abstractor
    (`abstractor="true"`, the perfect classifier). The recorded runs below use the trained
    invariant abstractor of notebook 04.
    """),
    code("""
    budget = quick.pick(
        full=dict(updates=300, eval_every=100, eval_episodes=10),
        quick=dict(updates=3, eval_every=3, eval_episodes=1, heightmap_size=32, patch_size=8, in_hand_size=8,
                   n_envs=2, max_steps=4))
    workdir = pathlib.Path(tempfile.mkdtemp(prefix="leo07_"))
    short_runs = []
    for agent in ("leo-sdqfd", "sdqfd"):
        config = TrainConfig(task="HB1", agent=agent, demos=5, abstractor="true", seed=0, threads=1,
                             out=str(workdir / agent), progress=False, **budget)
        run_dir = train(config, leo_step_fn=leo_step if agent.startswith("leo") else None)
        short_runs.append(run_dir)
        last = read_log(run_dir)[-1]
        print(f"{agent:9s}: {last['step']} updates, eval success {last['eval_success']:.2f}, "
              f"{last['wall_time']:.1f} s")
    fig = plots.learning_curves(curves_of(short_runs), title=f"HB1, {budget['updates']} updates (this run)")
    """),
    md("""
    ## The recorded runs

    Longer runs of both agents on HB1 (5 demonstrations each; LEO with the invariant abstractor
    of notebook 04; 50 evaluation episodes every 250 updates; one thread per run on this
    course's 2-core CPU machine) are logged under `results/runs/`. They were trained with
    another protocol than `TrainConfig`'s defaults, the one each folder's `config.json` holds:
    ε 0.5 → 0 over half the run for both agents, Adam without weight decay or clamp, the margin
    averaged over the expert rows, and every LEO transition terminal. Some of them may still be
    running while you read this. The cell reads whatever log rows exist, skips a folder
    without a log, and draws one line per seed.
    """),
    code("""
    runs_root = pathlib.Path(leo_tutorial.__file__).resolve().parents[1] / "results" / "runs"
    recorded = {}
    for pattern in ("hb1-leo-sdqfd-5-inv-s*", "hb1-sdqfd-5-s*"):
        for folder in sorted(glob.glob(str(runs_root / pattern / "run"))):
            try:
                rows = read_log(folder)
                config = load_config(folder)
            except (OSError, ValueError, TypeError):
                continue                           # missing or half-written: skip it
            if len(rows) >= 2:
                recorded[folder] = (config, rows)
    if not recorded:
        print("no recorded HB1 logs under", runs_root)
    for folder, (config, rows) in recorded.items():
        name = pathlib.Path(folder).parent.name
        print(f"{name}:")
        print("   update " + " ".join(f"{r['step']:6d}" for r in rows))
        print("  success " + " ".join(f"{r['eval_success']:6.2f}" for r in rows))
        print("  wall  s " + " ".join(f"{r['wall_time']:6.0f}" for r in rows))
    if recorded:
        curves = {}
        for folder, (config, rows) in recorded.items():
            for label, runs in curves_of([folder]).items():
                curves[f"{label} seed {config.seed}"] = runs
        fig = plots.learning_curves(curves, title="HB1, recorded runs (one line per seed)")
    """),
    md(f"""
    **What the logs show** (seed 0 of each agent; the table above prints every row):

    * **LEO-SDQfD-5** climbs steadily, {" → ".join(recorded(HB1_LEO, f"{i}.eval_success") for i in range(3))} →
      **{recorded(HB1_LEO, "3.eval_success")}** eval success at updates 0 / 250 / 500 / **750**, about
      {recorded(HB1_LEO, "3.wall_time", "{:.0f}")} s of wall time on this CPU. From there it stays at
      {recorded(HB1_LEO, "-1.eval_success")} and finishes HB1 in {recorded(HB1_LEO, "-1.eval_mean_steps", "{:.0f}")} steps, the optimum.
    * **SDQfD-5** with the same 5 demonstrations and the same budget rises to **{recorded(HB1_SDQFD, "2.eval_success")}** at
      update 500, then falls back to **{recorded(HB1_SDQFD, "-1.eval_success")}** at update
      {recorded(HB1_SDQFD, "-1.step", "{:,}")}, and its episodes run to the 10-step limit again
      ({recorded(HB1_SDQFD, "-1.eval_mean_steps", "{:.1f}")} steps on average).

    One or two seeds per agent are not a statistic (the paper uses 4; the table above prints the
    second seed of each). The gap is still the paper's point. With only 5 demonstrations SDQfD has two
    signals: the sparse reward at the very end of an episode and the margin on 30 expert
    states. LEO gets a dense reward at every step (reach s̄ − 1, or −1 and a reset), so each
    sub-step of the house is learned as a one-step problem and a mistake ends the episode at
    once instead of wasting the remaining steps. The expert's 5 episodes give all 6 goals
    positive examples.

    How much of SDQfD-5's fall is its exploration: these runs explored with ε 0.5 → 0, and with
    the authors' exploration and optimiser (ε 0.01, the defaults, as in this notebook's short run)
    a BS SDQfD-5 run holds much more of its early success (`results/fidelity/README.md`, probes P7
    and P8). The course's figure is trained again under the defaults, four seeds a cell
    (`results/sweeps/paper_figure_authors.toml`); read the gap from it once its HB1 cells are in.

    """),
    md("""
    ## Without expert actions, and without invariance

    Two more of the paper's agents, recorded on HB1 with one seed each through `leo sweep`
    (`results/sweeps/course_recorded.toml` and `course_recorded_noninv.toml`; the course's 2-core
    AMD EPYC, one torch thread per run, two runs at a time):

    * **LEO-DQN-0** uses no expert *action* at all: the 5 expert episodes of the abstractor's
      data give only the goals (agent `leo-dqn`, `demos=0`, the invariant abstractor), against
      **DQN-0**, the same networks and budget with no expert data. The paper's Fig. 6: 0.93 on
      HB1 against 0.00 at 10,000 steps.
    * **LEO-SDQfD-5 with the plain-CNN abstractor** (`abstractor="cnn"`,
      `results/abstractors/HB1_cpu_cnn.pt`, held-out accuracy 0.9993 like the invariant one),
      the paper's "Non-Inv" curves, beside the invariant runs above.
    """),
    code("""
    sweeps_root = pathlib.Path(leo_tutorial.__file__).resolve().parents[1] / "results" / "sweeps"
    more = [p for pattern in ("course_recorded/HB1_leo-dqn-0-*", "course_recorded/HB1_dqn-0_*",
                              "course_recorded_noninv/HB1_leo-sdqfd-5-cnn_*")
            for p in sorted(sweeps_root.glob(pattern)) if (p / "log.csv").exists()]
    for folder in more:
        rows = read_log(folder)
        print(f"{folder.name}: " + " ".join(f"{r['step']}:{r['eval_success']:.2f}" for r in rows)
              + f"  ({rows[-1]['wall_time']:.0f} s)")
    if more:
        fig = plots.learning_curves(curves_of(more), title="HB1: no expert actions, and the plain-CNN abstractor")
    else:
        print("no recorded runs under", sweeps_root)
    """),
    md(f"""
    **What they show.** LEO-DQN-0 reads {curve(LEO_DQN, (1, 2, 3))} at updates 250 / 500 / 750 and
    **{curve(LEO_DQN, (4, 5, 6))}** at updates 1,000 / 1,250 / 1,500 ({recorded(LEO_DQN, "-1.wall_time", "{:,.0f}")} s of run time), while DQN-0
    reads {curve(DQN, range(1, 7))} at every evaluation of the same {recorded(DQN, "-1.step", "{:,}")} updates: the expert's *observations* alone, turned into
    goals, are enough to learn HB1, as the paper found. With the plain-CNN abstractor LEO-SDQfD-5
    learned as fast as with the invariant one here ({curve(CNN, (1, 2))} at updates 250 / 500, then
    {curve(CNN, (3, 4, 5, 6))}; the two invariant `cpu-film` runs {recorded(FILM_S0, "1.eval_success")} and
    {recorded(FILM_S1, "1.eval_success")} at 250, {recorded(FILM_S0, "2.eval_success")} and
    {recorded(FILM_S1, "2.eval_success")} at 500): on HB1 both abstractors are right on
    {recorded(CNN_ABS, "held_out_accuracy", "{:.2%}")} (CNN) and {recorded(INV_ABS, "held_out_accuracy", "{:.2%}")}
    (invariant) of held-out expert scenes, and the CNN's agreement on the agent's visited states
    read {" / ".join(recorded(CNN, f"{i}.abstractor_agreement") for i in range(2, 7))} from update 500 on. The paper's gain from invariance shows where the
    abstractor is the weak part, as on HB4 (notebook 09), not on a task this small. One seed
    each: an illustration, not a measurement.
    """),
    md(f"""
    ## The trained agent: what it does and what it sees

    The course ships one small trained agent, `results/checkpoints/HB1_leo-sdqfd-5_cpu-film_step500/`:
    LEO-SDQfD-5 at the default preset `cpu-film`, with the invariant abstractor of notebook 04,
    trained for 500 updates by `leo train` (the exact command is in its `README.md`). That took
    {recorded(SHIPPED, "train_wall_s", "{:.0f}")} s of wall time ({recorded(SHIPPED, "train_cpu_s", "{:.0f}")} s of CPU, one torch thread) on this course's 2-core machine while
    other jobs ran beside it. Its evaluation success was {" / ".join(recorded(SHIPPED, f"eval_during_training.success.{u}") for u in (0, 250, 500))} at updates 0 / 250 /
    500 (20 episodes each), and `leo eval` measured **{recorded(SHIPPED, "eval_50.success_rate")} on 50 held-out test scenes**, {recorded(SHIPPED, "eval_50.mean_steps", "{:.0f}")} actions
    each on average (the optimum is 6).

    `pictures.load_shipped_agent` loads it. `pictures.agent_strip` plays one greedy episode on
    test scene 2,000,000 (the first scene of `leo eval`) and draws a panel per action: the
    heightmap before the action, its pixel (red cross), pick or place, the true abstract
    state s̄ and the goal g the agent chose. This cell took 3-6 s here, one torch thread: most of
    it builds the networks and the abstractor and loads the weights, the episode takes 0.5 s.
    """),
    code("""
    from leo_tutorial import pictures

    started = time.perf_counter()
    trained, trained_config = pictures.load_shipped_agent("HB1_leo-sdqfd-5_cpu-film_step500")
    strip = pictures.agent_strip(trained, "HB1", seed=2_000_000)
    print(f"loaded and played in {time.perf_counter() - started:.1f} s: "
          f"{'built' if strip.episode['result']['success_rate'] else 'not built'} in {len(strip.episode['steps'])} actions")
    """),
    md("""
    Six actions, one goal each: s̄ falls 6 → 5 → ... → 0 and every goal g = s̄ − 1 is reached
    on the first try. The agent stacks the three cubes (pick, place, pick, place), then picks the
    triangle and puts the roof on.

    Now look inside the networks at step t = 1 of that episode: the gripper holds the first cube
    (s̄ = 5, goal 4). `pictures.q_map_viewer` opens a `QMapViewer` (notebook 05's Q_xy and
    Q_theta, here trained) at that state, with the agent's own [s̄, g] goal input. The place map
    of Q_xy is drawn over the heightmap. **What you should see:** the map is dark (close to −1,
    "the goal will be missed") over the empty floor, and bright (close to 0, "this reaches the
    goal") on top of the two cubes still on the table, dimmer on the triangle. The white circle,
    the map's argmax, is the cube the agent builds on, the red cross of panel t = 1 above. On
    the right, Q_theta at that pixel has two nearly equal peaks 90° apart: a cube looks almost the
    same after a quarter turn, and the rotation-equivariant Q_theta gives both angles almost the
    same value. Move
    the sliders onto the floor and Q_xy drops to about −1. The static copy below the widget is
    the same picture, for the book and headless runs. This cell takes about 1 s.
    """),
    code("""
    from IPython.display import display

    step = strip.episode["steps"][1]
    viewer = pictures.q_map_viewer(trained, step["obs"], step["abstract_state"], step["goal"])
    display(viewer)
    r, c = viewer.best_pixel()
    print(f"t = 1, s̄ = {step['abstract_state']}, goal {step['goal']}: the place map's best pixel ({r}, {c}), "
          f"Q_xy = {viewer.q_map[r, c]:.2f}, the floor's median {np.median(viewer.q_map):.2f}; "
          f"the agent's action {step['action']}")
    fig = viewer.figure()
    """),
    code("""
    print(f"this notebook ran in {time.perf_counter() - notebook_started:.0f} s")
    """),
    md("""
    ## Paper vs this course

    | | the paper | this course | why |
    |---|---|---|---|
    | goal | ḡ = the next expert observation's index, s̄ − 1 | the same, ḡ = max(s̄ − 1, 0) | the `max(·, 0)` (goal 0 at the finished structure) is ours: the paper does not say what the goal of a finished state is |
    | goal 0 | reached when C(s') = 0 | reached exactly when the env pays its reward (r > 0) | ours: the label of the last step is not trusted, the env's success check is |
    | truncation | not discussed | a goal reached on the truncating step counts as missed, unless the structure is finished | ours: no next step is left in which to pursue the next goal |
    | done | not stated; the authors' code: done = 1 on a reached goal, 0 on a miss, which bootstraps from the reset observation | `leo_step` returns done = 1 on every transition; the training loop's default (`leo_miss="bootstrap"`) then stores a miss as the authors do | with `leo_miss="terminal"`, Q(s, a, ḡ) answers "does this action reach ḡ now?", values in [−1, 1] |
    | reset | LEO resets the environment when a goal is missed | the same | |
    | R_g | r if achieved, r − 1 otherwise | the same | |
    | expert transitions | expert observations label the goals; SDQfD's margin needs the expert's actions too | every expert step stored with ḡ = s̄ − 1, reward 0 (1 on the last), done 1 | LEO-DQN-0 (no expert actions at all) is the agent `leo-dqn` with `demos=0`; recorded above on HB1 |
    | networks, budget | 128 px, 24 px patch, lr 1e-4, batch 32, 4 seeds | `cpu-film`: 64 px, 12 px patch, lr 1e-3, batch 16; 300 updates here, 1 or 2 seeds recorded | a 2-core CPU (notebook 05) |
    """),
    md("""
    ## Questions

    1. Why must a goal reached on the truncating step count as missed? What would Q(s, a, ḡ)
       learn for the last allowed step if it counted as reached, and why does finishing the
       structure on that step still count?
    2. LEO stores done = 1 for every transition. What would change in the TD target
       (notebook 06) and in the range of the Q-values if a reached goal bootstrapped into the
       next goal instead?
    3. Resetting after a miss throws away the rest of the episode. When could that hurt, for
       example with an abstractor that mislabels some states the agent visits (notebook 09)?

    Next: **08**, the hierarchical baselines h-DQN / h-SDQfD, whose top level has to *learn*
    the goals that LEO reads from the expert.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/07_leo.ipynb")
