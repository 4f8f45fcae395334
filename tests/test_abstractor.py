"""Tests of the state abstractor C(s): D4 invariance (and the CNN twin lacking it), a tiny
training run that learns, checkpoints and their task/preset guards (a committed one from
results/ included), outliers, bad input.

Models are small (few fields); one tiny HB2 dataset (expert episodes at 64 px) is shared."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from leo_tutorial import abstractor as ab
from leo_tutorial.abstractor import (
    StateAbstractor,
    build_abstractor,
    class_dataset,
    confusion_matrix,
    load_abstractor,
    load_dataset,
    per_class_accuracy,
    plot_confusion,
    save_abstractor,
    split_by_episode,
    train_abstractor,
)
from leo_tutorial.networks import d4_transform_image

TINY = {"heightmap": (1, 2, 2, 4, 4), "in_hand": (4, 8, 8), "fc": (32, 32)}
REPO = Path(__file__).resolve().parents[1]


def scenes(batch=4, size=64, hand=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    hm = torch.rand(batch, 1, size, size, generator=g) * 0.12
    return hm, torch.rand(batch, 1, hand, hand, generator=g) * 0.06


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: on a busy 2-core machine two threads per process oversubscribe."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def hb2_data(tmp_path_factory):
    return class_dataset("HB2", 40, seed=3, heightmap_size=64, in_hand_size=12,
                         cache_dir=tmp_path_factory.mktemp("data"), progress=False)


@pytest.mark.parametrize("size,hand", [(64, 12), (128, 24)])
def test_invariant_abstractor_is_d4_invariant(size, hand):
    torch.manual_seed(0)
    model = StateAbstractor(5, size, hand, invariant=True, widths=TINY).eval()
    hm, ih = scenes(3, size, hand)
    with torch.no_grad():
        ref = model(hm, ih)
        for g in range(8):
            out = model(d4_transform_image(hm, g), ih)
            assert torch.allclose(out, ref, atol=1e-5, rtol=1e-4), f"logits change under D4 element {g}"
    p0 = model.predict_proba(hm, ih)
    for g in range(8):
        np.testing.assert_allclose(model.predict_proba(d4_transform_image(hm, g).numpy(), ih.numpy()), p0, atol=1e-6)


def test_cnn_twin_is_not_invariant():
    torch.manual_seed(0)
    inv = StateAbstractor(5, 64, 12, invariant=True, widths=TINY).eval()
    cnn = StateAbstractor(5, 64, 12, invariant=False, widths=TINY).eval()
    hm, ih = scenes(3)
    diff = {}
    with torch.no_grad():
        for name, model in (("inv", inv), ("cnn", cnn)):
            ref = model(hm, ih)
            spread = (model(scenes(3, seed=1)[0], ih) - ref).abs().max()
            diff[name] = max(float((model(d4_transform_image(hm, g), ih) - ref).abs().max() / spread)
                             for g in range(1, 8))
    assert diff["inv"] < 1e-4
    assert diff["cnn"] > 0.05, f"the CNN twin should change its logits under D4, relative change {diff['cnn']}"
    # similar cost: same channel counts (the CNN has more free parameters per channel)
    assert [c.conv.out_type.size for c in inv.heightmap_encoder.convs] == \
           [c.out_channels for c in cnn.heightmap_encoder.convs]


def test_in_hand_branch_sees_the_in_hand_image():
    torch.manual_seed(0)
    model = StateAbstractor(5, 64, 12, widths=TINY).eval()
    hm, ih = scenes(2)
    with torch.no_grad():
        assert not torch.allclose(model(hm, ih), model(hm, torch.zeros_like(ih)))


def test_same_seed_same_network():
    a, b = build_abstractor("HB2", seed=7, widths=TINY), build_abstractor("HB2", seed=7, widths=TINY)
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), k


def test_tiny_training_learns_and_checkpoints(hb2_data, tmp_path):
    out = tmp_path / "hb2.pt"
    model, report = train_abstractor("HB2", data=hb2_data, steps=120, seed=0, out=out, progress=False,
                                     widths=TINY, val_fraction=0.25, eval_every=30, test_data=hb2_data)
    chance = 1 / 5
    assert report["val"]["accuracy"] > 2.5 * chance, report["val"]
    assert report["n_train"] + report["n_val"] == len(hb2_data["labels"])
    assert report["best_step"] in [h["step"] for h in report["history"]]
    assert np.array(report["val"]["confusion"]).sum() == report["n_val"]
    json.dumps({k: v for k, v in report.items()})  # JSON-able
    # the checkpoint holds the best weights and the metadata
    loaded = load_abstractor(out, task="HB2", preset="cpu")
    assert loaded.meta["task"] == "HB2" and loaded.meta["preset"] == "cpu" and loaded.meta["invariant"]
    assert loaded.meta["n_classes"] == 5 and loaded.meta["heightmap_size"] == 64
    assert abs(loaded.meta["val_accuracy"] - report["val"]["accuracy"]) < 1e-9
    hm, ih = hb2_data["heightmaps"][:16].astype(np.float32), hb2_data["in_hands"][:16].astype(np.float32)
    np.testing.assert_allclose(loaded.predict_proba(hm, ih), model.predict_proba(hm, ih), atol=1e-6)
    pred = loaded.predict(hm, ih)
    assert pred.shape == (16,) and pred.dtype == np.int64
    with pytest.raises(ValueError, match="HB2.*HB4|HB4.*HB2"):
        load_abstractor(out, task="HB4")
    with pytest.raises(ValueError, match="cpu.*paper|paper.*cpu"):
        load_abstractor(out, preset="paper")
    with pytest.raises(FileNotFoundError):
        load_abstractor(tmp_path / "nope.pt")


def test_a_committed_abstractor_still_loads_and_predicts(hb2_data):
    """results/abstractors/ holds checkpoints written before the abstractor became a package: they
    load through the public API, with their guards, and label fresh expert scenes of their task."""
    model = load_abstractor(REPO / "results" / "abstractors" / "HB2_cpu_invariant.pt", task="HB2", preset="cpu")
    assert isinstance(model, StateAbstractor) and not model.training
    assert (model.n_classes, model.heightmap_size, model.in_hand_size, model.invariant) == (5, 64, 12, True)
    assert model.meta["task"] == "HB2" and model.widths == {k: tuple(v) for k, v in ab.ABSTRACTOR_WIDTHS["cpu"].items()}
    hm, ih = hb2_data["heightmaps"].astype(np.float32), hb2_data["in_hands"].astype(np.float32)
    pred = model.predict(hm, ih)
    assert pred.shape == (len(hb2_data["labels"]),) and pred.dtype == np.int64
    assert (pred == hb2_data["labels"]).mean() >= 0.95, "a committed abstractor no longer labels its task's scenes"
    assert ab.evaluate(model, hb2_data)["accuracy"] == (model.predict(hm, ih, outlier_threshold=None)
                                                        == hb2_data["labels"]).mean()
    with pytest.raises(ValueError, match="HB2.*HB4|HB4.*HB2"):
        load_abstractor(REPO / "results" / "abstractors" / "HB2_cpu_invariant.pt", task="HB4")


def test_train_abstractor_is_prepared_data_then_fit(hb2_data):
    """train_abstractor(...) = fit_abstractor(prepare_training_data(...), ...): the same network and report."""
    kwargs = dict(steps=3, seed=2, eval_every=1, progress=False)
    model, report = train_abstractor("HB2", data=hb2_data, val_fraction=0.25, test_data=hb2_data, widths=TINY,
                                     **kwargs)
    prepared = ab.prepare_training_data("HB2", data=hb2_data, val_fraction=0.25, seed=2, test_data=hb2_data,
                                        progress=False)
    assert isinstance(prepared, ab.TrainingData) and prepared.task == "HB2" and prepared.preset == "cpu"
    assert len(prepared.train["labels"]) + len(prepared.val["labels"]) == len(hb2_data["labels"])
    again, same = ab.fit_abstractor(prepared, widths=TINY, **kwargs)
    timings = ("seconds", "data_seconds", "train_seconds")
    assert {k: v for k, v in same.items() if k not in timings} == {k: v for k, v in report.items() if k not in timings}
    for (k, x), (_, y) in zip(model.state_dict().items(), again.state_dict().items()):
        assert torch.equal(x, y), k


def test_save_is_atomic_and_round_trips(tmp_path):
    model = build_abstractor("BS", widths=TINY).eval()
    path = save_abstractor(model, tmp_path / "bs.pt", task="BS", preset="cpu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bs.pt"]  # no temp file left
    hm, ih = scenes(2)
    np.testing.assert_allclose(load_abstractor(path).predict_proba(hm, ih), model.predict_proba(hm, ih), atol=1e-6)


def test_outliers_map_to_the_furthest_class():
    model = build_abstractor("HB1", widths=TINY)  # 7 classes
    last = model.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()  # uniform: max probability 1/7 < 0.5
    hm, ih = scenes(3)
    assert model.predict(hm, ih).tolist() == [6, 6, 6]
    assert model.outlier_class == 6
    assert model.predict(hm, ih, outlier_threshold=None).tolist() == [0, 0, 0]
    with torch.no_grad():
        last.bias[2] = 10.0  # confident class 2
    assert model.predict(hm, ih).tolist() == [2, 2, 2]
    assert model.predict(hm, ih, outlier_threshold=1.0).tolist() == [6, 6, 6]
    with pytest.raises(ValueError, match="outlier_threshold"):
        model.predict(hm, ih, outlier_threshold=2.0)


def test_bad_input():
    model = build_abstractor("HB2", widths=TINY)
    hm, ih = scenes(2)
    with pytest.raises(ValueError, match="batch axis"):
        model.predict(hm[0], ih[0])
    with pytest.raises(ValueError, match="64"):
        model.predict(torch.zeros(2, 1, 32, 32), ih)
    with pytest.raises(TypeError, match="floating"):
        model.predict(torch.zeros(2, 1, 64, 64, dtype=torch.int64), ih)
    with pytest.raises(TypeError, match="numpy"):
        model.predict(hm.tolist(), ih)
    with pytest.raises(ValueError, match="batch"):
        model.predict(hm, ih[:1])
    with pytest.raises(ValueError, match="divisible by 32"):
        StateAbstractor(5, 90, 12)
    with pytest.raises(ValueError, match="n_classes"):
        StateAbstractor(1, 64, 12)
    with pytest.raises(ValueError, match="unknown keys"):
        StateAbstractor(5, 64, 12, widths={"heightmp": (1, 1, 1, 1, 1)})
    with pytest.raises(ValueError, match="exactly 5"):
        StateAbstractor(5, 64, 12, widths={"heightmap": (1, 2)})
    with pytest.raises(ValueError, match="unknown task"):
        build_abstractor("HB9")
    with pytest.raises(ValueError, match="unknown preset"):
        build_abstractor("HB2", preset="gpu")


def test_dataset_helpers(hb2_data):
    with pytest.raises(ValueError, match="another task"):
        load_dataset(hb2_data, n_classes=3)
    with pytest.raises(ValueError, match="lacks"):
        load_dataset({"labels": np.zeros(3)}, 5)
    no_ep = {k: v for k, v in hb2_data.items() if k != "episode"}
    assert np.array_equal(load_dataset(no_ep, 5)["episode"], hb2_data["episode"])
    train, val = split_by_episode(load_dataset(hb2_data, 5), 0.25, seed=0)
    assert not set(train["episode"]) & set(val["episode"])
    assert len(np.unique(val["episode"])) == 10
    with pytest.raises(ValueError, match="val_fraction"):
        split_by_episode(train, 1.5)
    with pytest.raises(ValueError, match="another preset|px"):
        train_abstractor("HB2", preset="paper", data=hb2_data, steps=1, progress=False, widths=TINY)


def test_confusion_matrix_and_plot():
    m = confusion_matrix([0, 0, 1, 2, 2], [0, 1, 1, 2, 0], 4)
    assert m.tolist() == [[1, 1, 0, 0], [0, 1, 0, 0], [1, 0, 1, 0], [0, 0, 0, 0]]
    acc = per_class_accuracy(m)
    assert acc[:3].tolist() == [0.5, 1.0, 0.5] and np.isnan(acc[3])
    assert plot_confusion(m, title="t") is not None
    with pytest.raises(ValueError):
        confusion_matrix([0, 5], [0, 1], 3)
    with pytest.raises(ValueError, match="square"):
        plot_confusion(np.zeros((2, 3)))


def test_paper_samples_per_class():
    assert ab.PAPER_SAMPLES_PER_CLASS == {"BS": 250, "HB1": 250, "HB2": 500, "HB3": 500, "HB4": 1000}


def test_cli_trains_and_prints_json(tmp_path, monkeypatch, capsys):
    from leo_tutorial.cli import main

    monkeypatch.chdir(tmp_path)  # the data cache data/abstractor/ lands here
    out = tmp_path / "ckpt.pt"
    rc = main(["abstractor", "train", "--task", "HB2", "--samples-per-class", "4", "--steps", "3",
               "--held-out", "2", "--out", str(out), "--report", str(tmp_path / "r.json"), "--no-progress"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["checkpoint"] == str(out) and out.exists()
    assert len(printed["held_out_per_class"]) == 5 and printed["held_out_n"] == 10
    assert printed["command"].startswith("leo ") and "best_step" in printed
    assert "history" in json.loads((tmp_path / "r.json").read_text())
    assert sorted(p.name for p in (tmp_path / "data" / "abstractor").iterdir()) == [
        "HB2_hm64_ih12_n2_seed10000.npz", "HB2_hm64_ih12_n4_seed0.npz"]
    assert main(["abstractor", "train", "--task", "HB9", "--steps", "1"]) == 2


def test_cli_fits_an_outlier_detector_for_a_committed_abstractor(tmp_path, monkeypatch, capsys):
    """``leo abstractor fit-detector``: fitted on expert states, calibrated on held-out ones (about
    1 - quantile of them flagged), written where ``load_detector`` and training read it; a missing
    detector's error names this command, and bad arguments are refused with the fix."""
    from leo_tutorial.abstractor import load_abstractor
    from leo_tutorial.abstractor.detector import load_detector
    from leo_tutorial.cli import main

    monkeypatch.chdir(tmp_path)  # the data cache lands here
    abstractor = REPO / "results" / "abstractors" / "BS_cpu_invariant.pt"
    out = tmp_path / "bs_ood.npz"
    rc = main(["abstractor", "fit-detector", "--task", "BS", "--abstractor", str(abstractor), "--samples-per-class",
               "6", "--held-out", "20", "--quantile", "0.9", "--out", str(out), "--report", str(tmp_path / "d.json"),
               "--no-progress"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["detector"] == str(out) and printed["command"].startswith("leo abstractor fit-detector --task BS")
    n_classes = load_abstractor(abstractor).n_classes  # BS: 7 abstract states
    assert printed["fit_scenes"] == 6 * n_classes and printed["calibration_scenes"] == 20 * n_classes
    assert 0.0 < printed["calibration_flagged_rate"] <= 0.2  # 1 - quantile of held-out expert states
    detector = load_detector(out)
    assert detector.threshold == pytest.approx(printed["threshold"]) and detector.quantile == 0.9
    assert json.loads((tmp_path / "d.json").read_text())["threshold"] == printed["threshold"]
    with pytest.raises(FileNotFoundError, match="leo abstractor fit-detector"):
        load_detector(tmp_path / "missing.npz")
    assert main(["abstractor", "fit-detector", "--task", "BS", "--abstractor", str(abstractor)]) == 2  # no --out
    assert "--out D.npz" in capsys.readouterr().err
    assert main(["abstractor", "fit-detector", "--task", "HB4", "--abstractor", str(abstractor),
                 "--out", str(out)]) == 2  # a BS abstractor for HB4
    assert "trained for task 'BS'" in capsys.readouterr().err


def test_near_miss_scenes_are_seeded_labelled_and_train(tmp_path):
    """Near misses (a course extension, not in the paper): the expert's action with a small
    error, labelled by the task's checks; same seed, same scenes; some miss the expert's label;
    ``train_abstractor(near_miss=n)`` adds them to its data and scores a held-out set of them."""
    from leo_tutorial.abstractor.scenes import near_miss_scenes

    a = near_miss_scenes("HB2", 4, seed=7)
    b = near_miss_scenes("HB2", 4, seed=7)
    assert a["heightmaps"].shape[1:] == (1, 64, 64) and a["in_hands"].shape[1:] == (1, 12, 12)
    assert len(a["labels"]) >= 4 and all(np.array_equal(a[k], b[k]) for k in a)
    assert set(np.unique(a["episode"])) <= set(range(4)) and a["labels"].max() <= 4
    c = near_miss_scenes("HB2", 4, seed=8)
    assert not np.array_equal(a["heightmaps"][:1], c["heightmaps"][:1])
    many = near_miss_scenes("HB2", 12, seed=1, max_offset_px=6)
    assert (many["labels"] != many["expert_state"]).any(), "no near miss ever missed: the errors are too small"
    with pytest.raises(ValueError, match="max_offset_px=0 and max_rotation_steps=0"):
        near_miss_scenes("HB2", 1, max_offset_px=0, max_rotation_steps=0)
    with pytest.raises(ValueError, match="episodes=0"):
        near_miss_scenes("HB2", 0)

    data = class_dataset("HB2", 6, seed=3, heightmap_size=64, in_hand_size=12, cache_dir=tmp_path, progress=False)
    _, report = train_abstractor("HB2", data=data, steps=2, widths=TINY, near_miss=3, test_data=2,
                                 progress=False, cache_dir=tmp_path)
    assert report["n_train"] + report["n_val"] > len(data["labels"])
    assert report["near_miss_episodes"] == 3 and report["test_near_miss"]["n"] >= 2
    _, both = train_abstractor("HB2", data=data, steps=2, widths=TINY, near_miss=3, perturbed=2, progress=False)
    assert both["n_train"] + both["n_val"] > report["n_train"] + report["n_val"] and both["perturbed_episodes"] == 2
    with pytest.raises(ValueError, match="near_miss=-1"):
        train_abstractor("HB2", data=data, steps=2, widths=TINY, near_miss=-1, progress=False)


def test_visited_states_join_the_training_data(hb2_data, tmp_path):
    """``train_abstractor(visited=[npz])`` (a course extension): the states a trained agent visited,
    labelled by the env's true abstract state (`leo visited`'s files), join the data
    and are counted in the report and the checkpoint; a wrong file is named in the error."""
    k = 30
    visited = tmp_path / "visited.npz"
    np.savez_compressed(visited, heightmaps=hb2_data["heightmaps"][:k].astype(np.float32),
                        in_hands=hb2_data["in_hands"][:k].astype(np.float32),
                        true_states=hb2_data["labels"][:k], agent_states=hb2_data["labels"][:k],
                        episode=np.arange(k) // 5, t=np.arange(k) % 5)
    out = tmp_path / "onpolicy.pt"
    _, plain = train_abstractor("HB2", data=hb2_data, steps=2, widths=TINY, progress=False)
    _, report = train_abstractor("HB2", data=hb2_data, steps=2, widths=TINY, progress=False, visited=[visited],
                                 out=out)
    assert report["n_train"] + report["n_val"] == plain["n_train"] + plain["n_val"] + k
    assert report["visited_states"] == k and report["visited_files"] == [str(visited)]
    assert load_abstractor(out).meta["visited_states"] == k
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        train_abstractor("HB2", data=hb2_data, steps=2, widths=TINY, progress=False, visited=[tmp_path / "nowhere.npz"])
    bad = tmp_path / "bad.npz"
    np.savez_compressed(bad, heightmaps=hb2_data["heightmaps"][:k], labels=hb2_data["labels"][:k])
    with pytest.raises(ValueError, match="bad.npz.*true_states"):
        train_abstractor("HB2", data=hb2_data, steps=2, widths=TINY, progress=False, visited=[bad])
    small = tmp_path / "small.npz"
    np.savez_compressed(small, heightmaps=np.zeros((2, 1, 32, 32)), in_hands=np.zeros((2, 1, 12, 12)),
                        true_states=np.zeros(2, int), episode=np.zeros(2, int))
    with pytest.raises(ValueError, match="32 px heightmaps"):
        train_abstractor("HB2", data=hb2_data, steps=2, widths=TINY, progress=False, visited=small)


def test_training_step_hook_runs_the_given_step_and_defaults_to_supervised_step(hb2_data):
    """train_abstractor(training_step=...) calls the given step on every batch (notebook 04's);
    the library's supervised_step given explicitly trains exactly like the default."""
    from leo_tutorial.abstractor import supervised_step

    calls = []

    def counting(model, optimizer, heightmaps, in_hands, labels):
        calls.append((tuple(heightmaps.shape), labels.dtype))
        return supervised_step(model, optimizer, heightmaps, in_hands, labels)

    runs = [train_abstractor("HB2", data=hb2_data, steps=3, widths=TINY, seed=0, progress=False, eval_every=1,
                             training_step=step)[1] for step in (None, counting)]
    assert [h["train_loss"] for h in runs[0]["history"]] == [h["train_loss"] for h in runs[1]["history"]]
    assert len(calls) == 3 and calls[0][1] == torch.int64 and calls[0][0][1:] == (1, 64, 64)
    with pytest.raises(TypeError, match="training_step must return the batch loss"):
        train_abstractor("HB2", data=hb2_data, steps=1, widths=TINY, progress=False,
                         training_step=lambda *args: None)
    with pytest.raises(TypeError, match="training_step="):
        train_abstractor("HB2", data=hb2_data, steps=1, widths=TINY, progress=False, training_step="step")


def test_wrong_stack_scenes_are_non_expert_by_construction_and_train(hb2_data, tmp_path):
    """Issue #21's expert-only outlier data: objects stacked in relations the expert never builds,
    from the expert's first scene, labelled "nothing built" with no task check. The construction's
    label must be what the task's own check says (``true_states``, kept only to measure this)."""
    from leo_tutorial.abstractor.scenes import expert_supports, wrong_stack_scenes

    assert expert_supports("HB4") == {("brick", "cube", True), ("cube", "brick", False), ("roof", "cube", False)}
    assert expert_supports("HB2") == {("roof", "cube", True)}
    assert expert_supports("BS") == {("cube", "cube", True), ("cube", "cube", False)}
    a = wrong_stack_scenes("HB4", 8, seed=5)
    assert len(a["labels"]) >= 6, "the constructed stacks rarely held: the scene maker is broken"
    assert (a["labels"] == 10).all() and np.array_equal(a["labels"], a["true_states"])
    assert a["heightmaps"].shape[1:] == (1, 64, 64) and a["holding"].sum() == 0
    assert (a["heightmaps"].reshape(len(a["labels"]), -1).max(axis=1) > 0.04).all()  # a stack stands in each
    b = wrong_stack_scenes("HB4", 8, seed=5)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="stacks_per_scene=0"):
        wrong_stack_scenes("HB4", 2, stacks_per_scene=0)

    data = class_dataset("HB2", 6, seed=3, heightmap_size=64, in_hand_size=12, cache_dir=tmp_path, progress=False)
    model, report = train_abstractor("HB2", data=data, steps=2, widths=TINY, wrong_stacks=4, progress=False,
                                     out=tmp_path / "ws.pt")
    assert report["n_train"] + report["n_val"] > len(data["labels"]) and report["wrong_stack_episodes"] == 4
    assert load_abstractor(tmp_path / "ws.pt").meta["wrong_stack_episodes"] == 4
    from leo_tutorial.training.runlog import off_path_kind

    assert off_path_kind(str(tmp_path / "ws.pt")) == "wrong-stack abstractor"
    with pytest.raises(ValueError, match="wrong_stacks=-1"):
        train_abstractor("HB2", data=data, steps=2, widths=TINY, wrong_stacks=-1, progress=False)


def test_label_report_and_energy_scores():
    """false progress = a label closer to the goal than the truth (not the outlier class);
    false reset = "nothing built" on a scene that is something else."""
    from leo_tutorial.abstractor.detector import energy_scores, label_report

    report = label_report(np.array([3, 2, 6, 6, 5]), np.array([3, 4, 4, 6, 1]), outlier_class=6)
    assert report == {"scenes": 5, "agreement": 0.4, "false_progress": 0.2, "false_reset": 0.2}
    with pytest.raises(ValueError, match="one entry per scene"):
        label_report(np.zeros(2), np.zeros(3), 6)
    logits = np.array([[10.0, 0.0, 0.0], [0.1, 0.0, 0.1]])
    energy = energy_scores(logits)
    assert energy.shape == (2,) and energy[0] < energy[1]  # confident scene: lower energy
    assert np.allclose(energy, -np.log(np.exp(logits).sum(axis=1)))
    with pytest.raises(ValueError, match="logits must be"):
        energy_scores(np.zeros(3))


def test_a_committee_may_mix_the_invariant_abstractor_and_its_cnn_twin(tmp_path):
    """Each committee member is loaded as the kind its checkpoint records; one checkpoint on its
    own still refuses the wrong kind."""
    from leo_tutorial.agent import make_abstract_state_source
    from leo_tutorial.agent.goals import CommitteeAbstractState

    inv, cnn = tmp_path / "inv.pt", tmp_path / "cnn.pt"
    save_abstractor(build_abstractor("HB2", "cpu", True, TINY, seed=0), inv, task="HB2", preset="cpu")
    save_abstractor(build_abstractor("HB2", "cpu", False, TINY, seed=1), cnn, task="HB2", preset="cpu")
    source = make_abstract_state_source("invariant", f"{inv},{cnn}", "HB2", "cpu")
    assert isinstance(source, CommitteeAbstractState)
    assert [m.kind for m in source.members] == ["invariant", "cnn"]
    hm, ih = scenes(3)
    labels = source(hm.numpy(), ih.numpy(), None)
    votes = [m.model.predict(hm.numpy(), ih.numpy()) for m in source.members]
    assert labels.tolist() == np.where(votes[0] == votes[1], votes[0], 4).tolist()
    with pytest.raises(ValueError, match="holds an cnn abstractor"):
        make_abstract_state_source("invariant", str(cnn), "HB2", "cpu")
