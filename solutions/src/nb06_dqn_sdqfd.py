"""Source of solutions/06_dqn_and_sdqfd.ipynb (run: python solutions/src/nb06_dqn_sdqfd.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook

cells = [
    md("""
    # 06 · Training the Q-networks: DQN and SDQfD

    Notebook 05 built the two networks of the ASR agent, Q_xy (a value per pixel, one map for
    pick and one for place) and Q_θ (a value per gripper angle at the chosen pixel). They
    started with random weights. This notebook shows how they are trained, in three parts:

    1. **DQN on the factored Q.** Both networks are trained towards *one* TD target, which
       comes from frozen copies of the networks (the *target networks*).
    2. **Demonstrations kept for good.** Expert transitions go into a separate store that is
       never overwritten. Half of every batch is drawn from it.
    3. **SDQfD's strict margin loss.** On expert samples, every other action whose value comes
       too close to the expert's action is pushed down.

    **You will:** write SDQfD's strict margin loss (exercise 1) and the ASR TD target with target
    networks and the patch crop (exercise 2), the function the agent's every update calls; then
    train the library's `ASRAgent` with *your* target on batches from a replay buffer with a
    permanent expert store, and watch its losses fall.

    **Time:** about 60 minutes of reading and exercises. Running it all took 109 s in full mode
    and 27 s in quick mode (`LEO_QUICK=1`), measured in a fresh kernel on the course's 2-core
    machine with one torch thread while a second job kept the other core busy.

    | | paper | this course |
    |---|---|---|
    | TD target of the factored Q | not written out: the paper adopts ASR (Wang et al. 2020) and cites it | y = r + γ (1 − done) max_θ Q_θ'(patch at argmax Q_xy'), from target networks; Q_xy and Q_θ both regressed on this one y (the library's choice) |
    | target networks | not in the paper's text | frozen copies, hard update every 100 updates (`TrainConfig.target_update`) |
    | TD loss | not said | smooth-L1 (Huber) |
    | strict margin loss | the formula, penalty l(a, a_E) "positive when a is non-expert" | the same formula, on Q_xy's map and on Q_θ |
    | margin l and its weight | **not given** | l = 0.1 and weight 0.1: the authors' code defaults |
    | margin averaged over | not said | the expert samples (the authors' code: the whole batch; `margin_average="batch"`) |
    | demonstrations | stored permanently in the replay buffer | a separate expert store; half of every batch is drawn from it (not said in the paper) |
    | lr, batch, γ | 1e-4, 32, 0.95 | `cpu` preset: 1e-4, 16, 0.95; the default `cpu-film` networks: lr 1e-3 (see the box at the end) |
    | heightmap, patch | 128 × 128 | 64 × 64, patch 12 × 12 (`cpu` presets) |
    """),
    code("""
    import time
    import numpy as np
    import matplotlib.pyplot as plt
    import torch
    from leo_tutorial import checks, planner, quick
    from leo_tutorial.agent import ReplayBuffer, losses, make_agent
    from leo_tutorial.env import make_env
    from leo_tutorial.networks import crop_patch, get_preset

    preset = get_preset("cpu")   # bf16 autocast only where the CPU has native bf16 kernels, else fp32
    torch.set_num_threads(1)  # one thread: the times below were measured so
    print(f"heightmap {preset.heightmap_size} px, patch {preset.patch_size} px, R = {preset.n_rotations} angles, "
          f"gamma = {preset.gamma}, batch {preset.batch_size}, Adam lr {preset.lr}")
    """),
    md("""
    ## 1 · DQN for the factored Q

    One transition is (s, a, r, s', done), with a = (row, col, rot). DQN fits Q(s, a) to the
    **TD target**

    $$y = r + \\gamma\\,(1 - \\text{done})\\,\\max_{a'} Q'(s', a'),$$

    where Q' is the **target network**: a copy of the online network, frozen between **hard
    updates** (every 100 updates the online weights are copied into it). Without this copy the
    target would move with every gradient step, and the network would chase itself.

    With ASR the max over a' = (pixel, angle) is taken the way the agent acts, one level after
    the other:

    1. at s', take the map of the next primitive (pick map if `next_holding == 0`, else the
       place map) from the target Q_xy', and find its argmax pixel (x', y');
    2. crop the patch of s' around (x', y') and run the target Q_θ' on it:
       `next_value = max_θ Q_θ'(patch)`.

    Both online values are regressed on the **same** y with the smooth-L1 (Huber) loss:

    $$\\mathcal{L}_{TD} = \\text{smoothL1}(Q_{xy}(s, x, y),\\ y) + \\text{smoothL1}(Q_\\theta(s, (x, y), \\theta),\\ y).$$

    Here Q_xy(s, x, y) is read on the map of the *current* primitive at the pixel taken, and
    Q_θ at the angle taken, on the patch around that pixel. Smooth-L1 is quadratic for errors
    below 1 and linear above, so a few large errors early in training do not blow up the
    gradients. Rewards are 0/1 in the base MDP (0/−1 plus the env reward in LEO's, notebook
    07) and γ = 0.95. So the values stay in about [−1, 1].
    """),
    md("""
    ## 2 · Demonstrations, stored permanently

    DQfD and SDQfD keep the expert transitions in the replay buffer **forever**. The library's
    `ReplayBuffer` has two stores: an online ring (the oldest transitions are overwritten) and
    a permanent expert store. `sample(B)` draws B/2 transitions from each store. An expert
    episode of HB1 has 6 actions, so its 6 transitions (labelled with the expert's actions)
    go into the expert store. Below we also add a few online transitions from random actions,
    the kind an untrained agent collects.
    """),
    code("""
    n_demos = 2
    episodes = planner.generate("HB1", n_demos, seed=0, progress=False,
                                heightmap_size=preset.heightmap_size, in_hand_size=preset.in_hand_size)
    torch.manual_seed(0)
    agent = make_agent("sdqfd", "HB1", preset, demos=n_demos)   # SDQfD: DQN + strict margin (l 0.1, weight 0.1)
    buffer = ReplayBuffer(preset.heightmap_size, preset.in_hand_size, capacity=1000)
    buffer.add_expert(agent.expert_transitions(episodes))

    env = make_env("HB1", heightmap_size=preset.heightmap_size, in_hand_size=preset.in_hand_size,
                   n_rotations=preset.n_rotations)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    online = {k: [] for k in buffer.fields if k != "is_expert"}
    for _ in range(8):                                  # 8 random actions (epsilon = 1)
        action = agent.act(obs["heightmap"][None], obs["in_hand"][None], [obs["holding"]], None, None,
                           epsilon=1.0, rng=rng)[0]
        next_obs, env_reward, terminated, truncated, next_info = env.step(action)
        reward, done, _ = agent.learning_reward(0, next_info["abstract_state"], env_reward, terminated, truncated)
        for key, value in [("heightmap", obs["heightmap"]), ("in_hand", obs["in_hand"]), ("holding", obs["holding"]),
                           ("action", action), ("reward", reward), ("next_heightmap", next_obs["heightmap"]),
                           ("next_in_hand", next_obs["in_hand"]), ("next_holding", next_obs["holding"]),
                           ("done", done), ("abstract_state", info["abstract_state"]),
                           ("next_abstract_state", next_info["abstract_state"]), ("goal", 0)]:
            online[key].append(value)
        obs, info = (env.reset(seed=1) if terminated or truncated else (next_obs, next_info))
    env.close()
    buffer.add({k: np.asarray(v) for k, v in online.items()})
    print(f"expert store: {buffer.n_expert} transitions, online ring: {buffer.n_online}")

    batch = buffer.sample(preset.batch_size, np.random.default_rng(1))
    print("batch fields:", {k: v.shape for k, v in list(batch.items())[:4]}, "...")
    print("is_expert:", batch["is_expert"].astype(int), f"-> {batch['is_expert'].mean():.0%} expert")
    print("expert actions (row, col, rot):", batch["action"][batch["is_expert"]][:3].tolist(), "...")
    """),
    md("""
    ## 3 · SDQfD's strict margin loss

    Demonstrations in the buffer are not enough by themselves. The TD loss only says how good
    the expert's action is; it says nothing about the other actions the expert did *not*
    take: 64 × 64 pixels × 16 angles = 65,536 per state at this notebook's `cpu` preset (the
    paper's 128 × 128 pixels × 32 angles: 524,288). The agent's argmax could still be one of those. **DQfD** adds a *large-margin* loss
    on expert samples:

    $$\\mathcal{L}_M = \\max_a\\,[Q(s, a) + l(a, a_E)] - Q(s, a_E), \\qquad
    l(a, a_E) = \\begin{cases} 0 & a = a_E \\\\ l & \\text{otherwise.}\\end{cases}$$

    Its gradient pushes down **one** action, the current best non-expert one. In an action
    space of 64 × 64 pixels, after that one goes down the next best takes its place, so
    progress is slow. **SDQfD** (*strict* DQfD) pushes down **every** non-expert action that
    comes within l of the expert's, all at once. With the set of *violators*

    $$A^{s, a_E} = \\{a \\ne a_E \\mid Q(s, a) + l > Q(s, a_E)\\},$$

    the loss of one sample is

    $$\\mathcal{L}_{SM} = \\frac{1}{|A^{s, a_E}|} \\sum_{a \\in A^{s, a_E}} [Q(s, a) + l - Q(s, a_E)],$$

    and 0 when there are no violators (the expert's action already leads by at least l). The
    paper gives neither l nor the loss's weight; the authors' code uses l = 0.1 and weight 0.1,
    and so does the course, on Q_xy's map (A = H·W pixels of the primitive used) and on Q_θ
    (A = R angles). Every term is positive, so each violator gets a gradient of +1/|A| (pushed
    down) and the expert's action gets −1 (pushed up).
    """),
    md("""
    ## Exercise 1 · the strict margin loss

    Write `strict_margin_loss(q_values, expert_index, margin=0.1)` in torch:

    * `q_values`: a float tensor (B, A), the values of the A actions in each of B states;
    * `expert_index`: a long tensor (B,), the expert's action in each state, in [0, A);
    * return a **scalar tensor**: the loss of each sample as above, averaged over the batch.
      A sample with no violators counts as 0 in that mean. The expert's own action is never a
      violator, and ties count: Q(a) + l > Q(a_E) is a strict inequality, so an action
      exactly l below the expert's is *not* a violator, but an action tied with the expert's is.

    Keep it differentiable (torch operations only, no `.item()` or NumPy in the middle): the
    agent backpropagates through it. Hints: `q_values.gather(1, expert_index[:, None])` gives
    the (B, 1) expert values; `torch.ones_like(mask).scatter_(1, index, False)` gives a mask
    that excludes the expert's column; count violators with `mask.sum(dim=1)` and guard the
    division with `.clamp(min=1)`.
    """),
    solution("""
    def strict_margin_loss(q_values, expert_index, margin=0.1):
        \"\"\"Mean over the batch of the mean excess Q(a) + margin - Q(a_E) over the violators a != a_E.\"\"\"
        ### BEGIN SOLUTION
        q_values = q_values.float()
        index = expert_index.long()[:, None]                              # (B, 1)
        excess = q_values + margin - q_values.gather(1, index)            # (B, A)
        others = torch.ones_like(excess, dtype=torch.bool).scatter_(1, index, False)
        violates = (excess > 0) & others                                  # (B, A) violators
        per_sample = (excess * violates).sum(dim=1) / violates.sum(dim=1).clamp(min=1)
        return per_sample.mean()
        ### END SOLUTION
    """, grade_id="strict_margin_loss"),
    check("checks.nb06.check_strict_margin_loss(strict_margin_loss)",
          grade_id="check_strict_margin_loss", points=4, hidden="""
          _t = lambda rows: torch.tensor(rows, dtype=torch.float32)
          for _q, _expert, _margin, _want in [([[1.0, 0.95, 0.5]], 0, 0.1, 0.05), ([[0.0, 0.3, 0.2]], 0, 0.1, 0.35),
                                              ([[1.0, 0.0]], 0, 0.5, 0.0), ([[0.0, 0.5, 1.0]], 1, 0.5, 1.0)]:
              _loss = float(strict_margin_loss(_t(_q), torch.tensor([_expert]), _margin))
              assert abs(_loss - _want) < 1e-6, \\
                  f"strict_margin_loss({_q}, expert {_expert}, margin {_margin}) should be {_want}, got {_loss:.4g}"
          """),
    md("""
    **Why "strict" helps**, in one picture: the gradient of each loss with respect to the
    values of one state with 12 actions, the expert's being action 3. DQfD's loss (its
    formula above, written out in the cell) touches only the top non-expert action. The
    strict loss touches every violator.
    """),
    code("""
    q = torch.tensor([[0.20, 0.55, 0.10, 0.50, 0.46, 0.05, 0.52, 0.30, 0.44, 0.00, 0.48, 0.15]], requires_grad=True)
    expert = torch.tensor([3])
    penalty = torch.full_like(q, 0.1).scatter(1, expert[:, None], 0.0)      # l(a, a_E)
    dqfd = (q + penalty).max(dim=1).values - q.gather(1, expert[:, None])[:, 0]
    (dqfd_grad,) = torch.autograd.grad(dqfd.mean(), q)
    (strict_grad,) = torch.autograd.grad(losses.strict_margin_loss(q, expert, 0.1), q)

    fig, axes = plt.subplots(1, 3, figsize=(12, 2.8), sharex=True)
    colours = ["tab:red" if a == 3 else "tab:blue" for a in range(q.shape[1])]
    axes[0].bar(range(12), q[0].detach(), color=colours)
    axes[0].axhline(float(q[0, 3].detach()) - 0.1, color="k", ls="--", lw=1, label="Q(a_E) − l")
    axes[0].set_title("Q(s, ·), expert action in red", fontsize=9); axes[0].legend(fontsize=8)
    for ax, grad, name in [(axes[1], dqfd_grad, f"DQfD margin ({float(dqfd):.3f})"),
                           (axes[2], strict_grad, "strict margin")]:
        ax.bar(range(12), grad[0], color=colours)
        ax.set_title(f"gradient of the {name}", fontsize=9)
    for ax in axes:
        ax.set_xlabel("action a")
    fig.tight_layout()
    print("actions pushed down by DQfD:  ", (dqfd_grad[0] > 0).nonzero().flatten().tolist())
    print("actions pushed down by SDQfD: ", (strict_grad[0] > 0).nonzero().flatten().tolist())
    """),
    md("""
    ## Exercise 2 · the ASR TD target

    Back to the target of section 1, now in full. Write `asr_td_target(nets, batch, gamma,
    patch_size)`, the function `ASRAgent.update` calls for every batch:

    * `nets` holds the networks: `nets.target_xy`, `nets.target_theta` (the frozen target
      copies) and `nets.q_xy`, `nets.q_theta` (the online ones, which the target must *not* use);
    * `batch` is a dict of tensors: `reward` (B,) float, `done` (B,) float 0/1, `next_heightmap`
      (B, 1, H, W) and `next_in_hand` (B, 1, h, h) float, metres, `next_holding` (B,) long 0/1,
      `next_goal`: None here (LEO's goal vectors in notebook 07; pass it on to both networks);
    * `nets.target_xy(heightmap, in_hand, goal)` returns `(maps, features)`: maps (B, 2, H, W),
      channel 0 the pick map and 1 the place map, and features Q_θ needs;
      `nets.target_theta(patch, in_hand, features, goal)` returns (B, R) values, one per angle;
      `crop_patch(heightmap, pixels, patch_size)` cuts (B, 1, p, p) patches around `pixels`
      (B, 2) long (row, col).

    The steps, at s': take the map of the next primitive (pick if `next_holding == 0`, place if
    1), find its argmax pixel (flatten the map: flat index k is row k // W, column k % W), crop
    the patch of s' there, run the target Q_θ' on it and take the max over the angles, then
    y = r + γ (1 − done) · that value. Return y as a float32 tensor (B,), and leave `batch`
    unchanged. The agent calls it under `torch.no_grad()`.
    """),
    solution("""
    def asr_td_target(nets, batch, gamma, patch_size):
        \"\"\"y (B,) float32 = r + gamma (1 - done) max_theta Q_theta'(patch at the argmax of Q_xy' of the next primitive).\"\"\"
        ### BEGIN SOLUTION
        heightmap, in_hand, goal = batch["next_heightmap"], batch["next_in_hand"], batch["next_goal"]
        maps, features = nets.target_xy(heightmap, in_hand, goal)                 # (B, 2, H, W)
        rows = torch.arange(maps.shape[0])
        chosen = maps[rows, batch["next_holding"].long()].flatten(1).float()      # (B, H * W)
        flat = chosen.argmax(dim=1)
        width = maps.shape[-1]
        pixels = torch.stack([flat // width, flat % width], dim=1)                 # (B, 2) row, col
        patch = crop_patch(heightmap, pixels, patch_size)                          # (B, 1, p, p)
        next_value = nets.target_theta(patch, in_hand, features, goal).float().amax(dim=1)
        return batch["reward"].float() + gamma * (1.0 - batch["done"].float()) * next_value
        ### END SOLUTION
    """, grade_id="asr_td_target"),
    check("checks.nb06.check_asr_td_target(asr_td_target)", grade_id="check_asr_td_target", points=4, hidden="""
          import types as _types
          _pick_place = lambda h, ih, g=None: (torch.cat([h, -h], dim=1), None)
          _angles = lambda p, ih, f, g=None: torch.cat([2 * p.flatten(1), 3 * p.flatten(1)], dim=1)
          _nets = _types.SimpleNamespace(
              target_xy=_pick_place, target_theta=_angles,
              q_xy=lambda h, ih, g=None: (torch.zeros(h.shape[0], 2, *h.shape[2:]), None),
              q_theta=lambda p, ih, f, g=None: torch.zeros(p.shape[0], 2))
          _h = torch.zeros(2, 1, 3, 3)
          _h[0, 0, 1, 2], _h[1, 0, 2, 0] = 1.0, -1.0
          _b = {"reward": torch.tensor([0.0, 1.0]), "done": torch.tensor([0.0, 0.0]), "next_heightmap": _h,
                "next_in_hand": torch.zeros(2, 1, 2, 2), "next_holding": torch.tensor([0, 1]), "next_goal": None}
          # pick map h peaks at (1, 2): patch 1, values (2, 3) -> 0 + 0.5 * 3; place map -h peaks at (2, 0):
          # patch -1, values (-2, -3) -> 1 + 0.5 * (-2)
          _y = asr_td_target(_nets, _b, 0.5, 1).float()
          assert torch.allclose(_y, torch.tensor([1.5, 0.0])), \\
              f"on two 3 x 3 next heightmaps (gamma 0.5) the targets should be [1.5, 0.0], got {_y.tolist()}"
          """),
    md("""
    ## 4 · Training with your target

    `ASRAgent.update(batch)` (the learner inside `make_agent`) does all of the above on a
    batch from the buffer, with the TD target from its `td_target_fn` and the margin terms from its
    `margin_loss_fn`, both now yours (exercises 1 and 2):

    ```
    loss = smoothL1(Q_xy, y) + smoothL1(Q_θ, y) + 0.1 · (strict_margin(Q_xy map) + strict_margin(Q_θ))
    ```

    Both margin terms are computed on the expert samples only. Each call is one Adam step and
    returns the losses as floats. `sync_target()` is the hard target update; `train()` calls it
    every 100 updates. Below, updates on fresh half-expert batches from the small buffer above,
    with a hard update every 10. The margin loss printed is the sum of the two margin terms
    *before* the weight 0.1; with random weights many actions are violators, so it starts near
    2 × 0.1. The cell prints its own time; on the machine above, one torch thread, the 40
    updates of full mode took about a minute or two (some 2 s per update), the 3 of quick mode
    a few seconds.
    """),
    code("""
    agent.learner.td_target_fn = asr_td_target            # every update now computes y with your function
    agent.learner.margin_loss_fn = strict_margin_loss     # ... and its two margin terms with yours
    n_updates = quick.pick(full=40, quick=3)
    sample_rng = np.random.default_rng(2)
    history, started = [], time.perf_counter()
    for step in range(1, n_updates + 1):
        out = agent.update(buffer.sample(preset.batch_size, sample_rng))
        history.append(out)
        if step % 10 == 0 or step == n_updates:
            print(f"update {step:3d}: loss {out['loss']:.4f} = td {out['td_loss']:.4f} "
                  f"+ 0.1 x margin {out['margin_loss']:.4f}")
        if step % 10 == 0:
            agent.sync_target()
    print(f"{n_updates} updates in {time.perf_counter() - started:.0f} s")

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot([h["td_loss"] for h in history], label="TD loss (your target)")
    ax.plot([h["margin_loss"] for h in history], label="your margin loss (before x 0.1)")
    for k in range(10, n_updates + 1, 10):
        ax.axvline(k - 1, color="0.8", lw=0.8)
    ax.set(xlabel="update", yscale="log", title="grey: hard target updates")
    ax.legend(fontsize=8)
    fig.tight_layout()
    """),
    md("""
    The grey lines are hard target updates: right after one, y changes (the targets now come
    from the updated networks) and the TD loss moves with it; it is not a curve that only goes
    down. At lr 1e-4, 40 updates change little: read the losses the cell printed every 10
    updates. In full mode the margin loss stays near its start, about 2 × 0.1, and the TD
    loss grows from near zero as the hard updates hand the growing values on. Learning shows over thousands of updates, with experience
    the agent collects itself: that loop, around this same update, is `leo_tutorial.train`
    (notebook 07). What this cell shows is your target and your margin loss at work inside the real update.
    """),
    md("""
    > **Paper vs this course.** Adam at lr 1e-4 is the paper's and the `cpu` preset's; the
    > course's default networks (`cpu-film`) train at 1e-3, because at 1e-4 our much smaller
    > networks did not even fit the 25 HB4 demonstrations in 1000 updates
    > (`results/probe/README.md`). The authors also clamp every gradient element to [-1, 1],
    > add weight decay 1e-5 and average the margin loss over the *whole* batch (online samples
    > count as 0, which halves it with half-expert batches); we average it over the expert
    > samples and do neither of the others by default. All three are preset options
    > (`grad_clamp`, `weight_decay`, `margin_average="batch"`), so you can try the authors' way.

    ## Questions

    1. Your target takes the argmax pixel from Q_xy' and then the max over angles from Q_θ'. Why
       is that not the max over all (pixel, angle) pairs of the factored Q, and when would the two
       differ?
    2. Where `done = 1` the target is r alone. In LEO (notebook 07) `done` is 1 whenever a goal is
       reached or missed, not only at the end of an episode. What does that do to the values the
       agent learns?
    3. Use the online networks in your target instead of the target copies (try it on the cells
       above). What changes in the TD-loss curve, and why can this diverge in a long run?

    Next, **07**: LEO, where the reward and the resets come from the abstract goals.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/06_dqn_and_sdqfd.ipynb")
