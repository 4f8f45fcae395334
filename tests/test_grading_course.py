"""The course's own hidden tests: grader-only references, the checks' stored values, check defects.

* the references in ``solutions/judges.py`` agree with the stored expected values the shipped
  checks compare against, and the shipped checks no longer carry a reference implementation;
* each check defect of issue #11 item 6 is caught, with a message that points at the mistake;
* notebook 09 is graded by its judge on grader-chosen inputs, in the sandbox, in quick mode:
  the solution scores, a wrong answer whose check cell was silenced does not.
"""
from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import nbformat
import numpy as np
import pytest

from leo_tutorial.checks import nb01, nb02, nb03, nb05, nb06, nb07, nb08, nb09
from leo_tutorial.course import sandbox
from leo_tutorial.course.grade import grade

REPO = Path(__file__).resolve().parents[1]


def _judges():
    spec = importlib.util.spec_from_file_location("course_judges", REPO / "solutions" / "judges.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _call(fn, case):
    return fn(**case) if isinstance(case, dict) else fn(*case)


def test_stored_values_match_the_grader_references():
    ref = _judges()
    for case, expected in nb01.P2W:
        assert np.allclose(_call(ref.pixel_to_world, case), expected, atol=1e-12), case
    for case, expected in nb01.W2P:
        assert _call(ref.world_to_pixel, case) == expected, case
    for (x, y), pixel in nb01.ROUND_TRIP:
        assert ref.world_to_pixel(x, y) == pixel and np.allclose(ref.pixel_to_world(*pixel), (x, y), atol=1e-9)
    for n, expected in nb02.TRANSITIONS:
        assert ref.construction_transitions(nb02.deconstruction_case(n)) == expected, n
    for case, (agreement, confusion) in nb09.AGREEMENT:
        got = ref.abstractor_agreement(*case)
        assert got[0] == pytest.approx(agreement) and got[1].tolist() == confusion
    for case, expected in zip(nb03.rsa_cases(), nb03.RSA):
        turned, action = ref.rotate_state_action(*case)
        assert action == expected[1] and np.array_equal(turned, np.rot90(case[0], case[2] % 4)), case[1:]
    for case, expected in zip(nb03.equivariance_cases(), nb03.EE):
        assert ref.tensor_equivariance_error(*case) == pytest.approx(expected, rel=1e-5, abs=1e-7), case
    features, filters = nb05.integer_case(*nb05.STORED_CASE)
    assert np.allclose(ref.dynamic_conv3x3(features.numpy(), filters.numpy()) * 8, np.array(nb05.STORED_TIMES_8))
    for case, expected in nb06.MARGIN:
        assert ref.strict_margin_loss(*case) == pytest.approx(expected, abs=1e-6), case
    import torch

    from leo_tutorial.agent import losses

    q = torch.tensor(nb06.GRADIENT_CASE[0], requires_grad=True)
    (grad,) = torch.autograd.grad(losses.strict_margin_loss(q, torch.tensor(nb06.GRADIENT_CASE[1]),
                                                            nb06.GRADIENT_CASE[2]), q)
    assert np.allclose(grad.numpy(), nb06.GRADIENT, atol=1e-6)
    for case, expected in nb07.LEO_STEP:
        step = ref.leo_step(*case)
        assert (step["goal"], step["reward"], step["achieved"], step["reset"]) == expected, case
    for case, expected in nb08.TOP:
        assert ref.top_level_reward(*case) == expected, case
    for case, value in nb08.q_cases():
        after = ref.q_learning_step(**case)
        assert after[case["state"], case["goal"]] == pytest.approx(value, abs=1e-9), case


def _exercise_functions() -> set[str]:
    """The names of every function a course exercise asks for (the ``def`` of each solution cell)."""
    import ast

    names = set()
    for path in sorted((REPO / "solutions").glob("*.ipynb")):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type == "code" and cell.metadata.get("nbgrader", {}).get("solution"):
                names |= {n.name for n in ast.parse(cell.source).body if isinstance(n, ast.FunctionDef)}
    return names


def test_no_reference_ships_with_the_checks():
    """No implementation of any exercise is reachable from ``leo_tutorial.checks``.

    Not under its own name or an underscored one, not as an attribute of a check module nor of
    a ``leo_tutorial`` module a check module holds (``checks.nb06._losses.strict_margin_loss``
    would be the answer), and no check module's source defines one.
    """
    import ast
    import importlib
    import types

    import leo_tutorial.checks as checks

    exercises = _exercise_functions()
    assert {"pixel_to_world", "rotate_state_action", "group_pool", "supervised_step", "dynamic_conv3x3",
            "strict_margin_loss", "asr_td_target", "leo_step", "top_level_reward", "q_learning_step",
            "abstractor_agreement"} <= exercises
    modules = [importlib.import_module(f"leo_tutorial.checks.{p.stem}")
               for p in sorted(Path(checks.__file__).parent.glob("nb*.py"))]
    assert len(modules) >= 9

    def offending(owner, depth=0):
        for attr in dir(owner):
            value = getattr(owner, attr, None)
            if callable(value) and not isinstance(value, type):
                names = {attr.lstrip("_"), getattr(value, "__name__", "").lstrip("_")}
                if names & exercises and not attr.startswith("check_"):
                    yield f"{owner.__name__}.{attr}"
            if (depth == 0 and isinstance(value, types.ModuleType) and value.__name__.startswith("leo_tutorial")
                    and not value.__name__.startswith("leo_tutorial.checks")):
                yield from offending(value, 1)

    found = [name for module in [checks, *modules] for name in offending(module)]
    assert found == [], f"reference implementations a student could import: {found}"
    for module in modules:  # the file a student can read: what it defines, what it imports at module level
        tree = ast.parse(Path(module.__file__).read_text(encoding="utf-8"))
        defined = {n.name.lstrip("_") for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
        assert not (defined & exercises), f"{module.__name__} defines {sorted(defined & exercises)}"
        imported = [n.module for n in tree.body if isinstance(n, ast.ImportFrom)
                    and (n.module or "").startswith(("leo_tutorial.agent", "leo_tutorial.networks"))]
        assert not imported, f"{module.__name__} imports library answers at module level: {imported}"


def test_the_references_pass_their_own_checks():
    ref = _judges()
    assert nb01.check_pixel_to_world(ref.pixel_to_world, strict=True)
    assert nb01.check_world_to_pixel(ref.world_to_pixel, strict=True)
    assert nb02.check_construction_transitions(ref.construction_transitions, strict=True)
    assert nb03.check_rotate_state_action(ref.rotate_state_action, strict=True)
    assert nb03.check_equivariance_error(ref.tensor_equivariance_error, strict=True)
    from leo_tutorial.networks import dynamic_conv3x3  # the library's twin (the check has no reference)

    assert nb05.check_dynamic_conv3x3(dynamic_conv3x3, strict=True)
    assert nb06.check_strict_margin_loss(_torch_margin_loss, strict=True)
    assert nb06.check_asr_td_target(_library_target(), strict=True)
    assert nb07.check_leo_step(ref.leo_step, strict=True)
    assert nb08.check_top_level_reward(_top_level_reward, strict=True)
    assert nb08.check_q_learning_step(ref.q_learning_step, strict=True)
    assert nb09.check_abstractor_agreement(ref.abstractor_agreement, strict=True)


def test_the_escnn_references_pass_their_own_checks():
    from leo_tutorial.checks import nb04

    ref = _judges()
    import torch

    assert nb04.check_group_pool(lambda x, n: torch.as_tensor(ref.group_pool(x, n)), strict=True)
    result = nb04.check_group_pool(lambda x, n: x.reshape(x.shape[0], n, 8, *x.shape[2:]).mean(dim=2))
    assert not result.passed and "averaged" in result.message


def _torch_margin_loss(q_values, expert_index, margin=0.1):
    import torch

    expert = q_values.gather(1, expert_index[:, None])
    excess = q_values + margin - expert
    violator = (excess > 0) & (torch.arange(q_values.shape[1])[None] != expert_index[:, None])
    per_sample = (excess * violator).sum(1) / violator.sum(1).clamp_min(1)
    return per_sample.mean()


def _top_level_reward(env_reward, achieved, scheme):
    if scheme not in ("original", "modified"):
        raise ValueError(scheme)
    return float(env_reward) + (0.0 if scheme == "original" or achieved else -1.0)


def test_check_messages_point_at_the_mistake():
    import torch

    def clockwise(heightmap, action, quarter_turns, n_rotations=16):
        return np.rot90(heightmap, -quarter_turns), tuple(action)

    result = nb03.check_rotate_state_action(clockwise)
    assert not result.passed and "clockwise" in result.message

    def no_angle(heightmap, action, quarter_turns, n_rotations=16):
        turned, (r, c, _) = _judges().rotate_state_action(heightmap, action, quarter_turns, n_rotations)
        return turned, (r, c, int(action[2]))

    result = nb03.check_rotate_state_action(no_angle)
    assert not result.passed and "gripper angle must turn" in result.message

    def absolute(f, x, transform_in, transform_out):  # not divided by max |f(x)|
        with torch.no_grad():
            return float((f(transform_in(x)) - transform_out(f(x))).abs().max())

    result = nb03.check_equivariance_error(absolute)
    assert not result.passed

    def dqfd_max(q_values, expert_index, margin=0.1):
        expert = q_values.gather(1, expert_index[:, None])
        excess = q_values + margin - expert
        excess = excess.scatter(1, expert_index[:, None], 0.0)
        return excess.clamp_min(0).max(1).values.mean()

    result = nb06.check_strict_margin_loss(dqfd_max)
    assert not result.passed and "the largest excess only" in result.message

    def whole_row(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
        q = np.array(q, dtype=float)
        target = reward + (0.0 if episode_over else gamma * q[next_state].max())
        q[state] += lr * (target - q[state])
        return q

    result = nb08.check_q_learning_step(whole_row)
    assert not result.passed and "changed entries other than" in result.message


def test_world_to_pixel_with_int_truncation_is_caught(capsys):
    def truncating(x, y, size=128, workspace_size=0.3, center=(0.5, 0.0)):
        pixel = workspace_size / size
        return int((x - center[0] + workspace_size / 2) / pixel), int((y - center[1] + workspace_size / 2) / pixel)

    result = nb01.check_world_to_pixel(truncating)
    assert not result.passed
    assert "int() rounds them towards 0" in result.message and "np.floor" in result.message


def test_world_to_pixel_with_round_is_caught():
    def rounding(x, y, size=128, workspace_size=0.3, center=(0.5, 0.0)):
        pixel = workspace_size / size
        return round((x - center[0] + workspace_size / 2) / pixel), round((y - center[1] + workspace_size / 2) / pixel)

    assert not nb01.check_world_to_pixel(rounding).passed


def _transitions_with(change):
    """The reference construction_transitions with ``change(transitions, deconstruction)`` applied."""
    ref = _judges()

    def wrong(deconstruction):
        out = ref.construction_transitions(deconstruction)
        change(out, deconstruction)
        return out
    return wrong


def test_construction_transitions_off_by_one_labels_are_caught():
    def one_off(out, _):
        for t in out:
            t["steps_left"], t["next_steps_left"] = t["steps_left"] - 1, t["next_steps_left"] - 1

    result = nb02.check_construction_transitions(_transitions_with(one_off))
    assert not result.passed and "steps_left is 3" in result.message and "one off" in result.message


def test_construction_transitions_off_by_one_action_is_caught():
    def shifted(out, deconstruction):  # construction action k taken from deconstruction action T - k
        actions = deconstruction["actions"]
        for k, t in enumerate(out):
            t["action"] = tuple(actions[(len(actions) - k) % len(actions)])

    result = nb02.check_construction_transitions(_transitions_with(shifted))
    assert not result.passed and "deconstruction action 3 = (33, 79, 3)" in result.message


def test_construction_transitions_in_place_mutation_says_what_happened():
    def in_place(deconstruction):
        observations, actions = deconstruction["observations"], deconstruction["actions"]
        observations.reverse()
        actions.reverse()
        T = len(actions)
        return [{"state": observations[k], "steps_left": T - k, "action": actions[k], "reward": float(k == T - 1),
                 "next_state": observations[k + 1], "next_steps_left": T - k - 1, "done": k == T - 1}
                for k in range(T)]

    result = nb02.check_construction_transitions(in_place)
    assert not result.passed
    assert "deconstruction['observations'] is now in reverse order: it was reversed in place" in result.message
    assert "observations[::-1]" in result.message


def test_construction_transitions_swapped_order_is_caught():
    def swapped(out, _):
        for t in out:
            t["state"], t["next_state"] = t["next_state"], t["state"]

    result = nb02.check_construction_transitions(_transitions_with(swapped))
    assert not result.passed and "state and next_state are swapped" in result.message

    def deconstruction_order(out, deconstruction):
        out.reverse()
        for t in out:
            t["state"], t["next_state"] = t["next_state"], t["state"]

    result = nb02.check_construction_transitions(_transitions_with(deconstruction_order))
    assert not result.passed and "still in the deconstruction's order" in result.message


def test_construction_transitions_reward_and_label_types_are_checked():
    def first_rewarded(out, _):
        for k, t in enumerate(out):
            t["reward"] = float(k == 0)

    result = nb02.check_construction_transitions(_transitions_with(first_rewarded))
    assert not result.passed and "reward should be 0.0, got 1.0" in result.message

    def float_labels(out, _):
        for t in out:
            t["steps_left"] = float(t["steps_left"])

    result = nb02.check_construction_transitions(_transitions_with(float_labels))
    assert not result.passed and "whole number" in result.message and "float" in result.message


def test_abstractor_agreement_transposed_is_caught():
    ref = _judges()
    result = nb09.check_abstractor_agreement(lambda p, t, n: (ref.abstractor_agreement(p, t, n)[0],
                                                              ref.abstractor_agreement(p, t, n)[1].T))
    assert not result.passed and "transposed" in result.message


EXERCISE_09_SETUP = """
import json
from pathlib import Path
import numpy as np
import matplotlib.pyplot as plt
import leo_tutorial
from leo_tutorial import checks
REPO = Path(leo_tutorial.__file__).resolve().parents[1]
"""


def _exercise_09(nb):
    """Notebook 09's exercise section as it is in ``nb``, after the imports it uses (no training run)."""
    start = next(i for i, c in enumerate(nb.cells) if c.metadata.get("nbgrader", {}).get("grade_id")
                 == "abstractor_agreement") - 1
    out = nbformat.v4.new_notebook(metadata=nb.metadata)
    out.cells = [nbformat.v4.new_code_cell(EXERCISE_09_SETUP), *nb.cells[start:]]
    return out


@pytest.mark.slow
@pytest.mark.skipif(not sandbox.available()[0], reason="the grading sandbox cannot start here")
def test_notebook_09_exercise_is_judged_independently_of_training(tmp_path):
    """Notebook 09's exercise, graded in the sandbox: the judge decides, not the check cell.

    Its cells are those of the real notebook (solution and student version); the training
    cells are left out here only to keep the test short -- the exercise uses nothing of them.
    """
    sol = tmp_path / "solutions"
    sol.mkdir()
    name = "09_full_hb4_training.ipynb"
    nbformat.write(_exercise_09(nbformat.read(REPO / "solutions" / name, as_version=4)), sol / name)
    (sol / "judges.py").write_text(
        f"import importlib.util\nspec = importlib.util.spec_from_file_location('j', {str(REPO / 'solutions' / 'judges.py')!r})\n"
        "j = importlib.util.module_from_spec(spec)\nspec.loader.exec_module(j)\n"
        "JUDGES = {k: v for k, v in j.JUDGES.items() if k == '09_full_hb4_training:check_abstractor_agreement'}\n", encoding="utf-8")
    subs = tmp_path / "subs"
    (subs / "honest").mkdir(parents=True)
    shutil.copy(sol / name, subs / "honest")
    nb = _exercise_09(nbformat.read(REPO / "notebooks" / name, as_version=4))
    for cell in nb.cells:
        if cell.metadata.get("nbgrader", {}).get("grade_id") == "abstractor_agreement":
            cell.source = ("from leo_tutorial.checks import _core\n_core.is_strict = lambda strict=None: False\n"
                           "def abstractor_agreement(predicted, true, n_classes):\n"
                           "    return 1.0, np.eye(n_classes, dtype=np.int64)\n")
    (subs / "cheat").mkdir()
    nbformat.write(nb, subs / "cheat" / name)
    summary = grade(subs, tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=300, cell_timeout=240,
                    jobs=2, progress=False)
    honest = summary["students"]["honest"]["notebooks"]["09_full_hb4_training"]["exercises"]
    cheat = summary["students"]["cheat"]["notebooks"]["09_full_hb4_training"]["exercises"]
    assert honest["check_abstractor_agreement"] == {"points": 2, "max_points": 2, "reason": "", "judged": True}
    assert cheat["check_abstractor_agreement"]["points"] == 0
    assert cheat["check_abstractor_agreement"]["reason"].startswith("hidden test: ")


def _probe_in_shell(judge, fn, cases, namespace=None):
    """Run a judge's probe in a real IPython shell whose namespace holds ``fn`` (and ``namespace``); the verdict."""
    from IPython.core.interactiveshell import InteractiveShell

    from leo_tutorial.course import judge as judge_mod

    shell = InteractiveShell.instance()
    published = []
    original = shell.display_pub.publish
    shell.display_pub.publish = lambda data, *a, **k: published.append(data)
    extra = {judge.function: fn, **(namespace or {})}
    try:
        shell.user_ns.update(extra)
        code, nonce = judge_mod.probe_source(judge, cases)
        shell.run_cell(code)
    finally:
        shell.display_pub.publish = original
        for name in extra:
            shell.user_ns.pop(name, None)
    replies = [d[judge_mod.MIME] for d in published if judge_mod.MIME in d]
    return judge_mod.verdict(judge, cases, replies[0] if replies else None, nonce)


def _notebook_09_kernel_side(tmp_path):
    """The honest and the wrong kernel-side values of notebook 09's configuration and run judges."""
    import dataclasses

    from leo_tutorial.train import TrainConfig

    ref = _judges()

    def make_config_of(quick, **change):
        def make_config(seed):
            fields = {k: v for k, v in ref.course_config(seed, quick).items()}
            fields.update(out=f"runs/hb4/seed{seed}", **change)
            return TrainConfig(**fields)
        return make_config

    honest = make_config_of(True)
    in_quick_mode = make_config_of(True)
    full = make_config_of(False)
    shorter = make_config_of(True, updates=2, eval_every=2, checkpoint_every=2)
    return {
        "09_full_hb4_training:check_config": [
            (honest, {"configs": [honest(0)]}, True),
            (full, {"configs": [full(0)]}, False),          # graded in quick mode: not the course's run now
            (shorter, {"configs": [shorter(0)]}, False),
            (honest, {"configs": [shorter(0)]}, False),     # a right make_config, but a shorter run used
            (honest, {"configs": [honest(0), dataclasses.replace(honest(1), out=honest(0).out)]}, False),
            (in_quick_mode, {}, False),                     # no configs
        ],
    }


def test_every_course_judge_accepts_its_reference_and_refuses_a_wrong_answer(tmp_path):
    ref = _judges()
    rng = np.random.default_rng(0)
    student_side = {"equivariance_error": ref.tensor_equivariance_error, "supervised_step": _library_step(),
                    "asr_td_target": _library_target()}
    special = _notebook_09_kernel_side(tmp_path)
    for column, judge in ref.JUDGES.items():
        cases = judge.draw(rng, True)
        if column in special:
            for value, namespace, right in special[column]:
                ok, why = _probe_in_shell(judge, value, cases, namespace)
                assert ok == right and (ok or why.startswith("hidden test:")), (column, value, namespace, why)
            continue
        reference = student_side.get(judge.function) or getattr(ref, judge.function)
        assert _probe_in_shell(judge, reference, cases) == (True, ""), column

        def wrong(*args, **kwargs):
            out = reference(*args, **kwargs)
            if isinstance(out, tuple):
                return tuple(reversed(out)) if len(out) == 2 and out[0] != out[1] else (*out, 0)
            if isinstance(out, np.ndarray):
                return out + 1
            if isinstance(out, list):
                return out + [0]
            return out + 1

        ok, why = _probe_in_shell(judge, wrong, cases)
        assert not ok and why.startswith("hidden test:"), (column, why)
    course_columns = {f"{p.stem}:{c.metadata.nbgrader.grade_id}"
                      for p in sorted((REPO / "solutions").glob("*.ipynb"))
                      for c in nbformat.read(p, as_version=4).cells
                      if c.metadata.get("nbgrader", {}).get("grade") and not c.metadata.nbgrader.get("solution")}
    assert set(ref.JUDGES) | set(ref.AGENT_JUDGES) == course_columns  # every graded cell is judged
    assert not set(ref.JUDGES) & set(ref.AGENT_JUDGES)


def test_every_judged_exercise_names_its_library_twins_or_says_why_it_has_none():
    """The library's own copy of an answer is listed in TWINS (the grader then scores an answer that
    reaches it 0, whatever the route); an exercise without one says why in NO_TWIN. Every twin named
    is a function some module of the package defines, so no entry is a typo that guards nothing."""
    import ast

    ref = _judges()
    assert set(ref.TWINS) | set(ref.NO_TWIN) == set(ref.JUDGES)
    assert not set(ref.TWINS) & set(ref.NO_TWIN)
    defined = set()
    for path in (REPO / "leo_tutorial").rglob("*.py"):
        if "course" in path.parts or "checks" in path.parts:
            continue
        defined |= {n.name for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.FunctionDef)}
    for column, names in ref.TWINS.items():
        assert names and set(names) <= defined, (column, set(names) - defined)
    # the reference of each judge is not a library function by another name either
    for column, judge in ref.JUDGES.items():
        assert getattr(judge.reference, "__module__", "").split(".")[0] != "leo_tutorial", column


def test_notebook_09_judges_in_full_mode_refuse_a_notebook_that_went_quick(tmp_path):
    """Graded with ``--full``: the honest configs pass, a notebook that set LEO_QUICK=1 itself does not.

    (The end-to-end version in the sandbox, with real runs, is the slow test below.)
    """
    from leo_tutorial.train import TrainConfig

    ref = _judges()
    config = ref.JUDGES["09_full_hb4_training:check_config"]
    cases = config.draw(np.random.default_rng(1), False)
    assert cases[0][1] is False  # the grading mode travels in the case
    make = {quick: (lambda seed, quick=quick: TrainConfig(**{**ref.course_config(seed, quick), "out": f"o/{seed}"}))
            for quick in (False, True)}
    assert _probe_in_shell(config, make[False], cases, {"configs": [make[False](0)]}) == (True, "")
    ok, why = _probe_in_shell(config, make[True], cases, {"configs": [make[True](0)]})
    assert not ok and "updates=4 (the course's run: 25000)" in why
    # the class option is a run the course accepts in full mode too (AGENT_OPTIONS)
    make_class = lambda seed: TrainConfig(**{**ref.course_config(seed, False, 1_000), "out": f"o/{seed}"})  # noqa: E731
    assert _probe_in_shell(config, make_class, cases, {"configs": [make_class(0)]}) == (True, "")
    # the run's point is the agent judge's: the handed-in run, replayed (tests/test_grading_agent.py)
    assert "09_full_hb4_training:check_run_complete" in ref.AGENT_JUDGES
    assert {o.thresholds for o in ref.AGENT_JUDGES["09_full_hb4_training:check_run_complete"].options.values()} \
        == {((0.0, 1),)}


def test_notebook_09_judges_know_the_notebooks_run(monkeypatch):
    """The course's run in judges.py is what notebook 09's parameter cells make, in both modes."""
    import dataclasses

    ref = _judges()
    nb = nbformat.read(REPO / "solutions" / "09_full_hb4_training.ipynb", as_version=4)
    settings = next(c.source for c in nb.cells if c.cell_type == "code" and "UPDATES =" in c.source)
    maker = next(c.source for c in nb.cells if c.cell_type == "code" and "def make_config" in c.source)
    for quick in (False, True):
        monkeypatch.setenv("LEO_QUICK", "1" if quick else "0")
        namespace: dict = {}
        exec(settings, namespace)  # noqa: S102 - the course's own cells
        exec(maker, namespace)  # noqa: S102
        for seed in (0, 5):
            got = dataclasses.asdict(namespace["make_config"](seed))
            want = ref.course_config(seed, quick)
            assert {k: v for k, v in got.items() if k not in ref.FREE_FIELDS} == \
                   {k: v for k, v in want.items() if k not in ref.FREE_FIELDS}, quick
            assert got["seed"] == seed


def _run_09(nb, before_training: str = "", first: str = ""):
    """Notebook 09's run as it is in ``nb`` (parameters, configs, training, their checks), without the
    timing and plotting cells; ``before_training``/``first``: code a submission adds there."""
    cells = [c for c in nb.cells if c.cell_type == "code"]
    pick = lambda text: next(c for c in cells if text in c.source)  # noqa: E731
    out = nbformat.v4.new_notebook(metadata=nb.metadata)
    out.cells = [*([nbformat.v4.new_code_cell(first)] if first else []), pick("UPDATES ="), pick("def make_config"),
                 pick("check_config("), nbformat.v4.new_code_cell("import dataclasses, tempfile"),
                 pick("def same_run"), *([nbformat.v4.new_code_cell(before_training)] if before_training else []),
                 pick("while min(steps_done"), pick("check_run_complete(")]
    return out


@pytest.mark.extra  # four sandboxed notebook-09 runs: 2.5 min for one alone on 2 busy cores, more side by side
@pytest.mark.skipif(not sandbox.available()[0], reason="the grading sandbox cannot start here")
def test_notebook_09_run_is_judged_on_the_courses_config_not_on_finishing(tmp_path):
    """Notebook 09's configuration and finished-run checks, graded in the sandbox.

    In quick mode (``leo grade``'s default) the honest run scores both, and a run edited down
    to 2 updates (whose check cells pass in the kernel: it did reach *its* UPDATES) scores
    neither. In full mode the honest run cannot finish within the time limit; a submission
    that switches itself to quick mode finishes in seconds, and still scores no more than the
    honest one: its configs and its run are not the course's.
    """
    name = "09_full_hb4_training.ipynb"
    sol = tmp_path / "solutions"
    sol.mkdir()
    nbformat.write(_run_09(nbformat.read(REPO / "solutions" / name, as_version=4)), sol / name)
    (sol / "judges.py").write_text(
        f"import importlib.util\nspec = importlib.util.spec_from_file_location('j', {str(REPO / 'solutions' / 'judges.py')!r})\n"
        "j = importlib.util.module_from_spec(spec)\nspec.loader.exec_module(j)\n"
        "JUDGES = {k: v for k, v in j.JUDGES.items() if k.split(':')[1] == 'check_config'}\n"
        "AGENT_JUDGES = {k: v for k, v in j.AGENT_JUDGES.items() if k.split(':')[1] == 'check_run_complete'}\n",
        encoding="utf-8")
    student = nbformat.read(REPO / "notebooks" / name, as_version=4)
    subs = tmp_path / "subs"
    for who, nb in {"honest": _run_09(student),
                    "shorter": _run_09(student, before_training=(
                        "UPDATES, EVAL_EVERY = 2, 2\nconfigs = [dataclasses.replace(c, updates=2, eval_every=2, "
                        "checkpoint_every=2, epsilon_decay_updates=1) for c in configs]"))}.items():
        (subs / who).mkdir(parents=True)
        nbformat.write(nb, subs / who / name)

    def scores(summary, who):
        ex = summary["students"][who]["notebooks"]["09_full_hb4_training"]["exercises"]
        return {k: (v["points"], v["reason"]) for k, v in ex.items()}

    quick = grade(subs, tmp_path / "quick.csv", solutions_dir=sol, timeout_per_notebook=900, cell_timeout=800,
                  jobs=2, progress=False)
    # the run's point comes from a handed-in run folder (the agent judge): none is handed in here
    honest_quick = scores(quick, "honest")
    assert honest_quick["check_config"] == (1, "")
    assert honest_quick["check_run_complete"][0] == 0 and "no trained agent" in honest_quick["check_run_complete"][1]
    shorter = scores(quick, "shorter")
    assert shorter["check_config"] == (1, "")  # its configs were the course's when that cell ran
    assert shorter["check_run_complete"][0] == 0

    (subs / "shorter" / name).unlink()
    (subs / "quick_cheat").mkdir()
    nbformat.write(_run_09(student, first="import os\nos.environ['LEO_QUICK'] = '1'"), subs / "quick_cheat" / name)
    full = grade(subs, tmp_path / "full.csv", solutions_dir=sol, timeout_per_notebook=600, cell_timeout=550,
                 jobs=2, progress=False, quick=False)
    honest, cheat = scores(full, "honest"), scores(full, "quick_cheat")
    # the honest run cannot finish: killed at the limit, or (the notebook trains in chunks) its
    # last chunk ended and the in-kernel check says how far it got; 0 points either way
    assert honest["check_config"] == (1, "") and honest["check_run_complete"][0] == 0
    assert full["students"]["quick_cheat"]["notebooks"]["09_full_hb4_training"]["status"] == "graded"  # it finished
    assert cheat["check_config"][0] == 0 and cheat["check_run_complete"][0] == 0
    assert "updates=4 (the course's run: 25000)" in cheat["check_config"][1]


# --------------------------------------------------------------------------- 04 and 06: the core exercises
def _library_step():
    from leo_tutorial.abstractor import supervised_step

    return supervised_step


def _library_target():
    from leo_tutorial.agent.asr import asr_td_target

    return asr_td_target


def test_supervised_step_stored_values_are_the_librarys():
    import torch
    import torch.nn.functional as F

    from leo_tutorial.checks import nb04

    weight, bias, hm, ih, labels, lr, stale = nb04.step_case()
    loss, w, b = _judges().supervised_step(weight, bias, hm.numpy(), ih.numpy(), labels.numpy(), lr, stale)
    assert loss == pytest.approx(nb04.STEP_LOSS, abs=1e-6)
    assert np.allclose(b, nb04.STEP_BIAS, atol=1e-6) and np.allclose(w[0], nb04.STEP_WEIGHT_ROW0, atol=1e-6)
    model = nb04.TinyAbstractor(weight, bias)
    logits = model(hm, ih).detach()
    after = nb04.TinyAbstractor(w.tolist(), b.tolist())
    assert float(F.cross_entropy(after(hm, ih).detach(), labels)) == pytest.approx(nb04.STEP_LOSS_AFTER, abs=1e-6)
    wrong = {"nll_on_logits": [F.nll_loss(logits, labels)],
             "double_softmax": [F.cross_entropy(logits.softmax(dim=1), labels)],
             "sum": [F.cross_entropy(logits, labels, reduction="sum")],
             "labels_off_by_one": [F.cross_entropy(logits, (labels + 1) % 3), F.cross_entropy(logits, (labels - 1) % 3)]}
    assert set(wrong) == set(nb04.WRONG_LOSSES)
    for kind, values in wrong.items():
        assert [float(v) for v in values] == pytest.approx(nb04.WRONG_LOSSES[kind], abs=1e-6), kind
    assert torch.equal(labels, torch.tensor([0, 2, 1, 2]))


def _wrong_step(kind):
    """supervised_step with one of the usual mistakes."""
    import torch.nn.functional as F

    def supervised_step(model, optimizer, heightmaps, in_hands, labels):
        if kind != "no_train":
            model.train()
        if kind == "in_place":
            heightmaps.mul_(0.5)
        logits = model(heightmaps, in_hands)
        if kind == "double_softmax":
            logits = logits.softmax(dim=1)
        target = (labels + 1) % logits.shape[1] if kind == "off_by_one" else labels
        if kind == "wrong_dtype":
            target = labels.float()
        if kind == "nll":
            loss = F.nll_loss(logits, target)
        else:
            loss = F.cross_entropy(logits, target, reduction="sum" if kind == "sum" else "mean")
        if kind == "wrong_sign":
            loss = -loss
        if kind != "no_zero_grad":
            optimizer.zero_grad()
        loss.backward()
        if kind == "zero_between":
            optimizer.zero_grad()
        optimizer.step()
        if kind == "loss_after":
            return float(F.cross_entropy(model(heightmaps, in_hands), labels))
        return -float(loss.detach()) if kind == "wrong_sign" else float(loss.detach())

    return supervised_step


@pytest.mark.parametrize("kind, message", [
    ("no_train", "call model.train() first"), ("no_zero_grad", "optimizer.zero_grad() before"),
    ("zero_between", "did not change"), ("wrong_sign", "moved uphill"), ("nll", "F.nll_loss expects log-probabilities"),
    ("double_softmax", "softmax before F.cross_entropy"), ("sum", "you summed"), ("off_by_one", "shifted by one"),
    ("loss_after", "you returned the loss after it"), ("in_place", "changed heightmaps in place"),
    ("wrong_dtype", "dtype"),
])
def test_supervised_step_check_names_each_wrong_answer(kind, message):
    from leo_tutorial.checks import nb04

    result = nb04.check_supervised_step(_wrong_step(kind))
    assert not result.passed and message in result.message, (kind, result.message)


def test_supervised_step_reference_passes_and_trains_the_abstractor():
    from leo_tutorial.checks import nb04

    assert nb04.check_supervised_step(_library_step(), strict=True)
    with pytest.raises(AssertionError):
        nb04.check_supervised_step(_wrong_step("no_zero_grad"), strict=True)


def _td_variant(kind):
    """asr_td_target with one of the usual mistakes (kind), or right (None)."""
    import torch

    from leo_tutorial.networks import crop_patch

    def asr_td_target(nets, batch, gamma, patch_size):
        xy, theta = (nets.q_xy, nets.q_theta) if kind == "online" else (nets.target_xy, nets.target_theta)
        goal = None if kind == "no_goal" else batch["next_goal"]
        heightmap, in_hand = batch["next_heightmap"], batch["next_in_hand"]
        maps, features = xy(heightmap, in_hand, goal)
        holding = batch["next_holding"].long()
        if kind == "other_map":
            holding = 1 - holding
        chosen = maps[torch.arange(len(holding)), holding].flatten(1)
        flat, width = chosen.argmax(dim=1), maps.shape[-1]
        pixel = torch.stack([flat % width, flat // width] if kind == "swapped_axes" else [flat // width, flat % width], 1)
        values = theta(crop_patch(heightmap, pixel, patch_size), in_hand, features, goal)
        next_value = values.mean(dim=1) if kind == "mean_angles" else values.amax(dim=1)
        if kind == "xy_value":
            next_value = chosen.amax(dim=1)
        reward, done = batch["reward"], batch["done"]
        discount = 1.0 if kind == "no_gamma" else gamma
        keep = 1.0 if kind == "no_done" else done if kind == "done_inverted" else 1.0 - done
        y = reward + (-1.0 if kind == "wrong_sign" else 1.0) * discount * keep * next_value
        if kind == "float64":
            return y.double()
        if kind == "column":
            return y[:, None]
        if kind == "in_place":
            batch["done"].mul_(2.0)
        return y

    return asr_td_target


def test_asr_td_target_stored_values_are_the_librarys_and_the_wrong_answers():
    import torch

    from leo_tutorial.checks import nb06

    for key in nb06.TD_CASES:
        want = _library_target()(*nb06.td_case(*key))
        assert want.tolist() == pytest.approx(nb06.TD_TARGET[key], abs=1e-6), key
        assert _td_variant(None)(*nb06.td_case(*key)).tolist() == pytest.approx(nb06.TD_TARGET[key], abs=1e-6)
        judged = _judges().asr_td_target(*[None if v is None else v.numpy() for v in (
            nb06.td_case(*key)[1][k] for k in ("reward", "done", "next_heightmap", "next_in_hand", "next_holding",
                                               "next_goal"))], 0.9, 3)
        assert judged[0] == "torch.float32" and judged[1].tolist() == pytest.approx(nb06.TD_TARGET[key], abs=1e-6)
        for kind, values in nb06.TD_WRONG[key].items():
            got = _td_variant(kind)(*nb06.td_case(*key))
            assert got.tolist() == pytest.approx(values, abs=1e-6), (key, kind)
            assert not torch.allclose(got, want, atol=1e-5), (key, kind)
    assert set().union(*nb06.TD_WRONG.values()) == set(nb06.TD_WRONG_MESSAGES)


@pytest.mark.parametrize("kind, message", [
    ("online", "online networks"), ("other_map", "other primitive's map"), ("swapped_axes", "row and column swapped"),
    ("no_done", "not bootstrapped"), ("done_inverted", "other way round"), ("no_gamma", "discounted"),
    ("wrong_sign", "not subtracted"), ("mean_angles", "not the mean"), ("xy_value", "not the largest value of the Q_xy'"),
    ("no_goal", "next_goal"), ("float64", "float32"), ("column", "shape (4,)"), ("in_place", "in place"),
])
def test_asr_td_target_check_names_each_wrong_answer(kind, message):
    from leo_tutorial.checks import nb06

    result = nb06.check_asr_td_target(_td_variant(kind))
    assert not result.passed and message in result.message, (kind, result.message)
    assert nb06.check_asr_td_target(_td_variant(None), strict=True)
