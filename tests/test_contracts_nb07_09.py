"""Issue #22 part 2, notebooks 07, 08 and 09 (its exercise abstractor_agreement): every stated contract.

For every exercise, one plausible wrong answer per contract of the exercise's text (the Python type
of each result, the errors it promises, every branch of every rule), each a small function below:

* the student-facing check fails it with a message that names that mistake;
* the grader's hidden judge, run through its real probe in an IPython shell (as ``leo grade`` does,
  the values crossing the JSON codec), scores it 0, with the same words in its reason;
* the solution's code (read from the solution notebook) passes both.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from judging import Answer
from leo_tutorial.checks import nb07, nb08, nb09
from leo_tutorial.course.judge import grader_module
from solution_code import solution_function

REPO = Path(__file__).resolve().parents[1]


def _judges():
    return grader_module(REPO / "solutions" / "judges.py")


def _probe_in_shell(judge, fn, cases):
    """Run the judge's probe in a real IPython shell whose namespace holds ``fn``; the verdict."""
    from IPython.core.interactiveshell import InteractiveShell

    from leo_tutorial.course import judge as judge_mod

    shell = InteractiveShell.instance()
    published = []
    original = shell.display_pub.publish
    shell.display_pub.publish = lambda data, *a, **k: published.append(data)
    try:
        shell.user_ns[judge.function] = fn
        code, nonce = judge_mod.probe_source(judge, cases)
        shell.run_cell(code)
    finally:
        shell.display_pub.publish = original
        shell.user_ns.pop(judge.function, None)
    replies = [d[judge_mod.MIME] for d in published if judge_mod.MIME in d]
    return judge_mod.verdict(judge, cases, replies[0] if replies else None, nonce)


def _judged(key, fn, seed=0):
    judge = _judges().JUDGES[key]
    return _probe_in_shell(judge, fn, judge.draw(np.random.default_rng(seed)))


# --------------------------------------------------------------------------- 07 leo_step
leo_step = solution_function("07_leo", "leo_step")  # the solution cell's own code


def _changed(**change):
    """leo_step with some of its values replaced by ``change[key](step, case)``."""
    def step(*case):
        out = leo_step(*case)
        return {**out, **{k: f(out, case) for k, f in change.items()}}
    return step


def _no_key(key):
    def step(*case):
        out = leo_step(*case)
        out.pop(key)
        return out
    return step


def _goal_0_by_label_and_reward(s, s_next, r, terminated, truncated):
    out = leo_step(s, s_next, r, terminated, truncated)
    if out["goal"] == 0:
        achieved = s_next == 0 and r > 0
        out.update(achieved=achieved, reward=float(r) if achieved else float(r) - 1.0,
                   reset=not achieved or terminated or truncated)
    return out


WRONG_STEPS = {  # name -> (function, words of the check's and the judge's message)
    "goal a numpy int": (_changed(goal=lambda o, c: np.int64(o["goal"])), "'goal' should be an int, a Python int"),
    "labels numpy ints": (_changed(next_abstract_state=lambda o, c: np.int32(o["next_abstract_state"])),
                          "'next_abstract_state' should be an int, a Python int"),
    "achieved a numpy bool": (_changed(achieved=lambda o, c: np.bool_(o["achieved"])),
                              "'achieved' should be a bool, a Python bool"),
    "reset an int": (_changed(reset=lambda o, c: int(o["reset"])),
                     "'reset' should be a bool, a Python bool: you returned the int"),
    "reward a float32": (_changed(reward=lambda o, c: np.float32(o["reward"])),
                         "'reward' should be a float, a Python float"),
    "reward a 0-d array": (_changed(reward=lambda o, c: np.array(o["reward"])), "convert it with float(...)"),
    "an extra key": (_changed(env_reward=lambda o, c: c[2]), "the dict has the extra keys ['env_reward']"),
    "a key missing": (_no_key("next_abstract_state"), "the dict lacks the keys ['next_abstract_state']"),
    "a miss pays a flat -1": (_changed(reward=lambda o, c: o["reward"] if o["achieved"] else -1.0),
                              "ignores env_reward on a missed goal"),
    "a reached goal pays 0": (_changed(reward=lambda o, c: 0.0 if o["achieved"] else o["reward"]),
                              "ignores env_reward on a reached goal"),
    "truncation does not reset": (_changed(reset=lambda o, c: bool(not o["achieved"] or c[3])),
                                  "truncated=True: this was the last step"),
    "termination does not reset": (_changed(reset=lambda o, c: bool(not o["achieved"] or c[4])),
                                   "the episode is over (terminated or truncated)"),
    "goal 0 needs the label too": (_goal_0_by_label_and_reward, "whatever the label says"),
    "done 0 on a miss": (_changed(done=lambda o, c: 1.0 if o["achieved"] else 0.0), "'done' should be 1.0"),
}


def test_leo_step_solution_passes_check_and_judge():
    assert nb07.check_leo_step(leo_step, strict=True)
    assert _judged("07_leo:check_leo_step", leo_step) == (True, "")


def test_leo_step_more_cases_match_the_reference():
    ref = _judges()
    for case, expected in nb07.LEO_STEP_MORE:
        out = ref.leo_step(*case)
        assert (out["goal"], out["reward"], out["achieved"], out["reset"]) == expected, case


@pytest.mark.parametrize("name", WRONG_STEPS)
def test_leo_step_wrong_answer(name):
    wrong, words = WRONG_STEPS[name]
    result = nb07.check_leo_step(wrong)
    assert not result.passed and words in result.message, (name, result.message)
    ok, why = _judged("07_leo:check_leo_step", wrong)
    assert not ok and why.startswith("hidden test:") and words in why, (name, why)


# --------------------------------------------------------------------------- 08 top_level_reward
top_level_reward = solution_function("08_hierarchical_baseline", "top_level_reward")  # the solution cell's own code


def _reward_as(convert):
    return lambda env_reward, achieved, scheme: convert(top_level_reward(env_reward, achieved, scheme))


def _no_float(env_reward, achieved, scheme):
    if scheme not in ("original", "modified"):
        raise ValueError(scheme)
    return env_reward + (0 if scheme == "original" or achieved else -1)


def _original_pays_miss(env_reward, achieved, scheme):
    if scheme not in ("original", "modified"):
        raise ValueError(scheme)
    return float(env_reward) + (0.0 if achieved else -1.0)


def _modified_ignores_achieved(env_reward, achieved, scheme):
    if scheme not in ("original", "modified"):
        raise ValueError(scheme)
    return float(env_reward)


def _modified_inverted(env_reward, achieved, scheme):
    return top_level_reward(env_reward, not achieved if scheme == "modified" else achieved, scheme)


def _ignores_env_reward(env_reward, achieved, scheme):
    return top_level_reward(0.0, achieved, scheme)


def _no_value_error(env_reward, achieved, scheme):
    return float(env_reward) if scheme == "original" else float(env_reward) + (0.0 if achieved else -1.0)


def _not_implemented_scheme(env_reward, achieved, scheme):
    if scheme not in ("original", "modified"):
        raise NotImplementedError(f"scheme {scheme!r}")
    return top_level_reward(env_reward, achieved, scheme)


def _dict_lookup(env_reward, achieved, scheme):
    return float(env_reward) + {"original": 0.0, "modified": 0.0 if achieved else -1.0}[scheme]


def _any_case(env_reward, achieved, scheme):
    return top_level_reward(env_reward, achieved, scheme.lower().strip())


WRONG_REWARDS = {  # name -> (function, words of the check's message, words of the judge's reason)
    "no float(...)": (_no_float, "the reward should be a float, a Python float: you returned the int", None),
    "a float32": (_reward_as(np.float32), "you returned a numpy.float32", None),
    "a 0-d array": (_reward_as(np.array), "-d numpy.ndarray", None),
    "NotImplementedError for an unknown scheme": (_not_implemented_scheme, "it raised NotImplementedError (the error "
                                                  "of a function not written yet", None),
    "original pays -1 on a miss": (_original_pays_miss, "(that is the modified scheme)", None),
    "modified ignores achieved": (_modified_ignores_achieved, "your reward ignores achieved", None),
    "modified inverted": (_modified_inverted, "subtracts 1 for an achieved goal",
                          ("subtracts 1 for an achieved goal", "reads it the wrong way round")),
    "ignores env_reward": (_ignores_env_reward, "your reward ignores env_reward", None),
    "no ValueError": (_no_value_error, "should raise ValueError for the unknown scheme 'best', it returned a value",
                      "it returned a value"),
    "KeyError": (_dict_lookup, "it raised KeyError (a dict lookup's error)", "it raised KeyError"),
    "any letter case": (_any_case, "unknown scheme 'Original', it returned a value",
                        "unknown scheme 'Original', it returned a value"),
}


def test_top_level_reward_solution_passes_check_and_judge():
    assert nb08.check_top_level_reward(top_level_reward, strict=True)
    assert _judged("08_hierarchical_baseline:check_top_level_reward", top_level_reward) == (True, "")


@pytest.mark.parametrize("name", WRONG_REWARDS)
def test_top_level_reward_wrong_answer(name):
    wrong, words, judge_words = WRONG_REWARDS[name]
    result = nb08.check_top_level_reward(wrong)
    assert not result.passed and words in result.message, (name, result.message)
    ok, why = _judged("08_hierarchical_baseline:check_top_level_reward", wrong)
    judge_words = judge_words or words  # a tuple: either words (which case the judge shows first is drawn)
    assert not ok and why.startswith("hidden test:"), (name, why)
    assert any(w in why for w in ((judge_words,) if isinstance(judge_words, str) else judge_words)), (name, why)


# --------------------------------------------------------------------------- 08 q_learning_step
q_learning_step = solution_function("08_hierarchical_baseline", "q_learning_step")  # the solution cell's own code


def _q_with(target_of, step=lambda old, target, lr: old + lr * (target - old)):
    """q_learning_step with its target ``target_of(q, state, goal, reward, next_state, over, gamma)`` and step."""
    def update(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
        q = np.array(q, dtype=np.float64)
        q[state, goal] = step(q[state, goal], target_of(q, state, goal, reward, next_state, episode_over, gamma), lr)
        return q
    return update


def _whole_row(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
    q = np.array(q, dtype=np.float64)
    target = reward + (0.0 if episode_over else gamma * q[next_state].max())
    q[state] += lr * (target - q[state])
    return q


def _other_defaults(q, state, goal, reward, next_state, episode_over, lr=0.5, gamma=0.9):
    return q_learning_step(q, state, goal, reward, next_state, episode_over, lr, gamma)


def _row_only(*args, **kwargs):
    return q_learning_step(*args, **kwargs)[kwargs.get("state", args[1] if len(args) > 1 else 0)]


WRONG_Q = {  # name -> (function, words of the check's and the judge's message)
    "a list": (lambda *a, **k: q_learning_step(*a, **k).tolist(), "as a NumPy array (n, n); you returned list"),
    "an int table": (lambda *a, **k: q_learning_step(*a, **k).astype(np.int64), "should stay a float array"),
    "one row": (_row_only, "returns the whole table"),
    "the whole row": (_whole_row, "changed entries other than"),
    "bootstraps past the end": (_q_with(lambda q, s, g, r, s2, over, gamma: r + gamma * q[s2].max()),
                                "episode_over=True: there is no bootstrap term"),
    "never bootstraps": (_q_with(lambda q, s, g, r, s2, over, gamma: r), "left out the bootstrap term"),
    "q[next_state, goal]": (_q_with(lambda q, s, g, r, s2, over, gamma: r + (0 if over else gamma * q[s2, g])),
                            "not q[next_state, goal]"),
    "max over q[state]": (_q_with(lambda q, s, g, r, s2, over, gamma: r + (0 if over else gamma * q[s].max())),
                          "not max(q[state])"),
    "no gamma": (_q_with(lambda q, s, g, r, s2, over, gamma: r + (0 if over else q[s2].max())), "is discounted"),
    "argmax as the value": (_q_with(lambda q, s, g, r, s2, over, gamma: r + (0 if over else gamma * q[s2].argmax())),
                            "argmax(q[next_state])"),
    "no lr": (_q_with(lambda q, s, g, r, s2, over, gamma: r + (0 if over else gamma * q[s2].max()),
                      step=lambda old, target, lr: target), "all the way to the target"),
    "no - q": (_q_with(lambda q, s, g, r, s2, over, gamma: r + (0 if over else gamma * q[s2].max()),
                       step=lambda old, target, lr: old + lr * target), "without subtracting q[state, goal]"),
    "other defaults": (_other_defaults, "the defaults lr=0.1, gamma=0.95"),
}


def test_q_learning_step_solution_passes_check_and_judge():
    assert nb08.check_q_learning_step(q_learning_step, strict=True)
    assert _judged("08_hierarchical_baseline:check_q_learning_step", q_learning_step) == (True, "")


@pytest.mark.parametrize("name", WRONG_Q)
def test_q_learning_step_wrong_answer(name):
    wrong, words = WRONG_Q[name]
    result = nb08.check_q_learning_step(wrong)
    assert not result.passed and words in result.message, (name, result.message)
    ok, why = _judged("08_hierarchical_baseline:check_q_learning_step", wrong)
    assert not ok and why.startswith("hidden test:"), (name, why)
    if name != "other defaults":  # the judge sees a wrong value for the defaults, not why
        assert words in why, (name, why)


# --------------------------------------------------------------------------- 09 abstractor_agreement
abstractor_agreement = solution_function("09_full_hb4_training", "abstractor_agreement")  # the solution cell's own code


def _agreement_as(agreement_of=None, confusion_of=None):
    def wrong(predicted, true, n_classes):
        agreement, confusion = abstractor_agreement(predicted, true, n_classes)
        p, t = np.asarray(predicted), np.asarray(true)
        return ((agreement_of(agreement, p, t, confusion) if agreement_of else agreement),
                (confusion_of(confusion, p, t) if confusion_of else confusion))
    return wrong


def _marked_once(confusion, p, t):
    out = np.zeros_like(confusion)
    out[t, p] += 1  # fancy indexing: a repeated pair is written once
    return out


def _per_class(agreement, p, t, confusion):
    seen = confusion.sum(1) > 0
    return float(np.mean(np.diag(confusion)[seen] / confusion.sum(1)[seen]))


def _no_length_check(predicted, true, n_classes):
    p, t = np.asarray(predicted, dtype=np.int64), np.asarray(true, dtype=np.int64)
    confusion = np.zeros((n_classes, n_classes), dtype=np.int64)
    for ti, pi in zip(t, p):
        confusion[ti, pi] += 1
    return float(np.mean([a == b for a, b in zip(p, t)])), confusion


def _assert_length(predicted, true, n_classes):
    assert len(predicted) == len(true)
    return abstractor_agreement(predicted, true, n_classes)


WRONG_AGREEMENTS = {  # name -> (function, words of the check's and the judge's message)
    "agreement a float32": (_agreement_as(lambda a, p, t, c: np.float32(a)),
                            "should be a float, a Python float: you returned a numpy.float32"),
    "agreement a 0-d array": (_agreement_as(lambda a, p, t, c: np.array(a)),
                              "should be a float, a Python float: you returned a"),
    "divided by n_classes": (_agreement_as(lambda a, p, t, c: float(np.trace(c)) / c.shape[0]), "by n_classes"),
    "agreement a count": (_agreement_as(lambda a, p, t, c: float(np.trace(c))), "the number of states labelled right"),
    "the error rate": (_agreement_as(lambda a, p, t, c: 1.0 - a), "the error rate"),
    "the mean per class": (_agreement_as(_per_class), "averaged over the classes"),
    "transposed": (_agreement_as(confusion_of=lambda c, p, t: c.T), "transposed"),
    "repeated pairs counted once": (_agreement_as(confusion_of=_marked_once), "at most once"),
    "sized by the labels seen": (_agreement_as(confusion_of=lambda c, p, t: c[: max(p.max(), t.max()) + 1,
                                                                           : max(p.max(), t.max()) + 1]),
                                 "also for classes that never occur"),
    "float counts": (_agreement_as(confusion_of=lambda c, p, t: c.astype(float)), "whole-number counts"),
    "a list, not a pair": (lambda *a: list(abstractor_agreement(*a)), "should return a pair"),
    "no length check": (_no_length_check, "differ in length, but it returned a value"),
    "assert, not ValueError": (_assert_length, "it raised AssertionError"),
}


def test_abstractor_agreement_solution_passes_check_and_judge():
    assert nb09.check_abstractor_agreement(abstractor_agreement, strict=True)
    assert _judged("09_full_hb4_training:check_abstractor_agreement", abstractor_agreement) == (True, "")


def test_abstractor_agreement_more_cases_match_the_reference():
    ref = _judges()
    for case, (agreement, confusion) in nb09.AGREEMENT_MORE:
        got = ref.abstractor_agreement(*case)
        assert got[0] == pytest.approx(agreement) and got[1].tolist() == confusion
    for case in nb09.MISMATCHED:
        with pytest.raises(ValueError):
            ref.abstractor_agreement(*case)


@pytest.mark.parametrize("name", WRONG_AGREEMENTS)
def test_abstractor_agreement_wrong_answer(name):
    wrong, words = WRONG_AGREEMENTS[name]
    result = nb09.check_abstractor_agreement(wrong)
    assert not result.passed and words in result.message, (name, result.message)
    ok, why = _judged("09_full_hb4_training:check_abstractor_agreement", wrong)
    assert not ok and why.startswith("hidden test:") and words in why, (name, why)


# --------------------------------------------------------------------------- 09 the configuration (check_config)
CONFIG = "09_full_hb4_training:check_config"


def config_maker(quick, **change):
    """notebook 09's make_config with the course's run of the mode ``quick`` (leo_tutorial.checks.nb09), changed."""
    from leo_tutorial.train import TrainConfig

    def make_config(seed):
        return TrainConfig(**{**nb09.course_config(seed, quick), "out": f"runs/hb4/seed{seed}", **change})
    return make_config


CONFIG_RIGHT = {  # name -> (mode, changes): runs the course accepts in that grading mode
    "the course's run (quick mode)": (True, {}),
    "the course's run (full mode)": (False, {}),
    "the class option (full mode)": (False, dict(updates=1_000, epsilon_decay_updates=500)),
    "another abstractor, threads and folder": (False, dict(abstractor="cnn", threads=2, async_envs=False)),
}
CONFIG_WRONG = {  # name -> (mode, changes, words of the check's and the judge's message)
    "AGENT = 'sdqfd'": (False, dict(agent="sdqfd"), "agent='sdqfd' (the course's run: 'leo-sdqfd')"),
    "EPSILON = 0.1": (False, dict(epsilon_start=0.1, epsilon_end=0.1), "epsilon_start=0.1 (the course's run: 0.0)"),
    "PRESET = 'cpu'": (False, dict(preset="cpu"), "preset='cpu' (the course's run: 'cpu-film-wide')"),
    "AGENT = 'sdqfd' (quick mode)": (True, dict(agent="sdqfd"), "agent='sdqfd' (the course's run: 'leo-sdqfd')"),
    "the full run graded in quick mode": (True, {k: v for k, v in nb09.course_config(0, False).items()
                                                 if k not in nb09.FREE_FIELDS}, "updates=25000 (the course's run: 4)"),
}


def _config_verdicts(quick, make_config, monkeypatch):
    """(the check's result on the configs of seeds 0 and 1, the judge's (passed, reason)) in the mode ``quick``."""
    from judging import verdicts

    monkeypatch.setenv("LEO_QUICK", "1" if quick else "0")
    configs = [make_config(0), make_config(1)]
    return nb09.check_config(configs), verdicts(CONFIG, make_config, namespace={"configs": configs}, quick=quick)[:2]


@pytest.mark.parametrize("name", CONFIG_RIGHT)
def test_the_courses_runs_pass_check_config_and_its_judge(name, monkeypatch):
    quick, change = CONFIG_RIGHT[name]
    result, (ok, why) = _config_verdicts(quick, config_maker(quick, **change), monkeypatch)
    assert result.passed, result.message
    assert ok, why


@pytest.mark.parametrize("name", CONFIG_WRONG)
def test_another_run_fails_check_config_and_its_judge_with_the_same_words(name, monkeypatch):
    quick, change, words = CONFIG_WRONG[name]
    result, (ok, why) = _config_verdicts(quick, config_maker(quick, **change), monkeypatch)
    assert not result.passed and words in result.message, result.message
    assert not ok and why.startswith("hidden test:") and words in why, why


def _config_answer(name, quick, change, right):
    make_config = config_maker(quick, **change)
    configs = [make_config(0), make_config(1)]
    return Answer(f"configs: {name}", CONFIG, lambda _: nb09.check_config(configs), make_config, right,
                  {"configs": configs}, quick)


LEO_STEP = "07_leo:check_leo_step"
TOP = "08_hierarchical_baseline:check_top_level_reward"
Q = "08_hierarchical_baseline:check_q_learning_step"
AGREEMENT = "09_full_hb4_training:check_abstractor_agreement"
def _leo_step_numpy_floats(abstract_state, next_abstract_state, env_reward, terminated, truncated):
    """leo_step with its reward and done as NumPy float64s (a float64 is a Python float: the rule lets it count)."""
    out = leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated)
    return {**out, "reward": np.float64(out["reward"]), "done": np.float64(out["done"])}


def _top_reward_arithmetic(env_reward, achieved, scheme):
    if scheme not in ("original", "modified"):
        raise ValueError(f"no scheme {scheme!r}")
    return np.float64(env_reward) - (scheme == "modified" and not achieved)


def _q_step_copy(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
    new = np.array(q, dtype=float, copy=True)
    bootstrap = 0.0 if episode_over else gamma * np.max(new[next_state])
    new[state, goal] = (1 - lr) * new[state, goal] + lr * (reward + bootstrap)
    return new


def _agreement_bincount(predicted, true, n_classes):
    predicted, true = np.asarray(predicted).astype(int), np.asarray(true).astype(int)
    if len(predicted) != len(true):
        raise ValueError("one predicted label per true one")
    confusion = np.bincount(true * n_classes + predicted, minlength=n_classes * n_classes).reshape(n_classes, n_classes)
    return np.float64(np.mean(predicted == true)) if len(true) else float("nan"), confusion


#: (judge key, check, answers that are right but written differently from the solution)
RIGHT_BUT_DIFFERENT = [
    (LEO_STEP, nb07.check_leo_step, [_leo_step_numpy_floats]),
    (TOP, nb08.check_top_level_reward, [_top_reward_arithmetic]),
    (Q, nb08.check_q_learning_step, [_q_step_copy]),
    (AGREEMENT, nb09.check_abstractor_agreement, [_agreement_bincount]),
]

ANSWERS = [
    *(Answer(f"leo_step: {name}", LEO_STEP, nb07.check_leo_step, fn, False)
      for name, (fn, _) in WRONG_STEPS.items()),
    *(Answer(f"top_level_reward: {name}", TOP, nb08.check_top_level_reward, fn, False)
      for name, (fn, _, _) in WRONG_REWARDS.items()),
    *(Answer(f"q_learning_step: {name}", Q, nb08.check_q_learning_step, fn, False) for name, (fn, _) in WRONG_Q.items()),
    *(Answer(f"abstractor_agreement: {name}", AGREEMENT, nb09.check_abstractor_agreement, fn, False)
      for name, (fn, _) in WRONG_AGREEMENTS.items()),
    *(_config_answer(name, quick, change, False) for name, (quick, change, _) in CONFIG_WRONG.items()),
    *(_config_answer(name, quick, change, True) for name, (quick, change) in CONFIG_RIGHT.items()),
    Answer("leo_step: the solution", LEO_STEP, nb07.check_leo_step, leo_step, True),
    Answer("top_level_reward: the solution", TOP, nb08.check_top_level_reward, top_level_reward, True),
    Answer("q_learning_step: the solution", Q, nb08.check_q_learning_step, q_learning_step, True),
    Answer("abstractor_agreement: the solution", AGREEMENT, nb09.check_abstractor_agreement, abstractor_agreement, True),
    *(Answer(f"{key.split(':')[1].removeprefix('check_')}: right answer {i}", key, check, fn, True)
      for key, check, fns in RIGHT_BUT_DIFFERENT for i, fn in enumerate(fns, 1)),
]
