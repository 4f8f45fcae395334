"""Source of solutions/04_state_abstractor.ipynb (run: python solutions/src/nb04_abstractor.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook

cells = [
    md("""
    # 04 · The state abstractor C(s)

    LEO's agent is told *what* to reach next, not *how*: an abstract goal ḡ, "be one step
    closer". Whether it got there is decided by a classifier, the **state abstractor**

    C(s): scene s = (I, H, k) → abstract state s̄ ∈ {0, …, 2N − 2},

    trained on the expert's labelled states from notebook 02 (s̄ = optimal steps still needed).
    The goal is reached when C(s') = ḡ. If C is wrong, the agent is rewarded for the wrong
    things, so it must be very accurate: we aim for ≥ 98 % on held-out scenes.

    **Why invariant?** Turning the whole scene does not change how far the house is from
    finished: C(αs) = C(s) for every rotation α. The heightmap I turns with the scene, the in-hand
    image H (seen in the gripper's frame) does not. The paper builds C as an invariant function
    with D4-equivariant CNNs on I (it does not say how the invariance is reached); this course
    ends them in **group pooling**, which makes C exactly invariant to the 8 quarter-turns and
    mirrorings of the pixel grid, and uses an ordinary CNN on H.

    Architecture (`leo_tutorial.abstractor.StateAbstractor`):
    five [conv + ReLU + max-pool] stages on I (escnn, D4 regular fields) → group pooling →
    global max; three [conv + ReLU + max-pool] stages on H; concatenate; three fully connected
    layers; softmax over the 2N − 1 classes.

    **You will:** see why C(s) must be invariant and how group pooling turns D4-equivariant
    features into invariant ones and write that pooling (exercise 1); write the abstractor's
    training step (exercise 2); `train_abstractor` then trains with *both* of your functions
    (your pooling inside the heightmap encoder, your step for every batch); train the invariant
    abstractor and its CNN twin on the same small data, read their confusion matrices, and test
    both on turned scenes and on scenes that are no class.

    **Time:** about 60 minutes of reading and exercises. Running it all took 30–34 s in quick mode
    (`LEO_QUICK=1`; two runs, `python benchmarks/course_quick.py`) on a 2-core Intel Xeon at 2.0 GHz, no bf16,
    one torch thread, with a second job on the other core. In full mode it took
    141 s and 265 s top to bottom (two runs: an AMD EPYC and an Intel Xeon, both 2-core, each with a
    training job on the other core; the book's copy of this lesson, `.venv/bin/python book/lessons.py
    solutions/04_state_abstractor.ipynb`); the earlier "more than 25 minutes" was an overloaded
    machine.

    **Paper vs this course**

    | | paper | this course |
    |---|---|---|
    | classifier | "equivariant CNNs using the group D4" on I, a CNN on H, fully connected layers, a softmax | the same; five conv stages on I, three on H, three FC layers (the paper gives no layer sizes) |
    | how invariance is reached | not said | **group pooling** (max over each regular field's 8 channels), then a global max: a course choice |
    | loss, optimiser | cross-entropy; 12,000 steps, batch 32, lr 1e-3 | the same in `leo abstractor train`; this notebook trains 600 steps (30 in quick mode) with Adam |
    | samples per class | 250 (BS, HB1), 500 (HB2, HB3), 1000 (HB4) | the same for `results/abstractors/`; 100 HB2 episodes here |
    | image size | 128 × 128 heightmaps | 64 × 64 (the `cpu` preset) |
    | validation, best weights | not said | 10 % of the episodes held back; the weights of the best validation loss are kept |
    | scenes that are no class | proper outlier handling left to future work | a softmax threshold maps them to 2N − 2 (a course choice) |
    """),
    code("""
    import time
    import numpy as np
    import matplotlib.pyplot as plt
    import torch
    import torch.nn.functional as F
    from escnn import gspaces
    from escnn import nn as enn
    from leo_tutorial import abstractor, checks, plots, quick
    from leo_tutorial.env import get_task
    from leo_tutorial.networks import d4_transform_image

    torch.set_num_threads(1)  # steadier than 2 on a small shared CPU
    TASK = "HB2"
    n_classes = get_task(TASK).n_classes
    # each expert episode gives one scene of every class (64 x 64 heightmaps: the cpu preset)
    data = abstractor.class_dataset(TASK, quick.pick(full=100, quick=10), seed=0, cache=False, progress=False)
    held_out = abstractor.class_dataset(TASK, quick.pick(full=60, quick=6), seed=abstractor.HELD_OUT_SEED_OFFSET,
                                        cache=False, progress=False)
    print(TASK, n_classes, "classes |", {k: v.shape for k, v in data.items()})
    """),
    md("One expert episode's scenes, one per class (the number is s̄):"),
    code("""
    first = data["episode"] == 0
    fig, axes = plt.subplots(2, n_classes, figsize=(2 * n_classes, 4))
    for j, k in enumerate(np.flatnonzero(first)):
        plots.show_heightmap(data["heightmaps"][k].astype(np.float32), ax=axes[0, j], vmax=0.08,
                             title=f"s̄ = {data['labels'][k]}")
        plots.show_heightmap(data["in_hands"][k].astype(np.float32), ax=axes[1, j], vmax=0.08, title="in hand")
    fig.tight_layout()
    """),
    md("""
    ## Exercise 1 · group pooling

    A D4 **regular field** is 8 channels that the group *permutes*: turning the input by g moves
    every map in space *and* shuffles the 8 channels of each field. The maximum over a field's 8
    channels does not care about the shuffle: it is a scalar map that only moves in space.
    After a final global max over space it does not move at all: invariant features.

    Write `group_pool(x, n_fields)`: x is a tensor (B, n_fields · 8, H, W) of regular fields, field
    k being channels 8k … 8k + 7; return (B, n_fields, H, W), the max over each field's channels.
    """),
    solution("""
    def group_pool(x, n_fields):
        \"\"\"(B, n_fields * 8, H, W) regular fields -> (B, n_fields, H, W) invariant scalar maps.\"\"\"
        ### BEGIN SOLUTION
        b, _, h, w = x.shape
        return x.reshape(b, n_fields, 8, h, w).amax(dim=2)
        ### END SOLUTION
    """, grade_id="group_pool"),
    check("checks.nb04.check_group_pool(group_pool)", grade_id="check_group_pool", points=2, hidden="""
          _pooled = group_pool(torch.arange(16.0).reshape(1, 16, 1, 1), 2).flatten().tolist()
          assert _pooled == [7.0, 15.0], ("group_pool of channels 0, 1, ..., 15 in 2 fields should be [7.0, 15.0], the "
                                          f"largest of each field's 8 channels, got {_pooled}")
          """),
    md("""
    ## One equivariant [conv + max-pool] stage, in escnn

    One stage of the heightmap encoder written with escnn's layers (given code): a 3 × 3
    steerable convolution `enn.R2Conv` into `out_fields` regular fields, a ReLU (pointwise, so it
    commutes with permuting channels), and 2 × 2 max pooling channel by channel. Max pooling is
    fine for regular fields because the group only permutes their channels; for other
    representations one would pool norms instead. (The library's `HeightmapEncoder` builds the
    same stages through `leo_tutorial.networks.blocks`, which also makes the plain-CNN twin.)
    """),
    code("""
    def conv_pool_block(in_type, out_fields):
        \"\"\"One D4 stage: 3x3 R2Conv -> ReLU -> 2x2 max pool; out: out_fields regular fields.\"\"\"
        out_type = enn.FieldType(in_type.gspace, out_fields * [in_type.gspace.regular_repr])
        return enn.SequentialModule(
            enn.R2Conv(in_type, out_type, kernel_size=3, padding=1),
            enn.ReLU(out_type),
            enn.PointwiseMaxPool2D(out_type, 2),
        )
    """),
    md("""
    ### Where the grid centre bites

    A quarter turn of an image turns it about its centre. A 2 × 2 pooling grid over an **even**
    side is mapped onto itself by that turn; over an **odd** side the last row and column are
    dropped, on one side only, and the symmetry breaks. Two of these stages, then your group pooling and
    a global max, on a 12 × 12 input (12 → 6 → 3) and on a 10 × 10 one (10 → 5 → 2, the 5 is odd):
    """),
    code("""
    gs = gspaces.flipRot2dOnR2(4)
    torch.manual_seed(0)
    stage1 = conv_pool_block(enn.FieldType(gs, [gs.trivial_repr]), 2)
    stage2 = conv_pool_block(stage1.out_type, 2)
    encoder = enn.SequentialModule(stage1, stage2).eval()

    def features(img):
        out = encoder(enn.GeometricTensor(img, encoder.in_type)).tensor
        return group_pool(out, 2).amax(dim=(-2, -1))

    for side in (12, 10):
        img = torch.rand(1, 1, side, side)
        with torch.no_grad():
            err = max(float((features(d4_transform_image(img, g)) - features(img)).abs().max()) for g in range(8))
        print(f"{side} x {side}: largest change of the features over the 8 elements = {err:.2e}")
    """),
    md("""
    That is why the abstractor needs sides divisible by 2⁵ = 32 (64 for the cpu preset, 128 for
    the paper's): every stage's side stays even. It checks this when you build it.

    ## The whole abstractor, invariant and not

    `StateAbstractor(n_classes, heightmap_size, in_hand_size, invariant=...)`; the plain-CNN twin
    has the same stages and channel counts with ordinary convolutions. Random weights, the same
    scene under the 8 elements of D4:
    """),
    code("""
    torch.manual_seed(0)
    nets = {"invariant": abstractor.build_abstractor(TASK, "cpu", invariant=True),
            "CNN": abstractor.build_abstractor(TASK, "cpu", invariant=False)}
    hm = torch.from_numpy(data["heightmaps"][:4].astype(np.float32))
    ih = torch.from_numpy(data["in_hands"][:4].astype(np.float32))
    for name, net in nets.items():
        net.eval()
        with torch.no_grad():
            ref = net(hm, ih)
            change = max(float((net(d4_transform_image(hm, g), ih) - ref).abs().max()) for g in range(8))
        print(f"{name:9s}: largest logit change under D4 {change:.2e}   "
              f"({sum(p.numel() for p in net.parameters())} parameters)")
    """),
    md("""
    ## Exercise 2 · the training step

    C(s) is trained as the paper says, by minimising the cross-entropy between its predicted
    class probabilities and the expert's labels,

    $$\\mathcal{L}_{CE} = -\\frac{1}{B}\\sum_{i=1}^{B} \\log \\mathcal{C}(s_i)_{\\bar s_i},$$

    one batch at a time. Write `supervised_step(model, optimizer, heightmaps, in_hands, labels)`,
    one step on one batch:

    * `model`: the abstractor (`model(heightmaps, in_hands)` gives logits (B, 2N − 1), *before*
      the softmax); `optimizer`: a torch optimiser over its parameters;
    * `heightmaps` (B, 1, H, W) and `in_hands` (B, 1, h, h), float32, metres; `labels` (B,) int64
      abstract states;
    * put the model in train mode (`model.train()`: the validation between steps leaves it in
      eval mode, where escnn's layers cache their filters and the next backward fails), compute
      the logits and the mean cross-entropy (`F.cross_entropy(logits, labels)` applies the
      log-softmax itself), zero the old gradients, backpropagate, take the optimiser step;
    * return the batch's loss before the step as a Python float; leave the inputs unchanged.

    `train_abstractor(..., training_step=supervised_step)` then calls your function for every
    batch (its default is the library's own step).
    """),
    solution("""
    def supervised_step(model, optimizer, heightmaps, in_hands, labels):
        \"\"\"One cross-entropy step of the abstractor on a batch; returns the loss before the step (float).\"\"\"
        ### BEGIN SOLUTION
        model.train()
        loss = F.cross_entropy(model(heightmaps, in_hands), labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return float(loss.detach())
        ### END SOLUTION
    """, grade_id="supervised_step"),
    check("checks.nb04.check_supervised_step(supervised_step)", grade_id="check_supervised_step", points=3,
          hidden="""
          _m = checks.nb04.TinyAbstractor([[0.0] * 13] * 3, [0.0, 0.0, 0.0])   # zero logits: loss ln 3
          _loss = supervised_step(_m, torch.optim.SGD(_m.parameters(), lr=1.0), torch.ones(2, 1, 3, 3),
                                  torch.ones(2, 1, 2, 2), torch.tensor([0, 0]))
          assert abs(float(_loss) - float(np.log(3.0))) < 1e-6, ("with zero logits over 3 classes the loss returned "
                                                                 f"should be ln 3 = 1.0986 (before the step), got {_loss!r}")
          _bias = _m.linear.bias.detach().tolist()
          assert np.allclose(_bias, [2 / 3, -1 / 3, -1 / 3], atol=1e-6), (
              "after one SGD step at lr 1.0 the bias should be [0.667, -0.333, -0.333], one plain step of lr times the "
              f"gradient of the mean cross-entropy (not clipped, not rescaled), got {[round(b, 3) for b in _bias]}")
          """),
    md("""
    ## Training both on the same small data, with your step

    `abstractor.train_abstractor` holds back 10 % of the expert *episodes* for validation (no
    scene of a validation episode is trained on), draws batches of 32, calls the training step
    on each (here: yours, with Adam at lr 1e-3) and keeps the weights of the best validation
    loss. `pool_fn=group_pool` puts your exercise-1 pooling into the heightmap encoder of both
    abstractors, so the accuracies below are those of a network that pools with your code (a
    pooling that mixes the fields, or keeps the wrong channels, shows as a worse or a
    non-invariant abstractor). The paper trains 12,000 steps on 500 samples per class for HB2; here 600 steps on 100
    episodes show the difference (30 steps in quick mode, which only shows that it runs).

    The cell prints its own time per abstractor; on the course's 2-core machines, one torch
    thread, each of the two takes one to a few minutes in full mode (the book's copy of this
    lesson prints the times of its last run), and far longer on a loaded machine.
    """),
    code("""
    steps = quick.pick(full=600, quick=30)
    results = {}
    for name, invariant in (("invariant", True), ("CNN", False)):
        t = time.perf_counter()
        model, report = abstractor.train_abstractor(TASK, invariant=invariant, data=data, test_data=held_out,
                                                    steps=steps, seed=0, progress=False,
                                                    training_step=supervised_step, pool_fn=group_pool)
        results[name] = (model, report)
        print(f"{name:9s}: val {report['val']['accuracy']:.3f}, held-out {report['test']['accuracy']:.3f} "
              f"(best step {report['best_step']}, {time.perf_counter() - t:.0f} s)")
    """),
    md("Your step at work: the training loss it returned and the validation accuracy, every few steps:"),
    code("""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3))
    for name, (model, report) in results.items():
        steps_seen = [h["step"] for h in report["history"]]
        axes[0].plot(steps_seen, [h["train_loss"] for h in report["history"]], marker="o", label=name)
        axes[1].plot(steps_seen, [h["val_accuracy"] for h in report["history"]], marker="o", label=name)
    axes[0].set(xlabel="step", ylabel="training loss (your supervised_step)")
    axes[1].set(xlabel="step", ylabel="validation accuracy", ylim=(0, 1.02))
    axes[1].legend()
    fig.tight_layout()
    """),
    md("""
    What to look for in full mode (600 steps; the book's copy of this lesson shows the numbers of
    its last run, printed by the cells above and below, not typed here): both abstractors fit the
    100 episodes on validation, the CNN twin is a little worse on held-out scenes it has not
    seen, and turned by D4 (below) the invariant one keeps its accuracy for all 8 elements while
    the twin's moves from element to element. The comparison at a quarter of the paper's data at
    the end of this notebook is the recorded one. In quick mode 30 steps are too few for either
    to learn; the numbers then only show that the pipeline runs.
    """),
    md("Rows are the true abstract states, columns the predictions (numbers: counts, colour: row fraction):"),
    code("""
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, (name, (model, report)) in zip(axes, results.items()):
        abstractor.plot_confusion(np.array(report["test"]["confusion"]), ax=ax,
                                  title=f"{name}: held-out {report['test']['accuracy']:.1%}")
    fig.tight_layout()
    """),
    md("""
    ## Turned scenes

    The real test of invariance: the held-out scenes turned by a quarter turn. The CNN has only
    seen the scenes the expert happened to produce (random yaws, but not *these* images); the
    invariant abstractor gives exactly the same answer as for the unturned scene.
    """),
    code("""
    hm_test = torch.from_numpy(held_out["heightmaps"].astype(np.float32))
    for name, (model, report) in results.items():
        accs = [float((model.predict(d4_transform_image(hm_test, g), held_out["in_hands"].astype(np.float32),
                                     outlier_threshold=None) == held_out["labels"]).mean()) for g in range(8)]
        print(f"{name:9s}: held-out accuracy per D4 element", " ".join(f"{a:.3f}" for a in accs))
    """),
    md("""
    ## Scenes that are no class: outliers

    The expert only shows tidy scenes. A toppled house or a block at the edge is none of them,
    and a classifier still has to answer. `predict` maps a scene whose largest class probability
    is below `outlier_threshold` (default 0.5, no clear majority) to the **furthest** class 2N − 2,
    "nothing built", so an unrecognised scene never counts as progress. Here with the full-size
    HB2 abstractor the course ships (`results/abstractors/HB2_cpu_invariant.pt`, trained by
    `leo abstractor train`):
    """),
    code("""
    import json, pathlib, leo_tutorial
    results_dir = pathlib.Path(leo_tutorial.__file__).resolve().parents[1] / "results" / "abstractors"
    model = abstractor.load_abstractor(results_dir / "HB2_cpu_invariant.pt", task="HB2", preset="cpu")
    torch.manual_seed(0)
    odd = torch.rand(3, 1, 64, 64) * 0.1          # noise: nothing like a block scene
    proba = model.predict_proba(odd, torch.zeros(3, 1, 12, 12))
    print("max probabilities:", proba.max(axis=1).round(2))
    print("argmax:", model.predict(odd, torch.zeros(3, 1, 12, 12), outlier_threshold=None),
          "| with outliers:", model.predict(odd, torch.zeros(3, 1, 12, 12)), f"(2N - 2 = {model.outlier_class})")
    """),
    md("""
    Look at the probabilities before trusting this: a *trained* network can be confidently wrong
    on noise it has never seen (compare the largest probabilities printed above with the
    threshold 0.5). Thresholding the softmax is the simplest outlier detector, not a reliable one; the
    paper lists proper outlier handling as future work.

    ## The full-size abstractors

    `leo abstractor train --task T` trains with the paper's samples per class (250 BS/HB1, 500
    HB2/HB3, 1000 HB4) and writes `results/abstractors/<T>_cpu_invariant.pt`; the later notebooks
    load them with `abstractor.load_abstractor(path, task=T, preset="cpu")`, which refuses a
    checkpoint of another task or preset. Their measured accuracies:
    """),
    code("""
    for path in sorted(results_dir.glob("*_cpu_invariant.json")):
        r = json.loads(path.read_text())
        print(f"{r['task']:4s} held-out {r.get('held_out_accuracy', float('nan')):.4f}  "
              f"worst class {min(r.get('held_out_per_class', [float('nan')])):.4f}  "
              f"({r['steps']} steps, best {r['best_step']}, {r['train_seconds']:.0f} s)")
    """),
    md("""
    And the comparison at a quarter of the paper's data (`results/abstractors/compare_*.json`: both
    nets on the same episodes, same seed, same steps, the same held-out set):
    """),
    code("""
    for path in sorted(results_dir.glob("compare_*_invariant.json")):
        for kind in ("invariant", "cnn"):
            other = path.with_name(path.name.replace("_invariant", f"_{kind}"))
            if not other.exists():
                continue
            r = json.loads(other.read_text())
            n = (r["n_train"] + r["n_val"]) // len(r["val_per_class"])
            print(f"{r['task']:4s} {n:4d} samples/class {kind:9s} held-out {r['held_out_accuracy']:.4f}  "
                  f"worst class {min(r['held_out_per_class']):.3f}")
    """),
    md("""
    ## Questions

    1. Group pooling takes the *max* over a field's 8 channels. Would the mean keep the features
       invariant as well? What would you lose without the global max over space at the end?
    2. Your step returns the loss *before* the optimiser step. Why is that the number to log, and
       why does `train_abstractor` choose its weights by the validation loss rather than by it?
    3. The invariant abstractor is exactly right on turned scenes, yet notebook 09 finds it wrong
       on many states the agent visits. Which states does the expert's data never show, and what
       can the outlier threshold do (or fail to do) about them?

    Next: **05 · ASR Q-networks**, where C(s) decides which goals the agent reached.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/04_state_abstractor.ipynb")
