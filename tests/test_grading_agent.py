"""Notebook 09 graded on the agent the student trained (leo_tutorial.course.agent_grade).

The good agent is the course's recorded committee agent at update 1,000 (its weights are in
results/runs/), handed in as a student's run of an option that matches its settings; a
test-local judges file accepts it (and does not list it as a recorded agent). The same folder
with random weights, a hand-written log, or a checkpoint that is a link scores 0; a copy, byte
for byte or with noise on its weights, keeps its points and is flagged; the course's own judges
refuse the recorded agent's weights as not the student's (tests/test_grading_fingerprint.py
grades that, and its noisy and re-saved copies, end to end).
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import pytest

from leo_tutorial.course import agent_grade as ag

REPO = Path(__file__).resolve().parents[1]
RECORDED = REPO / "results" / "runs" / "hb4-leo-sdqfd-25-committee-s0-filmwide" / "run"
FREE = ("seed", "out", "progress", "threads", "async_envs", "abstractor", "abstractor_path", "outlier_detector")
NAME = "09_full_hb4_training.ipynb"


def _hand_in(student: Path, seed_folder: str = "seed0", state: bool = True) -> Path:
    """The recorded agent's run folder as notebook 09 leaves a 1,000-update run: config cut to its
    checkpoint, the log, latest.json and the checkpoint's state.pt (no replay buffer)."""
    run = student / "runs" / "hb4" / seed_folder
    (run / "checkpoints" / "step_00001000").mkdir(parents=True)
    config = json.loads((RECORDED / "config.json").read_text())
    config.update(updates=1000, epsilon_decay_updates=500, out=f"runs/hb4/{seed_folder}")
    (run / "config.json").write_text(json.dumps(config))
    shutil.copy(RECORDED / "log.jsonl", run / "log.jsonl")
    shutil.copy(RECORDED / "checkpoints" / "latest.json", run / "checkpoints" / "latest.json")
    if state:
        shutil.copy(RECORDED / "checkpoints" / "step_00001000" / "state.pt", run / "checkpoints" / "step_00001000")
    (student / NAME).write_text("{}")
    return run


def _judge(recorded=()):
    config = json.loads((RECORDED / "config.json").read_text())
    return ag.AgentJudge(config=config, options={"class": ag.AgentOption(1000, ((0.3, 1), (0.5, 2), (0.6, 3)))},
                         free=FREE, episodes=10, timeout=600, recorded=recorded)


def perturb(run: Path, change) -> None:
    """Apply ``change`` to every floating-point tensor of the checkpoint's agent weights (noise, another dtype)."""
    import torch

    path = run / "checkpoints" / "step_00001000" / "state.pt"
    state = torch.load(path, weights_only=False)

    def walk(value):
        if isinstance(value, dict):
            return {k: walk(v) for k, v in value.items()}
        return change(value) if isinstance(value, torch.Tensor) and value.is_floating_point() else value

    state["agent"] = walk(state["agent"])
    torch.save(state, path)


def noise(scale: float, seed: int = 0):
    """A ``perturb`` change: Gaussian noise of standard deviation ``scale``, from a generator of ``seed``."""
    import torch

    generator = torch.Generator().manual_seed(seed)
    return lambda t: t + scale * torch.randn(t.shape, generator=generator, dtype=t.dtype)


def _random_weights(run: Path) -> None:
    """Replace the checkpoint's agent weights by a fresh, untrained agent's (same shapes)."""
    import torch

    from leo_tutorial.agent import make_agent
    from leo_tutorial.train import TrainConfig

    path = run / "checkpoints" / "step_00001000" / "state.pt"
    state = torch.load(path, weights_only=False)
    config = TrainConfig(**json.loads((run / "config.json").read_text()))
    torch.manual_seed(123)
    fresh = make_agent(config.agent, config.task, config.network_preset(), config.demos, config.abstractor,
                       config.abstractor_path, config.hdqn_reward, config.equivariant)
    state["agent"] = fresh.state_dict()
    torch.save(state, path)


def test_reading_refuses_what_is_not_the_course_run(tmp_path):
    judge = _judge()
    run = _hand_in(tmp_path / "alice")
    assert ag.read_run(run, judge)["option"] == "class"
    bad = {"hand-written, no checkpoint": lambda r: (r / "checkpoints" / "step_00001000" / "state.pt").unlink(),
           "linked state": lambda r: ((r / "checkpoints" / "step_00001000" / "state.pt").unlink(),
                                      os.symlink(RECORDED / "checkpoints" / "step_00001000" / "state.pt",
                                                 r / "checkpoints" / "step_00001000" / "state.pt")),
           "linked checkpoints folder": lambda r: (shutil.rmtree(r / "checkpoints"),
                                                   os.symlink(RECORDED / "checkpoints", r / "checkpoints")),
           "shorter run": lambda r: (r / "log.jsonl").write_text(
               "\n".join((RECORDED / "log.jsonl").read_text().splitlines()[:2]) + "\n"),
           "another option": lambda r: (r / "config.json").write_text(json.dumps(
               dict(json.loads((r / "config.json").read_text()), demos=5))),
           "perfect labels": lambda r: (r / "config.json").write_text(json.dumps(
               dict(json.loads((r / "config.json").read_text()), abstractor="true"))),
           "someone's abstractor": lambda r: (r / "config.json").write_text(json.dumps(
               dict(json.loads((r / "config.json").read_text()), abstractor_path="/home/x/mine.pt"))),
           "deep json": lambda r: (r / "config.json").write_text("[" * 30_000 + "]" * 30_000)}
    expected = {"hand-written, no checkpoint": "no checkpoints/step_00001000/state.pt",
                "linked state": "not a regular file", "linked checkpoints folder": "is a link",
                "shorter run": "does not reach update 1000",
                "another option": "demos=5", "perfect labels": "learned abstractor",
                "someone's abstractor": "'mine.pt' is not one of the course's files",
                "deep json": "config.json is not readable JSON"}
    for k, (what, spoil) in enumerate(bad.items()):
        run = _hand_in(tmp_path / f"s{k}")
        spoil(run)
        with pytest.raises(ag.RunRefused, match=expected[what].replace("(", r"\(")):
            ag.read_run(run, judge)
    assert ag.points_for(0.55, ((0.3, 1), (0.5, 2), (0.6, 3))) == 2
    assert ag.points_for(0.1, ((0.3, 1),)) == 0


def test_a_run_is_not_scored_when_the_recorded_agents_could_not_be_fingerprinted(tmp_path, monkeypatch):
    """Fingerprinting the recorded agents has its own time limit; when it runs over, no run is scored on
    a check that did not run: each is refused, with what to do, and nothing is played."""
    calls = []

    def player(job, files, folders, timeout, *args):
        calls.append((sorted(job), timeout))
        return {"error": f"playing it ran over the grader's {timeout:g} s"}

    monkeypatch.setattr(ag, "_run_player", player)
    monkeypatch.setattr(ag, "_RECORDED_FP", {})
    judge = dataclasses.replace(_judge(recorded=ag.AgentJudge.recorded), fingerprint_timeout=7.0)
    student = tmp_path / "alice"
    _hand_in(student)
    result = ag.grade_agent(judge, student / NAME, student, 3, seed=1, sandboxed=False)
    assert calls == [(["agents"], 7.0)]  # the recorded agents only, under their own limit: nothing else played
    assert result["points"] == 0
    refused = result["runs"]["seed0"]["refused"]
    assert "could not fingerprint the course's recorded agents (playing it ran over the grader's 7 s)" in refused
    assert "fingerprint_timeout" in refused and "not scored" in result["reason"]


@pytest.mark.skipif(not __import__("leo_tutorial.course.sandbox", fromlist=["x"]).available()[0],
                    reason="the grading sandbox cannot start here")
@pytest.mark.slow
def test_leo_grade_scores_the_trained_agent_and_not_random_weights_a_forged_log_or_a_copy(tmp_path):
    """``grade()`` end to end, in the sandbox: each student hands in notebook 09 with runs/hb4/seed0/
    beside it. The trained agent scores on grader-drawn held-out episodes after its log's last
    evaluation replays; the same folder with random weights, or a hand-written log without weights,
    scores 0 with the reason; a classmate's copy is flagged for review; the course's own recorded
    agent is known to the default judge (and refused there). A flat file beside the folders is nobody's;
    a copy with 1e-6 noise on its weights is flagged with the others and keeps its points."""
    from leo_tutorial.course.authoring import check, code, new_notebook, write_notebook
    from leo_tutorial.course.grade import grade

    sol = tmp_path / "solutions"
    sol.mkdir()
    write_notebook(new_notebook([code("x = 1"), check("print('a run')", grade_id="check_run_complete", points=1),
                                 check("print('see the agent judge')", grade_id="check_trained_agent", points=3)]),
                   sol / NAME)
    (sol / "judges.py").write_text(
        "import json\nfrom leo_tutorial.course.agent_grade import AgentJudge, AgentOption\n"
        f"config = json.loads(open({str(RECORDED / 'config.json')!r}).read())\nJUDGES = {{}}\n"
        "AGENT_JUDGES = {'09_full_hb4_training:check_trained_agent': AgentJudge(config=config, options={'class': "
        f"AgentOption(1000, ((0.3, 1), (0.5, 2), (0.6, 3)))}}, free={FREE!r}, episodes=10, timeout=600, recorded=()),\n"
        "'09_full_hb4_training:check_run_complete': AgentJudge(config=config, options={'class': "
        f"AgentOption(1000, ((0.0, 1),))}}, free={FREE!r}, episodes=10, timeout=600, recorded=())}}\n")
    subs = tmp_path / "subs"
    _hand_in(subs / "good")
    shutil.copytree(subs / "good", subs / "copier")
    shutil.copytree(subs / "good", subs / "noisycopier")
    perturb(subs / "noisycopier" / "runs" / "hb4" / "seed0", noise(1e-6))
    shutil.copytree(subs / "good", subs / "random")
    _random_weights(subs / "random" / "runs" / "hb4" / "seed0")
    _hand_in(subs / "forged", state=False)
    (subs / f"flat__{NAME}").write_text((sol / NAME).read_text())
    for who in ("good", "copier", "noisycopier", "random", "forged"):
        shutil.copy(sol / NAME, subs / who / NAME)
    summary = grade(subs, tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=120, jobs=2, progress=False,
                    seed=5)
    ex = {who: summary["students"][who]["notebooks"]["09_full_hb4_training"]["exercises"]["check_trained_agent"]
          for who in summary["students"]}
    assert ex["good"]["runs"]["seed0"]["replay"] == {"success_rate": 1.0, "episodes": 20}, ex["good"]
    assert ex["good"]["points"] == ag.points_for(ex["good"]["success_rate"], ((0.3, 1), (0.5, 2), (0.6, 3))) >= 2
    assert ex["copier"]["points"] == ex["good"]["points"]  # the same agent, the same seeds: the same play
    assert any("the same trained agent as good" in r for r in summary["students"]["copier"]["review"])
    # a copy with noise on its weights: other bytes, the same agent -- flagged with both, its points stand
    assert ex["noisycopier"]["points"] == ex["good"]["points"]
    assert ex["noisycopier"]["runs"]["seed0"]["digest"] != ex["good"]["runs"]["seed0"]["digest"]
    assert {"notebook": "09_full_hb4_training", "students": ["copier", "good", "noisycopier"]} in summary["same_agent"]
    assert summary["students"]["good"]["review"] == ["09_full_hb4_training: the same trained agent as copier, "
                                                     "noisycopier"]
    assert summary["students"]["random"]["review"] == []
    assert ex["random"]["points"] == 0 and "does not replay the log" in ex["random"]["reason"]
    assert "held_out" not in ex["random"]["runs"]["seed0"]
    assert ex["forged"]["points"] == 0 and "no checkpoints/step_00001000/state.pt" in ex["forged"]["reason"]
    assert "flat" not in summary["students"] and any(  # a notebook beside the folders is nobody's
        i["student"] is None and i["path"].endswith(f"flat__{NAME}") for i in summary["ignored"])
    assert summary["exercises"]["09_full_hb4_training:check_trained_agent"]["judged"]
    complete = {who: summary["students"][who]["notebooks"]["09_full_hb4_training"]["exercises"]["check_run_complete"]
                for who in summary["students"]}
    assert {who: r["points"] for who, r in complete.items()} == {"good": 1, "copier": 1, "noisycopier": 1,
                                                                  "random": 0, "forged": 0}
    assert complete["good"]["runs"] == ex["good"]["runs"]  # the same play (played once for both exercises)
    # the course's judges know the recorded agent's weights (a student handing them in scores 0)
    assert ex["good"]["runs"]["seed0"]["digest"] in ag.recorded_digests(_judge(recorded=ag.AgentJudge.recorded))
