"""Source of solutions/08_hierarchical_baseline.ipynb (run: python solutions/src/nb08_hdqn.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, recorded, solution, write_notebook

ORIGINAL = "results/sweeps/course_recorded/HB1_hsdqfd-20-invariant-original_s0_9a00da/log.jsonl"
MODIFIED = "results/sweeps/course_recorded/HB1_hsdqfd-20-invariant-modified_s0_e9ef8a/log.jsonl"

cells = [
    md(f"""
    # 08 · The hierarchical baseline: h-DQN and h-SDQfD

    LEO has two levels, but only one of them learns: the **top** level is fixed — the goal is
    always the next expert abstract state, ḡ = max(s̄ − 1, 0) — and only the goal-conditioned
    **bottom** level (the ASR Q-networks of notebooks 05–06) is trained. The paper's
    hierarchical baselines, **h-DQN-100** and **h-SDQfD-100**, learn **both** levels at once, as
    h-DQN does:

    * the **top** level looks at the abstract state s̄ and chooses an abstract goal ḡ from all
      n abstract states (HB1: n = 7, so 7 possible goals);
    * the **bottom** level (the same equivariant ASR learner as LEO's, with 100 demonstration
      episodes; h-SDQfD adds SDQfD's margin loss) acts to reach ḡ and is rewarded 0 / −1 when it
      reaches / misses it, exactly like LEO's;
    * to keep the two levels from chasing each other, the bottom is first **pre-trained on
      uniformly random goals** (`pretrain_updates`), then both learn together.

    The paper compares two rewards for the top level:

    | scheme | top-level reward for one step |
    |---|---|
    | **Original** | the environment reward r ∈ {{0, 1}} only (1 when the structure is finished) |
    | **Modified** | r + 0 when the bottom reached ḡ, r − 1 when it missed |

    In the paper (Fig. 6) the Original fails in every task and the Modified learns. This
    notebook shows why, with numbers, and you write the two pieces of the top level: its reward
    and its Q-learning step.

    **Learning goals.** After this notebook you can say what h-DQN's top level learns and from
    which reward; why an environment reward that arrives only at the end of a chain of goals
    starves the top level (the Original), and how a reward on every goal fixes it (the
    Modified); write a tabular Q-learning step; and read a hierarchical agent's training log.

    **Time:** about 45 minutes of reading and the two exercises. Running every cell in quick
    mode (`LEO_QUICK=1`) took 43–60 s on a 2-core Intel Xeon at 2.0 GHz, no bf16, one torch thread,
    with a second job on the other core (three runs: `bash scripts/execute_solutions.sh
    solutions/08_hierarchical_baseline.ipynb`, `python benchmarks/course_quick.py`); at a load of
    about 12 the same took 406 s and 656 s, so a crowded machine costs far more than the notebook.
    In full mode the training cell alone runs two 600-update HB1 trainings (plus an evaluation of
    20 episodes every 100 updates): {recorded(ORIGINAL, "-1.wall_time", "{:.0f}")} s and
    {recorded(MODIFIED, "-1.wall_time", "{:.0f}")} s of run time (the logs' `wall_time`; setup
    comes on top), recorded on the same machine with one torch thread while another training run
    used the other core (`results/sweeps/course_recorded/`, see *A real h-SDQfD run*).
    """),
    code("""
    import tempfile
    import time
    import numpy as np
    import matplotlib.pyplot as plt
    from leo_tutorial import checks, quick
    from leo_tutorial.agent import TabularTopLevel, make_agent, top_reward
    from leo_tutorial.train import TrainConfig, load_agent, read_log, train
    """),
    md("""
    ## The top level in the library

    The top level only sees s̄, and there are at most 11 abstract states (HB4), so the library
    uses a **table** `Q_top` of shape (n, n), float64: `Q_top[s̄, ḡ]` is the value of asking
    for goal ḡ in abstract state s̄ (a Q-network over one-hot(s̄) would have the same fixed
    point). One top-level step is one bottom-level step here, since each expert goal is one
    action away. The top chooses ḡ ε-greedily (`TabularTopLevel.choose`; the lowest index on
    ties) and learns by one-step Q-learning (`TabularTopLevel.learn`):

        target = R + γ · (1 − episode_over) · max_ḡ' Q_top[s̄', ḡ']
        Q_top[s̄, ḡ] ← Q_top[s̄, ḡ] + α · (target − Q_top[s̄, ḡ])

    with R the top-level reward of the scheme, α = 0.1, γ = 0.95. A missed goal does not reset
    the environment (unlike LEO): the top simply chooses again from wherever the bottom left it.
    """),
    code("""
    agent = make_agent("hsdqfd", "HB1", preset="cpu", demos=100, hdqn_reward="modified")
    print("family:", agent.family, "| demos:", agent.demos, "| top:", type(agent.top).__name__,
          "| Q_top shape:", agent.top.q.shape, "| reward scheme:", agent.top.reward_scheme)
    print("top_reward(r=0, achieved=False):", {s: top_reward(0.0, False, s) for s in ("original", "modified")})
    """),
    md("""
    ## Exercise 1 · the top level's reward

    Write `top_level_reward(env_reward, achieved, scheme)`:

    * `env_reward`: the environment reward of the step (a number, 0 or 1; return a Python
      `float`);
    * `achieved`: whether the bottom reached the goal the top asked for (a bool);
    * `scheme`: `"original"` → the environment reward only; `"modified"` → the environment
      reward plus 0 when achieved, −1 when missed. Any other scheme: raise `ValueError`.
    """),
    solution("""
    def top_level_reward(env_reward, achieved, scheme):
        \"\"\"The top level's reward for one step: r (original) or r + (0 if achieved else -1) (modified).\"\"\"
        ### BEGIN SOLUTION
        if scheme == "original":
            return float(env_reward)
        if scheme == "modified":
            return float(env_reward) + (0.0 if achieved else -1.0)
        raise ValueError(f"unknown scheme {scheme!r}: use 'original' or 'modified'")
        ### END SOLUTION
    """, grade_id="top_level_reward"),
    check("checks.nb08.check_top_level_reward(top_level_reward)", grade_id="check_top_level_reward", points=2,
          hidden="""
          for _args in [(1.0, False, "modified"), (0.0, False, "original")]:
              _got = top_level_reward(*_args)
              assert _got == 0.0, f"top_level_reward{_args} should be 0.0, got {_got!r}"
          """),
    md("""
    ## Exercise 2 · one Q-learning step of the top level

    Write `q_learning_step(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95)`:

    * `q`: the table, a NumPy array (n, n) float; `state`, `goal`, `next_state`: ints in 0..n−1;
    * `reward`: the top-level reward (what `top_level_reward` returns); `episode_over`: True when
      the episode ended with this step (then there is no bootstrap term);
    * return the **updated table** (an array (n, n)): only the entry `[state, goal]` changes,
      moved by `lr` times the TD error towards `reward + gamma * max(q[next_state])`.
    """),
    solution("""
    def q_learning_step(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
        \"\"\"Q_top after one one-step Q-learning update on (state, goal, reward, next_state).\"\"\"
        ### BEGIN SOLUTION
        q = np.array(q, dtype=np.float64)
        target = reward + (0.0 if episode_over else gamma * q[next_state].max())
        q[state, goal] += lr * (target - q[state, goal])
        return q
        ### END SOLUTION
    """, grade_id="q_learning_step"),
    check("checks.nb08.check_q_learning_step(q_learning_step)", grade_id="check_q_learning_step", points=2,
          hidden="""
          _table = q_learning_step(np.zeros((2, 2)), 0, 1, -1.0, 1, False, lr=0.5, gamma=0.9)
          assert np.allclose(_table, [[0.0, -0.5], [0.0, 0.0]]), (
              "q_learning_step(zeros (2, 2), state 0, goal 1, reward -1.0, next_state 1, episode_over False, lr 0.5, "
              f"gamma 0.9) should be [[0.0, -0.5], [0.0, 0.0]], got {np.asarray(_table).tolist()}")
          """),
    md("""
    ## Why the Original fails: a simulation

    To see the two schemes without waiting for a real run, replace the bottom level by a coin:
    in abstract state s̄ the top asks for ḡ; the only goal one action can reach is s̄ − 1, and
    the bottom reaches it with probability `p_reach` (a half-trained bottom); any other goal is
    missed and the scene stays in s̄. The episode starts in s̄ = n − 1 (HB1: 6; nothing built),
    ends with environment reward 1 on reaching s̄ = 0 (the finished structure) or after
    `max_steps` = 10 steps with reward 0. The top's ε decays from 0.5 to 0 over the first half
    of the episodes, as in training. Both schemes use the library's `TabularTopLevel`, learning
    with **your** two functions: its `reward_fn` is your `top_level_reward` and its `update_fn` your
    `q_learning_step`, so what the tables below show is what your code learned.
    """),
    code("""
    def simulate(scheme, episodes=2000, n=7, p_reach=0.6, max_steps=10, seed=0):
        \"\"\"Train a TabularTopLevel on simulated bottom outcomes; returns (top, statistics).\"\"\"
        rng = np.random.default_rng(seed)
        top = TabularTopLevel(n, scheme, reward_fn=top_level_reward, update_fn=q_learning_step)   # yours
        positive, steps, finished = 0, 0, []
        for e in range(episodes):
            epsilon = 0.5 * max(1 - e / (episodes / 2), 0.0)
            s = n - 1
            for t in range(max_steps):
                g = int(top.choose([s], epsilon, rng)[0])
                achieved = g == s - 1 and rng.random() < p_reach
                s_next = g if achieved else s
                env_reward = 1.0 if s_next == 0 else 0.0
                over = s_next == 0 or t == max_steps - 1
                top.learn(s, g, env_reward, achieved, s_next, over)
                positive += env_reward > 0
                steps += 1
                s = s_next
                if over:
                    break
            finished.append(s == 0)
        stats = {"top-level steps": steps, "steps with env reward 1": int(positive),
                 "success, last 500 episodes": float(np.mean(finished[-500:]))}
        return top, stats

    runs = {scheme: simulate(scheme, episodes=2000) for scheme in ("original", "modified")}
    for scheme, (top, stats) in runs.items():
        greedy = top.q.argmax(axis=1)
        right = int(np.sum(greedy[1:] == np.arange(6)))
        print(f"{scheme:9s}: {stats} | max |Q_top| = {np.abs(top.q).max():.3f} | "
              f"greedy goal = s̄-1 in {right} of 6 states {greedy[1:].tolist()}")
    """),
    md("""
    The Original's top level sees an environment reward of 1 only when a whole chain of six
    right goals has been reached in ten steps — while it still chooses among 7 goals at random,
    that almost never happens, so the table is (almost) all zeros. With all values equal, the
    greedy choice is goal 0 everywhere (the lowest index), a goal the bottom can reach only from
    s̄ = 1: the top keeps asking for the impossible and never sees a reward to correct it.

    The Modified's −1 arrives on **every** missed goal, from the first step: wrong goals quickly
    look worse than the right one, and the greedy goal becomes s̄ − 1 in every state — LEO's
    fixed rule, learned. The tables (rows s̄, columns ḡ; the dots mark ḡ = s̄ − 1):
    """),
    code("""
    if "runs" not in globals():  # the simulation above runs your two functions: finish them first
        raise NotImplementedError("the tables come from the simulation cell above; it needs top_level_reward "
                                  "and q_learning_step")
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    scale = max(1.0, max(np.abs(top.q).max() for top, _ in runs.values()))
    for ax, (scheme, (top, stats)) in zip(axes, runs.items()):
        im = ax.imshow(top.q, cmap="coolwarm", vmin=-scale, vmax=scale)
        ax.scatter(np.arange(6), np.arange(1, 7), s=12, c="k")
        ax.set_xlabel("goal ḡ"); ax.set_ylabel("abstract state s̄")
        ax.set_title(f"{scheme}: Q_top after 2000 episodes", fontsize=9)
    fig.colorbar(im, ax=axes, fraction=0.03)
    plt.show()
    """),
    md("""
    The same holds whatever the bottom's reliability: the Original improves only when a
    finished structure happens by luck, which gets rarer quickly as the chain grows (HB4: 10
    goals in a row from 11 choices each).
    """),
    code("""
    for p in (0.4, 0.7, 1.0):
        line = []
        for scheme in ("original", "modified"):
            top, stats = simulate(scheme, episodes=1000, p_reach=p)
            right = int(np.sum(top.q.argmax(axis=1)[1:] == np.arange(6)))
            line.append(f"{scheme}: greedy ḡ = s̄-1 in {right}/6 states, "
                        f"{stats['steps with env reward 1']:4d} steps with r = 1")
        print(f"p_reach={p:.1f}: " + " | ".join(line))
    """),
    md("""
    Your two functions are the library's top level: run on the same transitions, they give the
    same table as `TabularTopLevel.learn`.
    """),
    code("""
    rng = np.random.default_rng(1)
    for scheme in ("original", "modified"):
        top, mine = TabularTopLevel(7, scheme), np.zeros((7, 7))
        for _ in range(500):
            s, g, s_next = (int(v) for v in rng.integers(0, 7, 3))
            r, achieved, over = float(s_next == 0), bool(rng.random() < 0.5), bool(rng.random() < 0.1)
            top.learn(s, g, r, achieved, s_next, over)
            mine = q_learning_step(mine, s, g, top_level_reward(r, achieved, scheme), s_next, over)
        print(f"{scheme}: same table as TabularTopLevel after 500 steps: {np.allclose(mine, top.q)}")
    """),
    md(f"""
    ## A real h-SDQfD run

    `train` runs the whole hierarchy: the first `pretrain_updates` updates pick goals uniformly
    at random (the top does not learn yet), then the top's ε decays from 0.5 and both levels
    learn, the top level with your `top_level_reward` and `q_learning_step`
    (`train(config, top_reward_fn=..., top_update_fn=...)`). The log has one row per evaluation (greedy top and bottom, separate seeds):
    `eval_success`, the per-goal success `goal_success_<g>` of the bottom, the loss.

    In quick mode (CI) this is a toy — 32 × 32 heightmaps, 4-step episodes, 4 updates — just
    to show the machinery and the log; its numbers say nothing about the two schemes. In full
    mode it trains HB1 at the `cpu` preset for 600 updates (200 pre-training) with 20 expert
    episodes instead of the paper's 100. Its two runs are recorded, with exactly these settings
    and seed 0 (`results/sweeps/course_recorded.toml`, run with `leo sweep`; the curves are
    drawn after the next cells): **Original {recorded(ORIGINAL, "-1.eval_success")}, Modified {recorded(MODIFIED, "-1.eval_success")}** at update 600 (20 greedy
    episodes). Both stay at 0.00 through update 400. The Modified run jumps to {recorded(MODIFIED, "5.eval_success")} at update {recorded(MODIFIED, "5.step", "{:,}")},
    once its top level, rewarded for goals the bottom reaches, has learned to ask for the next
    expert goal. The Original top level sees a reward only when the whole structure stands, and
    by update 600 it still has not learned to ask for the right goals. One seed and 600 updates
    against the paper's 4 seeds and 10,000 steps (its Fig. 6), so this is an illustration of the
    paper's finding, not a measurement of it. The cell prints its own wall time; notebook 09 shows
    how to measure the cost of an update before a long run.
    """),
    code("""
    tiny = dict(heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4, demos=1, updates=4,
                pretrain_updates=2, eval_every=2, eval_episodes=1, checkpoint_every=4, target_update=2, threads=1)
    full = dict(demos=20, updates=600, pretrain_updates=200, eval_every=100, eval_episodes=20, checkpoint_every=100)
    settings = quick.pick(full=full, quick=tiny)
    # the protocol of the recorded runs quoted above, not TrainConfig's defaults (the authors' protocol for
    # LEO and the flat agents): exploration 0.5 -> 0 over half the run, which the top level's goal choice
    # uses too, and Adam without weight decay or clamp
    settings.update(epsilon_start=0.5, epsilon_end=0.0, weight_decay=None, grad_clamp=None, margin_average=None)
    started = time.perf_counter()
    out = tempfile.mkdtemp(prefix="hsdqfd_")
    run_dirs = {}
    for scheme in ("original", "modified"):
        config = TrainConfig(task="HB1", agent="hsdqfd", hdqn_reward=scheme, preset="cpu", seed=0,
                             progress=not quick.is_quick(), out=f"{out}/{scheme}", **settings)
        # the top level of both runs learns with your functions (not saved: a resumed run uses the library's)
        run_dirs[scheme] = train(config, top_reward_fn=top_level_reward, top_update_fn=q_learning_step)
    for scheme, run_dir in run_dirs.items():
        print(f"--- {scheme}: {run_dir}")
        for row in read_log(run_dir):
            goals = {k[len('goal_success_'):]: (None if v is None else round(v, 2))
                     for k, v in row.items() if k.startswith("goal_success_")}
            print(f"step {row['step']:4d}  eval_success {row['eval_success']:.2f}  loss {row['loss']}  "
                  f"per-goal success {goals}  wall {row['wall_time']} s")
    print(f"both trainings: {time.perf_counter() - started:.0f} s on this machine")
    """),
    md("""
    The recorded full-mode runs of this cell (seed 0, `results/sweeps/course_recorded/`), drawn from
    their logs, so the comparison stands without running it:
    """),
    code("""
    import leo_tutorial
    from pathlib import Path
    from leo_tutorial import plots
    from leo_tutorial.train import curves_of

    recorded = sorted((Path(leo_tutorial.__file__).resolve().parents[1] / "results" / "sweeps" / "course_recorded")
                      .glob("HB1_hsdqfd-20-invariant-*_s0_*"))
    if recorded:
        for run_dir in recorded:
            last = read_log(run_dir)[-1]
            print(f"{run_dir.name}: eval success {last['eval_success']:.2f} at update {last['step']}, "
                  f"{last['wall_time']:.0f} s of run time")
        fig = plots.learning_curves(curves_of(recorded), title="HB1, h-SDQfD-20: Original vs Modified (recorded)")
    else:
        print("no recorded h-SDQfD runs here (results/ is not next to the package)")
    """),
    md("""
    And the learned top-level tables of the two runs. After the quick toy run they are still
    (near) zero; what a full run gives is exactly the question the simulation above answers
    for a coin-flip bottom level, and one you can answer for the real one by running this
    notebook in full mode.
    """),
    code("""
    for scheme, run_dir in run_dirs.items():
        trained, config = load_agent(run_dir)
        q = trained.top.q
        print(f"{scheme}: Q_top {q.shape}, max |Q| {np.abs(q).max():.3f}, greedy goals {q.argmax(axis=1).tolist()}")
    """),
    md("""
    ## The trained agent, step by step

    One greedy episode of the Modified agent just trained (`leo_tutorial.pictures.agent_strip`
    plays it with `evaluate`, the same code that scores the runs): each panel is the scene
    before an action, the red cross the chosen pixel, the title the true abstract state s̄ and
    the goal g the **learned top level** asked for. After the quick toy run expect no house
    and goals that are not s̄ − 1: this is the picture to look at again after a full run.
    """),
    code("""
    from leo_tutorial.pictures import agent_strip

    if "modified" not in run_dirs:  # the training cell's top levels learn with your two functions
        raise NotImplementedError("the Modified run comes from the training cell above; it needs top_level_reward "
                                  "and q_learning_step")
    trained, config = load_agent(run_dirs["modified"])
    fig = agent_strip(trained, "HB1", seed=1_000_000, max_steps=config.max_steps,
                      title=f"h-SDQfD (Modified) after {config.updates} updates, greedy")
    """),
    md(f"""
    ## Paper vs this course

    | | the paper | this notebook | why |
    |---|---|---|---|
    | top level | h-DQN's top level, learned concurrently (the paper does not say tabular or network) | a table Q_top (n × n, float64), one-step Q-learning, α = 0.1, γ = 0.95, ε from 0.5 | the top sees only s̄ (at most 11 values): a table has the same fixed point as a network on one-hot(s̄) and no hyperparameters of its own |
    | one top-level step | not stated | one bottom-level step (each expert goal is one action away) | the simplest reading of "the bottom attempts to achieve" a one-step goal |
    | missed goal | not stated for h-DQN | no reset: the top chooses again from where the bottom left it (LEO resets) | h-DQN has no reset rule; the episode ends only by success, an invalid scene or the step limit |
    | demonstrations | 100 episodes | 100 in the `make_agent` call above; 20 in the full-mode training cell | an earlier choice of the course, not a need: the planner takes about 0.2 s per HB1 episode here (notebook 02), so 100 would cost some 20 s more |
    | pre-training | the bottom on random goals first (h-DQN's practice) | `pretrain_updates` = 200 of 600 (full mode) | the paper gives no number |
    | budget and evidence | 10,000 steps on HB1, 4 seeds, Fig. 6 | full mode 600 updates, 1 seed, recorded (`results/sweeps/course_recorded/`: Original {recorded(ORIGINAL, "-1.eval_success")}, Modified {recorded(MODIFIED, "-1.eval_success")}); quick mode a 4-update toy | a laptop budget: {(float(recorded(ORIGINAL, "-1.wall_time", "{}")) + float(recorded(MODIFIED, "-1.wall_time", "{}"))) / 60:.0f} minutes of run time for both runs (see *Time*) |
    | networks | equivariant ASR at 128 px | the `cpu` preset (64 px; 32 px in quick mode) | CPU cost (notebook 05) |
    | simulation of the top | — | a coin-flip bottom level (`simulate`) | ours, to show the mechanism in seconds |

    ## Questions

    1. In the simulation, the Original's table is almost all zeros and its greedy goal is 0
       everywhere. Why goal 0, and why does that choice never get corrected?
    2. The Modified reward is r + 0 or r − 1. LEO's bottom level gets the same reward for its
       goal. What is then left for the Modified top level to learn that LEO fixes by rule, and
       what is the cost of learning it (compare the number of goals per state)?
    3. The top's ε decays from 0.5. What would happen to the Modified's table with ε = 0 from
       the start, given that ties go to the lowest index?

    Next: **09**, the full HB4 training run.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/08_hierarchical_baseline.ipynb")
