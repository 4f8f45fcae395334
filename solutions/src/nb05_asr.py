"""Source of solutions/05_asr_q_networks.ipynb (run: python solutions/src/nb05_asr.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook

cells = [
    md("""
    # 05 · ASR: the Q-networks Q_xy and Q_θ

    **You will learn** how LEO chooses one action out of a million: the augmented state
    representation (ASR) that splits it into *where* (Q_xy, a value per pixel) and *which angle*
    (Q_θ, a value per rotation), why both may be symmetric networks (the transition division and
    its invariance argument), and how inputs that must *not* turn with the scene (the goal, the
    held block) get into an equivariant network: **you write the D4-symmetric dynamic filter**
    and train the Q-networks with it.

    **Time:** about 60 minutes of reading and writing, and about 10 minutes of computing.
    Measured on the course's 2-core CPU machine with one torch thread per process while a
    second job kept the other core busy, top to bottom in a fresh kernel: the whole notebook
    in 606 s in full mode, of which the short training run (the
    `imitation_probe` cell below) took 585 s for its 300 updates (1.9 s per update); in quick
    mode (`LEO_QUICK=1`) in 24 s. The training cell prints its own time.

    LEO learns a goal-conditioned Q-function Q(s, a, ḡ). In the paper an action
    a = (p, x, y, θ) is a primitive p ∈ {pick, place}, a pixel (x, y) of the 128 × 128 heightmap
    and one of 32 gripper angles θ ∈ {0, π/16, ..., 31π/16}: **2 × 128 × 128 × 32 = 1,048,576**
    actions (the paper's own count). The holding flag k decides p (empty: pick; holding: place).
    This course's `cpu` preset uses a 64 × 64 heightmap and R = 16 angles over [0, π): a
    parallel-jaw gripper turned by π is the same grasp, so the 32 angles of the circle fold into
    16 (below). That leaves 2 × 64 × 64 × 16 = 131,072 actions, 65,536 for a given k.
    One network output per action is far too many, so LEO uses ASR and splits the choice in two:

    1. **Q_xy(s, g)**: a value for every pixel — two maps over the heightmap, one for *pick*
       (used when the gripper is empty, k = 0) and one for *place* (k = 1). The greedy pixel is
       the argmax of the right map.
    2. **Q_θ(s, (x, y), g)**: given that pixel, a value for each of the R gripper angles, from
       the **patch** of the heightmap around the pixel. The greedy angle is its argmax.

    Both are trained towards the same target (notebook 06); here we build them, look inside,
    write their dynamic filter and train them briefly. They are the symmetric networks of
    notebook 03: Q_xy is D4-equivariant (its maps turn with the heightmap) and Q_θ is
    C_{2R}-equivariant (its values shift when the patch turns).
    """),
    code("""
    import time
    import numpy as np
    import matplotlib.pyplot as plt
    import torch
    from leo_tutorial import checks, planner, plots, quick
    from leo_tutorial.diagram import system_diagram
    from leo_tutorial.networks import (PICK, PLACE, build_q_networks, crop_patch, d4_transform_image,
                                       d4_transform_pixel, get_preset, greedy_action, rotate_patch_quarter_turns,
                                       rotate_rotation_index)
    from leo_tutorial.probe import imitation_probe

    notebook_started = time.perf_counter()
    preset = get_preset("cpu")
    torch.set_num_threads(1)   # one torch thread: the times quoted here were measured so
    print(preset)
    """),
    md("""
    Where this notebook sits in the system: the state goes to the abstractor C(s) (notebook
    04), its label s̄ gives the goal (notebook 07), and the two Q-networks of this notebook turn
    (state, goal) into an action.
    """),
    code("""
    fig = system_diagram()
    """),
    md("""
    ## The transition division, and why the networks may be symmetric

    ASR (the paper's Section on goal-conditioned ASR, after Wang et al. 2020) divides one
    transition of the goal-conditioned MDP, s, ḡ →(a)→ s', into two:

    $$s, \\bar g \\xrightarrow{a_{xy}} \\tilde s, \\qquad \\tilde s, \\bar g \\xrightarrow{\\theta} s'.$$

    s̃ is the state the action would lead to with the angle fixed at θ = 0 (a = (p, a_xy, 0));
    the second transition only turns the gripper. Learning Q(s, a, ḡ) then becomes learning a
    **position** function Q_xy(s, a_xy, ḡ) and a **rotation** function Q_θ(s̃, θ, ḡ), which in
    practice sees only what decides the angle: the in-hand image H and a patch P of the
    heightmap around (x, y).

    Why may both be equivariant networks? The paper's argument: treat the **augmented state**
    (s, ḡ) as the state of an ordinary MDP. Its reward R'_g((s, ḡ), a_xy, (s', ḡ)) is
    *invariant*: whether the abstract goal ḡ is reached does not depend on where on the table,
    or at what orientation, the scene is built. Its transitions are *invariant* too: turn or
    shift the scene and the action by the same element of SE(2), and the outcome is the turned
    or shifted outcome. With an invariant reward and invariant transitions, the optimal Q is
    invariant (notebook 03): Q_xy(g·s, g·a_xy, ḡ) = Q_xy(s, a_xy, ḡ), so its maps turn with the
    heightmap. Because s̃ is itself a state, the same argument with the augmented state
    (s̃, ḡ) makes Q_θ invariant under rotations of the patch. Note what does *not* turn: the
    goal ḡ (an abstract label) and the in-hand image H (α s = (α I, H, k)). They must enter the
    networks in a way that keeps the symmetry: that is the dynamic filter you write below.
    """),
    md("""
    The `cpu` preset is the paper's architecture at half the resolution and with few feature
    fields, so that it trains on a laptop: a 64 × 64 heightmap (4.7 mm per pixel), a 12 × 12
    patch and in-hand image, R = 16 angles over [0, π). It is also the preset whose goal enters
    through dynamic filters (the course's default, `cpu-film`, uses FiLM for the goal; below).
    An expert episode of HB1 (7 abstract
    states) at that resolution gives us real states to look at.

    Is that too small to learn as fast as the paper's network? The course measured it
    (`results/preset_study/`: HB1, LEO-SDQfD-5, one seed each, the same 1000 updates): the `cpu`
    preset, a copy with twice the feature fields (`cpu-wide`) and a copy at the paper's 128 × 128
    resolution (`cpu-128`) all passed 0.9 eval success by update 500, and fp32 learned no faster
    than bf16. The plain-CNN twin of the `cpu` preset stayed at 0.00 for all 1000 updates: at this
    size, the symmetry is what makes the small network work.
    """),
    code("""
    (episode,) = planner.generate("HB1", episodes=1, seed=0, progress=False,
                                  heightmap_size=preset.heightmap_size, in_hand_size=preset.in_hand_size)
    n_classes = 7                                   # HB1: abstract states 0..6
    torch.manual_seed(0)
    q_xy, q_theta = build_q_networks(preset, n_classes=n_classes)   # random weights
    q_xy.eval(); q_theta.eval()
    for name, net in [("Q_xy", q_xy), ("Q_theta", q_theta)]:
        print(f"{name}: {sum(p.numel() for p in net.parameters()):,} parameters")

    def state(t):
        \"\"\"State t of the episode as network inputs (batch of 1) and its goal vector.\"\"\"
        heightmap = torch.from_numpy(episode.heightmaps[t][None]).float()        # (1, 1, 64, 64) metres
        in_hand = torch.from_numpy(episode.in_hands[t][None]).float()            # (1, 1, 12, 12) metres
        s = int(episode.abstract_states[t])
        goal = torch.zeros(1, 2 * n_classes)                                    # [one-hot s̄, one-hot ḡ]
        goal[0, s] = 1
        goal[0, n_classes + max(s - 1, 0)] = 1                                  # the next abstract goal
        return heightmap, in_hand, int(episode.holding[t]), goal

    heightmap, in_hand, holding, goal = state(0)
    print("heightmap", tuple(heightmap.shape), "in_hand", tuple(in_hand.shape), "holding", holding,
          "goal", goal.int().tolist())
    """),
    md("""
    ## Q_xy: two value maps, and the dynamic filters

    Q_xy is a residual U-Net of escnn D4 convolutions over the heightmap. Its output is
    `maps` (B, 2, H, W) — channel `PICK` = 0, channel `PLACE` = 1 — and `features` (B, F), its
    bottleneck pooled over the group and over space (D4-*invariant*), which Q_θ receives.

    Two inputs must *not* turn with the heightmap: the in-hand image H (α s = (α I, H, k)) and
    the goal vector [one-hot s̄, one-hot ḡ]. They enter through **dynamic filters**: a small
    network turns the condition into the weights of a 3 × 3 convolution, one per sample, applied
    to invariant (scalar) channels just before the output. The predicted kernels are D4-symmetric
    (one number for the centre, one for the four edge taps, one for the four corners), so the
    maps stay equivariant whatever the condition.

    * the **in-hand** filter acts on the **place** branch only (what you hold decides where to
      put it; where to pick does not depend on an empty hand);
    * the **goal** filters act on **both** branches (which block to pick next depends on the goal).

    This notebook builds the `cpu` preset, where the goal enters exactly so. The course's default
    networks (`cpu-film`, and `cpu-film-wide` for HB4) let the goal in earlier and everywhere:
    **FiLM**, one scale and one shift per regular field, predicted from the goal vector, at the
    bottleneck and at every decoder level, `h * (1 + gamma(goal)) + beta(goal)`. The group only
    permutes the channels *within* a regular field, so a number per field commutes with every
    rotation and flip: still exactly equivariant. On HB4 this imitated held-out expert episodes
    far better (`results/probe/README.md`). Even there the in-hand image still enters the place
    branch through a dynamic filter.
    """),
    code("""
    with torch.no_grad():
        maps, features = q_xy(heightmap, in_hand, goal)
    print("maps", tuple(maps.shape), "features", tuple(features.shape))

    with torch.no_grad():
        other_hand, _ = q_xy(heightmap, torch.rand_like(in_hand) * 0.03, goal)
        other_goal, _ = q_xy(heightmap, in_hand, torch.roll(goal, 1, dims=1))
    for what, other in [("another in-hand image", other_hand), ("another goal", other_goal)]:
        print(f"{what:22s}: pick map changes by {float((other[0, PICK] - maps[0, PICK]).abs().max()):.2e}, "
              f"place map by {float((other[0, PLACE] - maps[0, PLACE]).abs().max()):.2e}")
    """),
    md("""
    The pictures: the two maps over the heightmap of the first state (nothing held, so the pick
    map is the one used) and of the second (holding a block: the place map). With random weights
    the maps mostly trace the heights; training (notebook 06) makes them peak at good actions.
    """),
    code("""
    fig, axes = plt.subplots(2, 3, figsize=(10, 6.5))
    for row, t in enumerate([0, 1]):
        hm, ih, k, gl = state(t)
        with torch.no_grad():
            m, _ = q_xy(hm, ih, gl)
        plots.show_heightmap(hm[0, 0], ax=axes[row, 0], vmax=0.06, action=episode.actions[t],
                             title=f"state {t}: holding={k}, expert action +")
        for col, (channel, name) in enumerate([(PICK, "pick"), (PLACE, "place")], start=1):
            ax = axes[row, col]
            plots.show_heightmap(hm[0, 0], ax=ax, vmax=0.06)
            im = ax.imshow(m[0, channel].numpy(), cmap="magma", alpha=0.6)
            used = " (used)" if channel == k else ""
            ax.set_title(f"Q_xy {name} map{used}", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    """),
    md("""
    ## The patch and Q_θ

    Q_θ looks at the P × P patch of the heightmap around the chosen pixel (`crop_patch`; for
    even P the pixel sits at index (P/2, P/2), zeros beyond the border), the in-hand image,
    Q_xy's features and the goal. Its convolutions are escnn layers over the rotation group
    C_{2R} = C32: the last one outputs one regular field, 2R = 32 values for the angles j·π/R
    over the full circle. A parallel-jaw gripper turned by π is the same grasp, so the two
    halves are averaged (folded) into R = 16 values for the angles i·π/R in [0, π).
    """),
    code("""
    pixel = torch.from_numpy(np.asarray(episode.actions[0][:2])[None]).long()   # the expert's pick pixel, (1, 2)
    patch = crop_patch(heightmap, pixel, preset.patch_size)            # (1, 1, 12, 12)
    with torch.no_grad():
        theta_values = q_theta(patch, in_hand, features, goal)[0]      # (16,)
        circle = q_theta.full_circle_values(patch, in_hand, features, goal)[0]   # (32,)
    print("patch", tuple(patch.shape), "| Q_theta", tuple(theta_values.shape), "| full circle", tuple(circle.shape))
    print("fold check:", torch.allclose(theta_values, circle.reshape(2, -1).mean(0)))

    fig, axes = plt.subplots(1, 2, figsize=(9, 3), gridspec_kw={"width_ratios": [1, 2.4]})
    plots.show_heightmap(patch[0, 0], ax=axes[0], vmax=0.06, title="patch at the expert's pick")
    angles = np.arange(q_theta.n_rotations) * 180 / q_theta.n_rotations
    axes[1].bar(angles, (theta_values - theta_values.mean()).numpy(), width=8)
    axes[1].axvline(angles[episode.actions[0][2]], color="r", ls="--", label="expert's angle")
    axes[1].set_xlabel("gripper angle (degrees)"); axes[1].set_ylabel("Q_θ − mean")
    axes[1].set_title("Q_θ over the 16 angles (random weights: tiny differences)", fontsize=9)
    axes[1].legend(fontsize=8); fig.tight_layout()
    """),
    md("""
    ## Exercise · the D4-symmetric dynamic filter

    A dynamic filter is a 3 × 3 convolution whose weights are not fixed: a small network (here
    a linear layer on the goal embedding) predicts them **per sample**, so each state in the
    batch is filtered with the kernels of its own goal. The library's `DynamicFilter` predicts
    the kernels and adds a bias; **you write the layer that applies them**, and the Q-networks
    below are built with your layer inside (`build_q_networks(..., dynamic_filter=...)`).

    Applying an arbitrary kernel would break the symmetry: turn the heightmap by 90° and the
    maps should turn with it, but a kernel that "looks to the right" would then look the wrong
    way. The fix is to make every kernel **D4-symmetric**, the same under all 8 turns and
    mirrors: average it over the group,

    $$\\bar w = \\frac{1}{8} \\sum_{g \\in D_4} g \\cdot w,$$

    with g acting on the 3 × 3 taps (the last two axes). A kernel that no rotation or mirror
    changes gives the same answer on a turned image as the turned answer: the layer is
    equivariant for *any* predicted w, so the goal can change the maps without breaking the
    symmetry. (The features it filters are scalar, invariant channels; for regular fields the
    kernel would also have to permute channels.)

    Write `dynamic_conv3x3(features, filters)`:

    * `features`: a float tensor (B, C_in, H, W), the scalar feature maps;
    * `filters`: a tensor (B, C_out, C_in, 3, 3), one bank of kernels per sample (axis 1 the
      output channel, axis 2 the input channel); do not change it;
    * return (B, C_out, H, W) in the dtype of `features`: sample b cross-correlated (what
      `F.conv2d` computes) with the D4 mean of `filters[b]`, zero padding 1 so the maps keep
      their size. Each sample only with its own filters. Keep it in torch (training
      differentiates through it).

    Hints: `torch.rot90(w, k, dims=(-2, -1))` turns the taps by k quarter turns and
    `.flip(-1)` mirrors them; `torch.stack([...]).mean(dim=0)` averages. One grouped
    convolution does all samples at once: reshape the features to (1, B · C_in, H, W), the
    kernels to (B · C_out, C_in, 3, 3), and call `F.conv2d(..., padding=1, groups=B)`
    (a loop over the batch is fine too).
    """),
    solution("""
    import torch.nn.functional as F

    def dynamic_conv3x3(features, filters):
        \"\"\"Per-sample 3x3 convolution with D4-symmetrised filters.

        features (B, C_in, H, W); filters (B, C_out, C_in, 3, 3) -> (B, C_out, H, W), features' dtype.
        \"\"\"
        ### BEGIN SOLUTION
        turns = [torch.rot90(filters, k, dims=(-2, -1)) for k in range(4)]
        symmetric = torch.stack(turns + [t.flip(-1) for t in turns]).mean(dim=0)
        batch, c_in, height, width = features.shape
        c_out = filters.shape[1]
        out = F.conv2d(features.reshape(1, batch * c_in, height, width),
                       symmetric.reshape(batch * c_out, c_in, 3, 3).to(features.dtype), padding=1, groups=batch)
        return out.reshape(batch, c_out, height, width)
        ### END SOLUTION
    """, grade_id="dynamic_conv3x3"),
    check("checks.nb05.check_dynamic_conv3x3(dynamic_conv3x3)", grade_id="check_dynamic_conv3x3", points=4,
          hidden="""
          _g = torch.Generator().manual_seed(11)
          _x, _w = torch.randn(2, 3, 5, 7, generator=_g), torch.randn(2, 4, 3, 3, 3, generator=_g)
          _y = dynamic_conv3x3(_x, _w)
          assert _y.shape == (2, 4, 5, 7) and _y.dtype == torch.float32, \\
              f"features (2, 3, 5, 7) and filters (2, 4, 3, 3, 3) should give float32 (2, 4, 5, 7), got {_y.dtype} {tuple(_y.shape)}"
          assert torch.allclose(dynamic_conv3x3(torch.rot90(_x, 1, dims=(-2, -1)), _w), torch.rot90(_y, 1, dims=(-2, -1)),
                                atol=1e-5), "turning the features a quarter turn should turn the output with them"
          assert torch.allclose(dynamic_conv3x3(_x.flip(-1), _w), _y.flip(-1), atol=1e-5), \\
              "mirroring the features should mirror the output with them"
          assert torch.allclose(dynamic_conv3x3(_x[1:], _w[1:]), _y[1:], atol=1e-5), \\
              "each sample should be convolved with its own filters: sample 1 alone gives another output"
          """),
    md("""
    ### Your layer inside Q_xy

    `build_q_networks(preset, n_classes, dynamic_filter=dynamic_conv3x3)` builds the `cpu`
    networks with **your** layer in every dynamic filter of Q_xy (the in-hand filter of the
    place branch and the goal filters of both branches). The layer then predicts all 9 taps of
    each kernel and leaves the symmetry to your function. (The library's default predicts the 3
    numbers of a symmetric kernel directly, centre, edge and corner: the same family of kernels,
    since the D4 mean of a 3 × 3 kernel is exactly such a kernel.) Turn the heightmap: do the
    maps turn with it, for every goal?
    """),
    code("""
    torch.manual_seed(0)
    your_xy, your_theta = build_q_networks(preset, n_classes=n_classes, dynamic_filter=dynamic_conv3x3)
    your_xy.eval()
    with torch.no_grad():
        base, _ = your_xy(heightmap, in_hand, goal)
        for g in range(8):
            turned, _ = your_xy(d4_transform_image(heightmap, g), in_hand, goal)
            err = float((turned - d4_transform_image(base, g)).abs().max() / base.abs().max())
            print(f"D4 element {g} (flip={g // 4}, quarter turns={g % 4}): maps error {err:.1e}")
    """),
    md("""
    ### A short training run with your layer

    Does the network learn with your layer? `imitation_probe` (`leo_tutorial.probe`) trains a
    LEO-SDQfD learner on 5 HB1 expert episodes only (the agent's own TD + strict margin loss,
    notebook 06; no RL, no exploration), then asks, on **held-out** expert episodes it never
    saw, whether the greedy action for each (state, goal) is the expert's (pixel within 1 px,
    same angle), whether that action, executed in the simulator from the expert's scene,
    reaches the goal, and whether the greedy agent builds the whole house. Before training,
    random networks agree with the expert on almost nothing.

    The cell prints its own time: on the course's 2-core machine, one torch thread, the other
    core busy with a second job, its 300 updates and 10 held-out episodes took about ten minutes
    (some 2 s per update), the 3 updates of quick mode a few seconds. By default it trains 300 updates and scores 10 held-out episodes; in quick mode
    (CI) 3 updates on a 32 × 32 heightmap: it only shows the code runs.
    """),
    code("""
    budget = quick.pick(full=dict(updates=300, heldout=10),
                        quick=dict(updates=3, heldout=1,
                                   overrides=dict(heightmap_size=32, patch_size=8, in_hand_size=8)))
    started = time.perf_counter()
    result = imitation_probe("HB1", preset="cpu", threads=1, progress=False, dynamic_filter=dynamic_conv3x3, **budget)
    held = result["heldout"]
    print(f"{result['updates']} updates in {time.perf_counter() - started:.0f} s "
          f"({result['seconds_per_update']:.2f} s per update), on {result['heldout_episodes']} held-out episodes:")
    print(f"  greedy pixel within 1 px of the expert's: {held['pixel_within_1px']:.2f}, same angle too: "
          f"{held['pixel_and_rotation']:.2f}")
    print(f"  one-step goal success (the action reaches its goal): {held['one_step_goal_success']:.2f}")
    print(f"  whole house built by the greedy agent: {held['whole_episode_success']:.2f}")
    fig, ax = plt.subplots(figsize=(6, 2.6))
    goals_seen = sorted(held["goal_success"])
    ax.bar([str(g) for g in goals_seen], [held["goal_success"][g] for g in goals_seen])
    ax.set_xlabel("goal ḡ"); ax.set_ylabel("one-step success"); ax.set_ylim(0, 1.05)
    ax.set_title(f"HB1, held-out expert states, after {result['updates']} updates with your filter", fontsize=9)
    fig.tight_layout()
    """),
    md("""
    ## The greedy action

    Acting is the argmax of the right map (pick if k = 0, place if k = 1), then the argmax of
    Q_θ on the patch at that pixel: `networks.greedy_action` does both for a batch.
    """),
    code("""
    with torch.no_grad():
        for t in range(len(episode.actions)):
            hm, ih, k, gl = state(t)
            action = tuple(int(v) for v in greedy_action(q_xy, q_theta, hm, ih, torch.tensor([k]), gl))
            print(f"state {t} (holding={k}): greedy action (row, col, rot) {action}, expert {tuple(episode.actions[t])}")
    """),
    md("""
    ## The symmetry, in the networks

    Turn the heightmap by any D4 element g: the two maps turn with it (exactly, up to rounding),
    while the in-hand image and the goal stay as they are. Turn the patch by a quarter turn: the
    16 Q_θ values shift by R/2 = 8 places.
    """),
    code("""
    with torch.no_grad():
        base, base_features = q_xy(heightmap, in_hand, goal)
        for g in range(8):
            turned, turned_features = q_xy(d4_transform_image(heightmap, g), in_hand, goal)
            err = float((turned - d4_transform_image(base, g)).abs().max() / base.abs().max())
            inv = float((turned_features - base_features).abs().max())
            print(f"g={g} (flip={g // 4}, quarter turns={g % 4}): maps error {err:.1e}, features change {inv:.1e}")
        shifted = q_theta(rotate_patch_quarter_turns(patch, 1), in_hand, features, goal)[0]
    print("Q_theta(turned patch)[rotate_rotation_index(i, 8, 16)] == Q_theta(patch)[i]:",
          torch.allclose(shifted[rotate_rotation_index(torch.arange(16), 8, 16)], theta_values, atol=1e-7))
    """),
    md("""
    So the greedy **pixel** of a turned state is the turned greedy pixel — a network trained on
    one scene acts the same way on its turned copies. The greedy **angle** follows only
    approximately: for an even patch side the pixel is not at the patch's exact centre, so the
    patch cut around the turned pixel is the turned patch moved by one pixel.
    """),
    code("""
    row, col, rot = (int(v) for v in greedy_action(q_xy, q_theta, heightmap, in_hand, torch.tensor([holding]), goal))
    for k in range(1, 4):
        turned = tuple(int(v) for v in greedy_action(q_xy, q_theta, d4_transform_image(heightmap, k), in_hand,
                                                     torch.tensor([holding]), goal))
        expected_pixel = tuple(d4_transform_pixel(torch.tensor([row, col]), k, *heightmap.shape[-2:]).tolist())
        print(f"{90 * k:3d}°: greedy pixel {turned[:2]}, turned greedy pixel {expected_pixel}, "
              f"same: {turned[:2] == expected_pixel}")
    """),
    code("""
    print(f"this notebook ran in {time.perf_counter() - notebook_started:.0f} s")
    """),
    md("""
    ## Paper vs this course

    | | the paper (and the authors' code, `hmhuy2000/LEO`) | this course | why |
    |---|---|---|---|
    | action space | 2 × 128 × 128 × 32 = 1,048,576 (32 angles over the full circle) | `cpu`: 2 × 64 × 64 × 16 (16 angles over [0, π); Q_θ's 32 full-circle values folded in pairs) | half the resolution for a CPU; a parallel-jaw grasp turned by π is the same grasp |
    | goal input | the abstract goal; the authors' code feeds [s̄, ḡ] (one-hot state and goal) | [one-hot s̄, one-hot ḡ], as the authors' code | the paper's text speaks of ḡ only; the state's own label tells the network where it stands |
    | how the goal enters Q_xy | an *equivariant* dynamic filter over the 16 regular fields before both heads (weights from an MLP and a CNN on [s̄, ḡ]) | `cpu`: the D4-symmetric 3 × 3 filter you wrote, on the invariant head channels; `cpu-film` (default): FiLM, a scale and shift per regular field at the bottleneck and every decoder level | a per-sample convolution over 128 channels costs too much on 2 CPU cores; FiLM imitated HB4 far better (`results/probe/`) |
    | Q_θ and the goal | does not see the goal | `cpu`: sees it; `cpu-film`: does not, as the authors' | the `cpu` preset is the first course version |
    | network widths, resolution | D4 widths 16-32-64-128, 128 px, 24 px patch, batch 32, lr 1e-4 | `cpu`: 2-4-8-8, 64 px, 12 px patch, batch 16, lr 1e-4 (`cpu-film`: 1e-3) | 243 × cheaper per update (README, *Measured here*) |
    """),
    md("""
    ## Questions

    1. On a 3 × 3 grid, averaging a kernel over the 4 quarter turns alone already gives a
       kernel that every mirror leaves unchanged. Why? Would that still hold for a 5 × 5
       kernel?
    2. Your layer is equivariant for any filters. What would go wrong if the dynamic filter
       acted on *regular* fields (channels the group permutes) with the same symmetric kernel
       for every channel, and what would the authors' equivariant dynamic filter have to do
       instead?
    3. The transition division makes Q_θ a function of (s̃, θ, ḡ). Why is it enough, in
       practice, to show Q_θ only the patch around (x, y) and the in-hand image, and when could
       that be too little?

    Next: **06**, training these networks from expert observations and the agent's own
    experience.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/05_asr_q_networks.ipynb")
