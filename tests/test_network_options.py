"""The network and optimiser options of the HB4 study: FiLM goal pathway, 3x3 heads, Q_theta
without the goal, weight decay, gradient clamping, the margin's normalisation; the imitation
probe's option parsing; the outlier detector."""
import dataclasses

import numpy as np
import pytest
import torch

from leo_tutorial.agent import make_agent
from leo_tutorial.networks import PICK, PLACE, QTheta, QXY, d4_transform_image, get_preset
from leo_tutorial.networks.blocks import FieldFiLM

N_CLASSES = 3


def goal_batch(batch, seed=0):
    generator = torch.Generator().manual_seed(seed)
    goal = torch.zeros(batch, 2 * N_CLASSES)
    goal[torch.arange(batch), torch.randint(0, N_CLASSES, (batch,), generator=generator)] = 1
    goal[torch.arange(batch), N_CLASSES + torch.randint(0, N_CLASSES, (batch,), generator=generator)] = 1
    return goal


def film_q_xy(head_kernel=3, equivariant=True):
    torch.manual_seed(0)
    net = QXY(widths=(2, 4, 4), n_classes=N_CLASSES, goal_conditioned=True, equivariant=equivariant,
              head_channels=4, condition_dim=8, goal_pathway="film", head_kernel=head_kernel)
    with torch.no_grad():  # FiLM starts as the identity; give it weights so the goal matters
        for film in net.goal_films:
            film.to_scale_shift.weight.normal_(0, 0.5)
            film.to_scale_shift.bias.normal_(0, 0.5)
    return net.eval()


def test_field_film_is_identity_at_start_and_acts_per_field():
    film = FieldFiLM(n_fields=2, group_order=8, condition_dim=3)
    x = torch.randn(2, 16, 5, 5)
    assert torch.equal(film(x, torch.randn(2, 3)), x)
    with torch.no_grad():
        film.to_scale_shift.bias.copy_(torch.tensor([1.0, 0.0, 0.5, -1.0]))  # gamma (2), beta (2)
    out = film(x, torch.zeros(2, 3))
    torch.testing.assert_close(out[:, :8], 2 * x[:, :8] + 0.5)
    torch.testing.assert_close(out[:, 8:], x[:, 8:] - 1.0)
    with pytest.raises(ValueError, match="2 fields x 8 channels"):
        film(torch.randn(2, 12, 5, 5), torch.zeros(2, 3))


@pytest.mark.parametrize("head_kernel", [1, 3])
def test_film_q_xy_is_d4_equivariant_and_goal_conditioned(head_kernel):
    net = film_q_xy(head_kernel)
    generator = torch.Generator().manual_seed(1)
    heightmap, in_hand = torch.rand(2, 1, 16, 16, generator=generator), torch.rand(2, 1, 8, 8, generator=generator)
    goal = goal_batch(2)
    with torch.no_grad():
        maps, features = net(heightmap, in_hand, goal)
        other_goal, other_features = net(heightmap, in_hand, goal.flip(0))
        worst = 0.0
        for g in range(1, 8):
            moved, moved_features = net(d4_transform_image(heightmap, g), in_hand, goal)
            expected = d4_transform_image(maps, g)
            worst = max(worst, float((moved - expected).abs().max() / expected.abs().max()))
            worst = max(worst, float((moved_features - features).abs().max()))
    assert worst < 1e-4
    assert not torch.allclose(other_goal[:, PICK], maps[:, PICK])  # the goal reaches both maps
    assert not torch.allclose(other_goal[:, PLACE], maps[:, PLACE])
    assert torch.equal(other_features, features)  # Q_theta's features are computed before the goal


def test_film_plain_twin_is_not_equivariant():
    net = film_q_xy(equivariant=False)
    heightmap, in_hand = torch.rand(1, 1, 16, 16), torch.rand(1, 1, 8, 8)
    with torch.no_grad():
        maps, _ = net(heightmap, in_hand, goal_batch(1))
        moved, _ = net(d4_transform_image(heightmap, 1), in_hand, goal_batch(1))
    assert float((moved - d4_transform_image(maps, 1)).abs().max()) > 1e-3


def test_q_xy_rejects_unknown_options():
    with pytest.raises(ValueError, match="goal_pathway='concat'"):
        QXY(widths=(2, 2), goal_pathway="concat")
    with pytest.raises(ValueError, match="head_kernel=5"):
        QXY(widths=(2, 2), head_kernel=5)


def test_q_theta_without_goal_input_ignores_the_goal():
    torch.manual_seed(0)
    net = QTheta(widths=(1, 2), n_rotations=4, xy_feature_dim=3, n_classes=N_CLASSES, goal_conditioned=True,
                 condition_dim=4, goal_input=False).eval()
    patch, in_hand, features = torch.rand(2, 1, 8, 8), torch.rand(2, 1, 8, 8), torch.rand(2, 3)
    with torch.no_grad():
        a = net(patch, in_hand, features, goal_batch(2))
        b = net(patch, in_hand, features, goal_batch(2).flip(0))
    assert torch.equal(a, b)
    assert not hasattr(net, "goal_encoder")


TINY = dataclasses.replace(get_preset("cpu"), name="tiny", heightmap_size=32, patch_size=8, in_hand_size=8,
                           torch_threads=1)


def expert_batch(agent, size=4):
    from leo_tutorial import planner

    episodes = planner.generate("HB1", 1, seed=5, progress=False, heightmap_size=32, in_hand_size=8)
    rows = agent.expert_transitions(episodes)
    batch = {k: v[:size] for k, v in rows.items()}
    batch["is_expert"] = np.array([True, True, False, False])[:size]
    return batch


def test_grad_clamp_bounds_every_gradient_element(monkeypatch):
    agent = make_agent("leo-sdqfd", "HB1", dataclasses.replace(TINY, grad_clamp=1e-6), demos=1)
    seen = []
    original = agent.learner.optimizer.step

    def step(*args, **kwargs):
        seen.extend(float(p.grad.abs().max()) for p in agent.learner.trainable if p.grad is not None)
        return original(*args, **kwargs)

    monkeypatch.setattr(agent.learner.optimizer, "step", step)
    agent.update(expert_batch(agent))
    assert seen and max(seen) <= 1e-6


def test_weight_decay_and_bad_options():
    agent = make_agent("leo-sdqfd", "HB1", dataclasses.replace(TINY, weight_decay=1e-5), demos=1)
    assert agent.learner.optimizer.param_groups[0]["weight_decay"] == 1e-5
    with pytest.raises(ValueError, match="margin_average='sum'"):
        make_agent("leo-sdqfd", "HB1", dataclasses.replace(TINY, margin_average="sum"), demos=1)
    with pytest.raises(ValueError, match="grad_clamp=0"):
        make_agent("leo-sdqfd", "HB1", dataclasses.replace(TINY, grad_clamp=0), demos=1)


def test_batch_margin_average_scales_by_the_expert_fraction():
    results = {}
    for average in ("expert", "batch"):
        torch.manual_seed(0)
        agent = make_agent("leo-sdqfd", "HB1", dataclasses.replace(TINY, margin_average=average), demos=1)
        results[average] = agent.update(expert_batch(agent))["margin_loss"]
    assert results["expert"] > 0
    assert results["batch"] == pytest.approx(results["expert"] * 2 / 4, rel=1e-5)  # 2 expert of 4


def test_probe_overrides_are_typed_and_checked():
    from leo_tutorial.probe import parse_overrides

    assert parse_overrides(["lr=3e-4", "goal_pathway=film", "q_xy_widths=4,8,8", "theta_goal=false",
                            "grad_clamp=none", "head_kernel=3"]) == {
        "lr": 3e-4, "goal_pathway": "film", "q_xy_widths": (4, 8, 8), "theta_goal": False, "grad_clamp": None,
        "head_kernel": 3}
    with pytest.raises(ValueError, match="'learning_rate'.*not a preset field"):
        parse_overrides(["learning_rate=1"])
    with pytest.raises(ValueError, match="'fast'.*lr"):
        parse_overrides(["lr=fast"])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_overrides(["lr"])


def test_mahalanobis_detector_flags_far_points_at_the_calibrated_rate():
    from leo_tutorial.abstractor.detector import MahalanobisDetector, agreement_report

    rng = np.random.default_rng(0)
    means = np.array([[0.0, 0.0], [10.0, 0.0]])
    labels = rng.integers(0, 2, 4000)
    features = means[labels] + rng.normal(size=(4000, 2))
    detector = MahalanobisDetector().fit(features[:2000], labels[:2000], n_classes=3)  # class 2 absent
    detector.calibrate(features[2000:3000], quantile=0.95)
    assert detector.is_outlier(features[3000:]).mean() == pytest.approx(0.05, abs=0.03)
    assert detector.is_outlier(np.array([[5.0, 8.0], [0.1, 0.1]])).tolist() == [True, False]
    report = agreement_report(np.array([0, 1, 2, 2]), np.array([0, 2, 2, 1]), np.array([False, True, False, False]),
                              outlier_class=2)
    assert report["agreement"] == 0.5 and report["flagged_rate"] == 0.25
    assert report["false_progress_rate"] == 0.0 and report["agreement_acted_on"] == 0.75
    with pytest.raises(ValueError, match="fit the detector first"):
        MahalanobisDetector().score(features)


def test_detector_round_trip_and_flagged_scenes_get_the_outlier_class(tmp_path):
    from leo_tutorial.abstractor import build_abstractor
    from leo_tutorial.agent.goals import LearnedAbstractState
    from leo_tutorial.abstractor.detector import MahalanobisDetector, load_detector, penultimate_features, save_detector

    torch.manual_seed(0)
    model = build_abstractor("HB1", "cpu").eval()
    rng = np.random.default_rng(0)
    heightmaps = (rng.random((40, 1, 64, 64)) * 0.03).astype(np.float32)
    in_hands = np.zeros((40, 1, 12, 12), np.float32)
    features = penultimate_features(model, heightmaps, in_hands)
    detector = MahalanobisDetector().fit(features, np.zeros(40, int), model.n_classes)
    detector.calibrate(features, 0.5)
    path = save_detector(detector, tmp_path / "ood.npz", task="HB1")
    loaded = load_detector(path)
    assert loaded.meta == {"task": "HB1"}
    np.testing.assert_array_equal(loaded.is_outlier(features), detector.is_outlier(features))
    source = LearnedAbstractState(model, "invariant", "x", detector=loaded)
    labels = source(heightmaps, in_hands, [{}] * 40)
    flagged = detector.is_outlier(features)
    assert 0 < flagged.sum() < 40
    assert (labels[flagged] == model.outlier_class).all()
    np.testing.assert_array_equal(labels[~flagged], model.predict(heightmaps, in_hands)[~flagged])
    with pytest.raises(FileNotFoundError, match="no outlier detector"):
        load_detector(tmp_path / "missing.npz")


def test_imitation_probe_runs_end_to_end_and_reports_every_goal():
    from leo_tutorial.probe import imitation_probe

    tiny = dataclasses.replace(get_preset("cpu-film"), name="tiny-film", heightmap_size=32, patch_size=8,
                               in_hand_size=8)
    result = imitation_probe("HB1", tiny, updates=2, demos=1, heldout=1, target_update=1, progress=False)
    held = result["heldout"]
    assert set(held["goal_success"]) == set(range(6))  # HB1: 6 goal steps in an expert episode
    for key in ("pixel_within_1px", "one_step_goal_success", "whole_episode_success"):
        assert 0.0 <= held[key] <= 1.0
    assert result["demos"] == 1 and result["updates"] == 2 and result["preset_fields"]["goal_pathway"] == "film"
    with pytest.raises(ValueError, match="updates=0"):
        imitation_probe("HB1", tiny, updates=0)


def test_evaluate_reports_abstractor_agreement_on_visited_states():
    from leo_tutorial.training.evaluate import evaluate

    agent = make_agent("leo-sdqfd", "HB1", TINY, demos=1)
    assert evaluate(agent, episodes=1, n_envs=1, max_steps=3)["abstractor_agreement"] == 1.0  # true labels
    agent.abstract_state = lambda heightmaps, in_hands, infos: np.zeros(len(infos), np.int64)  # "finished" always
    result = evaluate(agent, episodes=1, n_envs=1, max_steps=3)
    assert result["abstractor_agreement"] == 0.0  # a fresh HB1 scene is never finished
