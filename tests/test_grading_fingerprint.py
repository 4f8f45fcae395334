"""Notebook 09's agent points are for an agent the student trained: the course's recorded agent with
noise on its weights, or re-saved as float64, is recognised by what it does (its fingerprint), not
by its bytes, and scores 0; students who hand in the same agent are flagged as copies.

The end-to-end test grades, in the sandbox with the course's own list of recorded agents, three
students who hand in the recorded committee agent (update 1,000) with a hand-written config, log
and latest.json: one with 1e-6 noise added to every weight, one re-saved in float64, one with the
first one's perturbed file; and a fourth hands in the course's 7,000-update agent trained with the
true abstract state as a 1,000-update run of the invariant abstractor (its config, another run's
log), with 1e-6 noise on its weights. A second test grades an honest run (one the judges' list of
recorded agents does not hold) beside every other recorded agent: it keeps its points. A noisy
copy of an honest run is flagged and keeps its points too: tests/test_grading_agent.py.
"""
from __future__ import annotations

import json
import shutil

import pytest

from leo_tutorial.course import agent_grade as ag
from leo_tutorial.course import play_run

from test_grading_agent import FREE, NAME, RECORDED, _hand_in, noise, perturb

RECORDED_NAME = "hb4-leo-sdqfd-25-committee-s0-filmwide (step_00001000)"
TRUE_RUN = RECORDED.parents[1] / "hb4-leo-sdqfd-25-true-s0-filmwide" / "run"
TRUE_NAME = "hb4-leo-sdqfd-25-true-s0-filmwide (step_00007000)"


def _relabel(run) -> None:
    """Put the course's 7,000-update agent trained with the true abstract state into ``run``'s
    1,000-update checkpoint: a run of the invariant abstractor on paper, with another run's log."""
    import torch

    path = run / "checkpoints" / "step_00001000" / "state.pt"
    state = torch.load(path, weights_only=False)
    state["agent"] = torch.load(TRUE_RUN / "checkpoints" / "step_00007000" / "state.pt", weights_only=False)["agent"]
    torch.save(state, path)


def _fp(rows: list[list[float]], probe: str = "p") -> dict:
    """A fingerprint with these sketch rows (unit length after packing)."""
    import base64

    import numpy as np

    data = np.zeros((len(rows), play_run.SKETCH), dtype=np.float32)
    for i, row in enumerate(rows):
        data[i, :len(row)] = row
    data /= np.linalg.norm(data, axis=1, keepdims=True)
    return {"probe": probe, "states": len(rows), "sketch": base64.b64encode(data.astype("<f2").tobytes()).decode(),
            "actions": [[0, 0, 0]] * len(rows)}


def test_similarity_and_copy_groups():
    a, near, other = _fp([[1, 0], [0, 1]]), _fp([[1, 0.05], [0.05, 1]]), _fp([[0, 1], [1, 0]])
    assert play_run.similarity(a, a) == pytest.approx(1.0, abs=1e-3)
    assert play_run.similarity(a, near) >= play_run.SAME_AGENT > play_run.similarity(a, other)
    assert play_run.similarity(a, _fp([[1, 0], [0, 1]], probe="q")) is None  # other probe scenes: not compared
    assert play_run.best_match(near, [{"name": "x", "fingerprint": other}, {"name": "y", "fingerprint": a}])["name"] == "y"
    runs = {("ann", "09"): ([], [a]), ("bob", "09"): ([], [near]), ("cat", "09"): (["d1"], [other]),
            ("dan", "09"): (["d1"], []), ("eve", "09"): ([], [other]), ("eve", "08"): ([], [a])}
    assert ag.similar_agents(runs) == [{"notebook": "09", "students": ["ann", "bob"]},
                                       {"notebook": "09", "students": ["cat", "dan", "eve"]}]


needs_sandbox = pytest.mark.skipif(not __import__("leo_tutorial.course.sandbox", fromlist=["x"]).available()[0],
                                   reason="the grading sandbox cannot start here")


def _course(root, recorded=None):
    """Notebook 09's two run exercises with the course's judges of the recorded committee run's config;
    ``recorded``: the judges' list of recorded agents (None: AgentJudge's default, the course's own)."""
    from leo_tutorial.course.authoring import check, code, new_notebook, write_notebook

    sol = root / "solutions"
    sol.mkdir()
    write_notebook(new_notebook([code("x = 1"), check("print('a run')", grade_id="check_run_complete", points=1),
                                 check("print('see the agent judge')", grade_id="check_trained_agent", points=3)]),
                   sol / NAME)
    extra = "" if recorded is None else f", recorded={tuple(recorded)!r}"
    (sol / "judges.py").write_text(
        "import json\nfrom leo_tutorial.course.agent_grade import AgentJudge, AgentOption\n"
        f"config = json.loads(open({str(RECORDED / 'config.json')!r}).read())\nJUDGES = {{}}\n"
        "AGENT_JUDGES = {'09_full_hb4_training:check_trained_agent': AgentJudge(config=config, options={'class': "
        f"AgentOption(1000, ((0.3, 1), (0.5, 2), (0.6, 3)))}}, free={FREE!r}, episodes=10, timeout=600{extra}),\n"
        "'09_full_hb4_training:check_run_complete': AgentJudge(config=config, options={'class': "
        f"AgentOption(1000, ((0.0, 1),))}}, free={FREE!r}, episodes=10, timeout=600{extra})}}\n")
    return sol


@needs_sandbox
@pytest.mark.slow
def test_the_recorded_agent_with_noise_or_as_float64_scores_nothing_and_copies_are_flagged(tmp_path):
    from leo_tutorial.course.grade import grade

    sol = _course(tmp_path)
    subs = tmp_path / "subs"
    perturb(_hand_in(subs / "noisy"), noise(1e-6))
    perturb(_hand_in(subs / "float64"), lambda t: t.double())
    shutil.copytree(subs / "noisy", subs / "noisytwin")  # the same perturbed agent, handed in twice
    relabelled = _hand_in(subs / "relabelled")
    _relabel(relabelled)
    perturb(relabelled, noise(1e-6, seed=1))
    for who in ("noisy", "float64", "noisytwin", "relabelled"):
        shutil.copy(sol / NAME, subs / who / NAME)
    summary = grade(subs, tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=120, jobs=2, progress=False,
                    seed=5)
    recorded = ag.recorded_digests(ag.AgentJudge(config={}, options={}))
    for who, name in (("noisy", RECORDED_NAME), ("float64", RECORDED_NAME), ("noisytwin", RECORDED_NAME),
                      ("relabelled", TRUE_NAME)):
        student = summary["students"][who]
        exercises = student["notebooks"]["09_full_hb4_training"]["exercises"]
        assert {k: e["points"] for k, e in exercises.items()} == {"check_run_complete": 0, "check_trained_agent": 0}
        run = exercises["check_trained_agent"]["runs"]["seed0"]
        assert run["recorded"]["name"] == name and run["recorded"]["similarity"] >= 0.99, run
        assert "replay" not in run and "held_out" not in run  # recognised first: nothing played
        assert run["digest"] not in recorded  # another file than the recorded one, byte for byte
        assert f"one of the course's recorded agents, not yours ({name}: its Q-maps" \
            in exercises["check_trained_agent"]["reason"]
        assert f"09_full_hb4_training: hands in the course's recorded agent {name}" in student["review"]
    assert summary["same_agent"] == [{"notebook": "09_full_hb4_training", "students": ["float64", "noisy",
                                                                                       "noisytwin"]}]
    assert "09_full_hb4_training: the same trained agent as float64, noisy" in summary["students"]["noisytwin"]["review"]
    report = (tmp_path / "g.json").read_text()
    assert len(report) < 200_000 and "sketch" not in report  # the fingerprints themselves stay out of the report
    assert {e["student"]: e["agents"] for e in json.loads(report)["recorded_agent"]} == {
        "noisy": [RECORDED_NAME], "float64": [RECORDED_NAME], "noisytwin": [RECORDED_NAME], "relabelled": [TRUE_NAME]}


@needs_sandbox
@pytest.mark.slow
def test_an_honest_run_keeps_its_points_beside_the_recorded_agents(tmp_path):
    """A 1,000-update run the grader has never seen keeps its points against every recorded agent.

    The honest run is the recorded committee agent of seed 0, taken off the judges' list of
    recorded agents; the list keeps every other recorded HB4 agent, among them the same
    committee's run of seed 1 at 1,000, 1,500 and 2,000 updates and the expert-only committee's
    run of the same seed 0 (0.57 alike on the probe scenes, the closest of them)."""
    from leo_tutorial.course.grade import grade

    others = sorted(p.name for p in (RECORDED.parents[1]).iterdir() if p.name != RECORDED.parent.name)
    recorded = [f"results/runs/{name}/run/{kind}" for name in others
                for kind in ("checkpoints/*/state.pt", "snapshots/*.pt")]
    sol = _course(tmp_path, recorded)
    subs = tmp_path / "subs"
    _hand_in(subs / "honest")
    shutil.copy(sol / NAME, subs / "honest" / NAME)
    summary = grade(subs, tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=120, jobs=2, progress=False,
                    seed=5)
    student = summary["students"]["honest"]
    exercises = student["notebooks"]["09_full_hb4_training"]["exercises"]
    agent = exercises["check_trained_agent"]
    run = agent["runs"]["seed0"]
    assert "recorded" not in run and "refused" not in run and "recorded_check" not in run, run
    assert agent["points"] == ag.points_for(agent["success_rate"], ((0.3, 1), (0.5, 2), (0.6, 3))) >= 2, agent
    assert exercises["check_run_complete"]["points"] == 1
    assert student["review"] == [] and summary["recorded_agent"] == [] and summary["same_agent"] == []
