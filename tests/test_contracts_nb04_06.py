"""Notebooks 04, 05 and 06: every stated contract checked, every wrong answer named (issue #22, part 2).

For each exercise (group_pool, supervised_step, dynamic_conv3x3, strict_margin_loss, asr_td_target):
the solution's code (read from the solution notebook) passes the student-facing check strictly and the
grader's hidden judge; each plausible wrong answer below -- one per stated contract, and per branch of
each rule -- fails the check with a message naming the mistake, and scores 0 with the judge, whose
reason names it too where the judge can see it. The judge is run as ``leo grade`` runs it: its
prelude and ``adapt`` on the kernel side, the values through the JSON codec, then ``verdict``.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from judging import JUDGES, Answer, verdicts
from leo_tutorial.checks import nb04, nb05, nb06
from leo_tutorial.networks import crop_patch
from solution_code import solution_function


def judged(key: str, fn, seed: int = 0) -> tuple[bool, str]:
    """(passed, reason) of the hidden judge ``key`` on ``fn``, run as the grader's probe runs it."""
    return verdicts(key, fn, seed)[:2]


def assert_caught(check, key, wrong, check_words, judge_words):
    result = check(wrong)
    assert not result.passed and not result.not_done, result.message
    assert check_words in result.message, result.message
    ok, why = judged(key, wrong)
    assert not ok, f"the judge passed a wrong answer ({check_words})"
    assert judge_words in why, why


# --------------------------------------------------------------------------- 04 · group pooling
POOL = "04_state_abstractor:check_group_pool"


group_pool = solution_function("04_state_abstractor", "group_pool")  # the solution cell's own code


def _fields(x, n):
    b, _, h, w = x.shape
    return x.reshape(b, n, 8, h, w)


WRONG_POOLS = {  # name -> (wrong group_pool, words of the check, words of the judge)
    "mean": (lambda x, n: _fields(x, n).mean(dim=2), "averaged", "averaged"),
    "min": (lambda x, n: _fields(x, n).amin(dim=2), "took the minimum", "minimum"),
    "sum": (lambda x, n: _fields(x, n).sum(dim=2), "summed", "summed"),
    "strided fields": (lambda x, n: x.reshape(x.shape[0], 8, n, *x.shape[2:]).amax(dim=1), "k, k + n",
                       "k, k + n"),
    "one channel per field": (lambda x, n: x[:, ::8], "one channel of each field", "one channel of each field"),
    "max over the fields": (lambda x, n: _fields(x, n).amax(dim=1), "max over the fields", "max over the fields"),
    "numpy array": (lambda x, n: group_pool(x, n).numpy(), "should return a torch.Tensor", "got ndarray"),
    "torch.max pair": (lambda x, n: _fields(x, n).max(dim=2), "(values, indices)", "(values, indices)"),
    "float64": (lambda x, n: group_pool(x, n).double(), "keeps x's dtype", "float32 fields should give float32"),
    "float32 always": (lambda x, n: group_pool(x, n).float(), "keeps x's dtype", "float64 fields should give float64"),
    "detached": (lambda x, n: group_pool(x, n).detach(), "not connected to x", "not connected to x"),
    "under no_grad": (lambda x, n: _no_grad(group_pool, x, n), "not connected to x", "not connected to x"),
    "abs().amax": (lambda x, n: _fields(x, n).abs().amax(dim=2), "largest absolute value", "largest absolute value"),
    "groups of n_fields channels": (lambda x, n: x.reshape(x.shape[0], 8, n, *x.shape[2:]).amax(dim=2),
                                    "groups of n_fields", "groups of n_fields"),
}


def _no_grad(fn, *args):
    with torch.no_grad():
        return fn(*args)


def test_group_pool_solution_passes_check_and_judge():
    assert nb04.check_group_pool(group_pool, strict=True)
    assert judged(POOL, group_pool) == (True, "")


@pytest.mark.parametrize("name", sorted(WRONG_POOLS))
def test_group_pool_wrong_answers_are_named(name):
    assert_caught(nb04.check_group_pool, POOL, *WRONG_POOLS[name])


# --------------------------------------------------------------------------- 04 · the training step
STEP = "04_state_abstractor:check_supervised_step"


supervised_step = solution_function("04_state_abstractor", "supervised_step")  # the solution cell's own code


def _step(kind):
    """supervised_step with one mistake."""
    def step(model, optimizer, heightmaps, in_hands, labels):
        if kind != "no_train":
            model.train()
        if kind == "in_place":
            heightmaps.mul_(0.5)
        if kind == "rescaled_in_place":
            heightmaps /= heightmaps.max()
        if kind == "rescaled":
            heightmaps = heightmaps / heightmaps.max()
        logits = model(heightmaps, in_hands)
        logits = logits.softmax(dim=1) if kind == "double_softmax" else logits
        target = (labels + 1) % logits.shape[1] if kind == "off_by_one" else labels
        loss = (F.nll_loss(logits, target) if kind == "nll"
                else F.cross_entropy(logits, target, reduction="sum" if kind == "sum" else "mean"))
        loss = -loss if kind == "wrong_sign" else loss
        if kind != "no_zero_grad":
            optimizer.zero_grad()
        loss.backward()
        if kind == "zero_between":
            optimizer.zero_grad()
        if kind == "clipped":
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        if kind == "loss_after":
            with torch.no_grad():
                return float(F.cross_entropy(model(heightmaps, in_hands), labels))
        if kind == "tensor":
            return loss.detach()
        if kind == "numpy_float32":
            return np.float32(loss.detach())
        return -float(loss.detach()) if kind == "wrong_sign" else float(loss.detach())

    return step


def _step_item(model, optimizer, heightmaps, in_hands, labels):
    """supervised_step written another way: a loss module, zero_grad(set_to_none=True), .item()."""
    model.train()
    optimizer.zero_grad(set_to_none=True)
    loss = torch.nn.CrossEntropyLoss()(model(heightmaps, in_hands), labels)
    loss.backward()
    optimizer.step()
    return loss.item()


WRONG_STEPS = {
    "no_train": ("call model.train() first", "call model.train() first"),
    "in_place": ("changed heightmaps in place", "changed heightmaps in place"),
    "no_zero_grad": ("optimizer.zero_grad() before", "previous step's gradients"),
    "zero_between": ("did not change", "did not change"),
    "wrong_sign": ("moved uphill", "moved uphill"),
    "nll": ("F.nll_loss expects log-probabilities", "F.nll_loss expects log-probabilities"),
    "double_softmax": ("softmax before F.cross_entropy", "softmax before F.cross_entropy"),
    "sum": ("you summed", "you summed"),
    "off_by_one": ("shifted by one", "shifted by one"),
    "loss_after": ("you returned the loss after it", "loss after the step"),
    "tensor": ("the returned loss should be a float, a Python float: you returned a 0-d torch.Tensor",
               "the returned loss should be a float, a Python float"),
    "numpy_float32": ("the returned loss should be a float, a Python float: you returned a numpy.float32",
                      "the returned loss should be a float, a Python float: you returned a numpy.float32"),
    "clipped": ("do not clip or rescale the gradients", "do not clip or rescale the gradients"),
    "rescaled": ("you rescaled the heightmaps", "you rescaled the heightmaps"),
    "rescaled_in_place": ("changed heightmaps in place", "changed heightmaps in place"),
}


def test_supervised_step_solution_passes_check_and_judge():
    assert nb04.check_supervised_step(supervised_step, strict=True)
    assert judged(STEP, supervised_step) == (True, "")


@pytest.mark.parametrize("kind", sorted(WRONG_STEPS))
def test_supervised_step_wrong_answers_are_named(kind):
    assert_caught(nb04.check_supervised_step, STEP, _step(kind), *WRONG_STEPS[kind])


# --------------------------------------------------------------------------- 05 · the dynamic filter
CONV = "05_asr_q_networks:check_dynamic_conv3x3"


dynamic_conv3x3 = solution_function("05_asr_q_networks", "dynamic_conv3x3")  # the solution cell's own code


def _conv(x, w, padding=1):
    b, c_in, h, width = x.shape
    out = F.conv2d(x.reshape(1, b * c_in, h, width), w.reshape(-1, c_in, 3, 3).to(x.dtype), padding=padding, groups=b)
    return out.reshape(b, w.shape[1], *out.shape[2:])


def _d4_mean(w):
    turns = [torch.rot90(w, k, dims=(-2, -1)) for k in range(4)]
    return torch.stack(turns + [t.flip(-1) for t in turns]).mean(dim=0)


def _symmetrise_in_place(x, w):
    w.copy_(_d4_mean(w))
    return _conv(x, w)


def _relu_features_in_place(x, w):
    out = dynamic_conv3x3(x, w)
    x.relu_()  # right values, but the features are changed for whoever uses them next
    return out


WRONG_CONVS = {
    "not symmetrised": (lambda x, w: _conv(x, w), "not symmetrised", "not symmetrised"),
    "mirrored only": (lambda x, w: _conv(x, (w + w.flip(-1)) / 2), "a quarter turn does not turn it", "only mirrored"),
    "summed": (lambda x, w: _conv(x, torch.stack([_d4_mean(w)] * 8).sum(0)), "8 times too large",
               "8 times too large"),
    "no padding": (lambda x, w: _conv(x, _d4_mean(w), padding=0), "padding=1", "padding=1"),
    "channels swapped": (lambda x, w: _conv(x, _d4_mean(w).transpose(1, 2)), "axis 1 is the output channel",
                         "output and input channels swapped"),
    "filters in place": (_symmetrise_in_place, "changed its input filters in place", "changed the arguments"),
    "features in place": (_relu_features_in_place, "changed its input features in place", "changed the arguments"),
    "float32 always": (lambda x, w: dynamic_conv3x3(x, w).float(), "dtype of the features",
                       "float64 features should give float64"),
    "one bank for the batch": (lambda x, w: F.conv2d(x, _d4_mean(w)[0].to(x.dtype), padding=1), "its own filters",
                               "its own filters"),
    "numpy array": (lambda x, w: dynamic_conv3x3(x, w).detach().numpy(), "should return a torch.Tensor",
                    "got ndarray"),
    "through numpy": (lambda x, w: torch.from_numpy(dynamic_conv3x3(x, w).detach().numpy()),
                      "does not depend on the filters for autograd", "does not depend on the filters for autograd"),
    "filters detached": (lambda x, w: dynamic_conv3x3(x, w.detach()), "cut from the filters", "cut from the filters"),
    "features detached": (lambda x, w: dynamic_conv3x3(x.detach(), w), "cut from the features",
                          "cut from the features"),
}


def test_dynamic_conv3x3_solution_passes_check_and_judge():
    assert nb05.check_dynamic_conv3x3(dynamic_conv3x3, strict=True)
    assert judged(CONV, dynamic_conv3x3) == (True, "")


@pytest.mark.parametrize("name", sorted(WRONG_CONVS))
def test_dynamic_conv3x3_wrong_answers_are_named(name):
    assert_caught(nb05.check_dynamic_conv3x3, CONV, *WRONG_CONVS[name])


# --------------------------------------------------------------------------- 06 · the strict margin loss
MARGIN = "06_dqn_and_sdqfd:check_strict_margin_loss"


strict_margin_loss = solution_function("06_dqn_and_sdqfd", "strict_margin_loss")  # the solution cell's own code


def _margin(rule="right", margin_default=0.1, **options):
    """strict_margin_loss with one mistake: ``rule`` names which."""
    def loss(q_values, expert_index, margin=margin_default):
        index = expert_index.long()[:, None]
        margin = 0.1 if rule == "fixed_margin" else margin
        if rule == "in_place":
            q_values = q_values.add_(0.0 * margin + 1.0)
        expert = q_values[:, expert_index] if rule == "expert_columns" else q_values.gather(1, index)
        expert = expert.detach() if rule == "expert_detached" else expert
        excess = q_values + (0.0 if rule == "no_margin" else margin) - expert
        others = torch.ones_like(excess, dtype=torch.bool).scatter_(1, index, False)
        violates = {"ge": excess >= 0, "expert_counted": excess > 0}.get(rule, excess > 0)
        violates = violates if rule == "expert_counted" else violates & others
        violates = violates & (q_values != expert) if rule == "ties_excluded" else violates
        total = (excess * violates).sum(dim=1)
        count = {"sum": torch.ones_like(total), "all_a": torch.full_like(total, q_values.shape[1]),
                 "all_others": torch.full_like(total, q_values.shape[1] - 1)}.get(
            rule, violates.sum(dim=1).clamp(min=1))
        per_sample = torch.where(violates, excess, 0).amax(dim=1) if rule == "max" else total / count
        out = per_sample[violates.any(dim=1)].mean() if rule == "nonzero_samples" else per_sample.mean()
        return {"float": lambda: out.item(), "shape_1": lambda: out.reshape(1),
                "detached": lambda: torch.tensor(float(out))}.get(rule, lambda: out)()

    return loss


def _no_default(q_values, expert_index, margin):
    return strict_margin_loss(q_values, expert_index, margin)


WRONG_MARGINS = {  # name -> (wrong loss, words of the check, words of the judge)
    "expert counted": (_margin("expert_counted"), "must not count as a violator", "must not count as a violator"),
    "max (DQfD)": (_margin("max"), "the largest excess only", "the largest excess only"),
    "sum": (_margin("sum"), "the sum: divide by the number of violators", "summed the excesses"),
    "divided by A": (_margin("all_a"), "all A = 3 actions", "divided by all A actions"),
    "divided by A - 1": (_margin("all_others"), "A - 1 = 2 other actions", "A - 1"),
    "no margin": (_margin("no_margin"), "the margin l is part of each excess", "the margin l is part of the excess"),
    ">= instead of >": (_margin("ge"), "use >, not >=", "exactly l below"),
    "ties excluded": (_margin("ties_excluded"), "tied with the expert's value are violators",
                      "tied with the expert's value are violators"),
    "mean over samples with violators": (_margin("nonzero_samples"), "count as 0 in the batch mean",
                                         "count as 0 in the batch mean"),
    "python float": (_margin("float"), "returned a float; return a scalar torch tensor", "got float"),
    "shape (1,)": (_margin("shape_1"), "scalar (0-d) tensor", "scalar (0-d) tensor"),
    "q_values in place": (_margin("in_place"), "changed q_values (or expert_index) in place", "in place"),
    "no default margin": (_no_default, "give margin its default", "margin"),
    "default margin 0": (_margin(margin_default=0.0), "should use margin=0.1", "default to 0.1"),
    "expert value detached": (_margin("expert_detached"), "the gradient is not", "the gradient is not"),
    "detached": (_margin("detached"), "connected to q_values", "not connected to q_values"),
    "q[:, expert]": (_margin("expert_columns"), "q_values[:, expert_index] is a B x B table",
                     "q_values[:, expert_index] is a B x B table"),
    "margin ignored": (_margin("fixed_margin"), "ignores its margin argument", "ignores its margin argument"),
}


def test_strict_margin_loss_solution_passes_check_and_judge():
    assert nb06.check_strict_margin_loss(strict_margin_loss, strict=True)
    assert judged(MARGIN, strict_margin_loss) == (True, "")
    assert nb06.check_strict_margin_loss(_margin(), strict=True)  # the test's own builder, with no mistake


@pytest.mark.parametrize("name", sorted(WRONG_MARGINS))
def test_strict_margin_loss_wrong_answers_are_named(name):
    assert_caught(nb06.check_strict_margin_loss, MARGIN, *WRONG_MARGINS[name])


# --------------------------------------------------------------------------- 06 · the ASR TD target
TD = "06_dqn_and_sdqfd:check_asr_td_target"


asr_td_target = solution_function("06_dqn_and_sdqfd", "asr_td_target")  # the solution cell's own code


def _td(kind):
    """asr_td_target with one mistake (kind)."""
    def target(nets, batch, gamma, patch_size):
        xy, theta = (nets.q_xy, nets.q_theta) if kind == "online" else (nets.target_xy, nets.target_theta)
        goal = None if kind == "no_goal" else batch["next_goal"]
        heightmap, in_hand = batch["next_state"] if kind == "key_error" else batch["next_heightmap"], \
            batch["next_in_hand"]
        maps, features = (nets.target if kind == "attribute_error" else xy)(heightmap, in_hand, goal)
        holding = batch["next_holding"].long()
        holding = 1 - holding if kind == "other_map" else holding
        chosen = (maps[:, holding] if kind == "all_samples" else maps[torch.arange(len(holding)), holding]).flatten(1)
        flat, width = chosen.argmax(dim=1), maps.shape[-1]
        rows, cols = (flat % width, flat // width) if kind == "swapped_axes" else (flat // width, flat % width)
        pixels = torch.stack([rows, cols], 1).float() if kind == "float_pixels" else torch.stack([rows, cols], 1)
        values = theta(crop_patch(heightmap, pixels, patch_size), in_hand, features, goal)
        value = values.mean(dim=1) if kind == "mean_angles" else values.amax(dim=1)
        value = chosen.amax(dim=1) if kind == "xy_value" else value
        value = values.argmax(dim=1).float() if kind == "argmax_value" else value
        done = batch["done"]
        keep = 1.0 if kind == "no_done" else done if kind == "done_inverted" else 1.0 - done
        y = batch["reward"] + (-1.0 if kind == "wrong_sign" else 1.0) * (1.0 if kind == "no_gamma" else gamma) \
            * keep * value
        y = y * (1.0 - done) if kind == "reward_masked" else y
        if kind == "in_place":
            batch["reward"].clamp_(min=0.0)
        if kind == "added_key":
            batch["next_value"] = value
        if kind == "replaced":
            batch["done"] = batch["done"].clone()
        if kind == "removed":
            batch.pop("next_goal")
        return {"float64": lambda: y.double(), "column": lambda: y[:, None],
                "numpy": lambda: y.numpy()}.get(kind, lambda: y)()

    return target


WRONG_TARGETS = {  # kind -> (words of the check, words of the judge)
    "online": ("online networks", "online networks"),
    "other_map": ("other primitive's map", "other primitive's map"),
    "swapped_axes": ("row and column swapped", "row and column swapped"),
    "no_done": ("not bootstrapped", "not bootstrapped"),
    "done_inverted": ("other way round", "other way round"),
    "no_gamma": ("discounted", "discounted"),
    "wrong_sign": ("not subtracted", "not subtracted"),
    "mean_angles": ("not the mean", "not the mean"),
    "xy_value": ("not the largest value of the Q_xy'", "not the largest value of the Q_xy'"),
    "no_goal": ("next_goal", "next_goal"),
    "float64": ("float32", "targets should be torch.float32"),
    "column": ("shape (4,)", "one target per sample"),
    "numpy": ("should return a torch tensor; got ndarray", "got ndarray"),
    "in_place": ("changed batch['reward'] in place", "changed batch['reward']"),
    "added_key": ("added batch['next_value']", "changed batch['next_value']"),
    "replaced": ("replaced batch['done']", "changed batch['done']"),
    "removed": ("removed batch['next_goal']", "changed batch['next_goal']"),
    "key_error": ("looked up 'next_state'", "KeyError"),
    "attribute_error": ("the target networks are nets.target_xy", "AttributeError"),
    "float_pixels": ("crop_patch refused the pixels", "integer tensor"),
    "reward_masked": ("multiplies only the bootstrap term", "multiplies only the bootstrap term"),
    "argmax_value": ("you used an argmax's index (which angle)", "you used an argmax's index (which angle)"),
    "all_samples": ("maps[:, next_holding] takes, for every sample", "maps[:, next_holding] takes, for every sample"),
}


def test_asr_td_target_solution_passes_check_and_judge():
    assert nb06.check_asr_td_target(asr_td_target, strict=True)
    assert judged(TD, asr_td_target) == (True, "")
    assert nb06.check_asr_td_target(_td(None), strict=True)  # the test's own builder, with no mistake


@pytest.mark.parametrize("kind", sorted(WRONG_TARGETS))
def test_asr_td_target_wrong_answers_are_named(kind):
    assert_caught(nb06.check_asr_td_target, TD, _td(kind), *WRONG_TARGETS[kind])


def test_the_judges_name_mistakes_they_can_only_see_on_some_inputs():
    """The judges' references carry the wrong answers' values, so compare names them on any inputs."""
    judge = JUDGES[CONV]
    x, w = judge.draw(np.random.default_rng(1))[0]
    expected = judge.reference(x, w)
    got = _conv(torch.tensor(x), torch.tensor(w)).numpy()
    assert "not symmetrised" in judge.compare(got, expected)
    assert judge.compare(dynamic_conv3x3(torch.tensor(x), torch.tensor(w)).numpy(), copy.deepcopy(expected)) is None


ANSWERS = [
    *(Answer(f"group_pool: {name}", POOL, nb04.check_group_pool, fn, False) for name, (fn, _, _) in WRONG_POOLS.items()),
    *(Answer(f"supervised_step: {kind}", STEP, nb04.check_supervised_step, _step(kind), False) for kind in WRONG_STEPS),
    *(Answer(f"dynamic_conv3x3: {name}", CONV, nb05.check_dynamic_conv3x3, fn, False)
      for name, (fn, _, _) in WRONG_CONVS.items()),
    *(Answer(f"strict_margin_loss: {name}", MARGIN, nb06.check_strict_margin_loss, fn, False)
      for name, (fn, _, _) in WRONG_MARGINS.items()),
    *(Answer(f"asr_td_target: {kind}", TD, nb06.check_asr_td_target, _td(kind), False) for kind in WRONG_TARGETS),
    Answer("group_pool: the solution", POOL, nb04.check_group_pool, group_pool, True),
    Answer("supervised_step: the solution", STEP, nb04.check_supervised_step, supervised_step, True),
    Answer("dynamic_conv3x3: the solution", CONV, nb05.check_dynamic_conv3x3, dynamic_conv3x3, True),
    Answer("strict_margin_loss: the solution", MARGIN, nb06.check_strict_margin_loss, strict_margin_loss, True),
    Answer("strict_margin_loss: right answer 1", MARGIN, nb06.check_strict_margin_loss, _margin(), True),
    Answer("asr_td_target: the solution", TD, nb06.check_asr_td_target, asr_td_target, True),
    Answer("asr_td_target: right answer 1", TD, nb06.check_asr_td_target, _td(None), True),
    Answer("group_pool: right answer 1", POOL, nb04.check_group_pool,
           lambda x, n: x.view(x.shape[0], n, 8, *x.shape[2:]).max(dim=2).values, True),
    Answer("group_pool: right answer 2", POOL, nb04.check_group_pool,
           lambda x, n: torch.stack([x[:, 8 * k:8 * k + 8].amax(dim=1) for k in range(n)], dim=1), True),
    Answer("supervised_step: right answer 1", STEP, nb04.check_supervised_step, _step_item, True),
]
