"""``leo`` starts quickly and quietly: its parser imports no torch, escnn or pybullet, pybullet's
banner never reaches the output, and every flag's help says what it does. (How quick is
measured, not asserted: ``python benchmarks/cli_startup.py``.)"""
from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "escnn", "pybullet", "nbformat", "matplotlib", "scipy")


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)


def test_the_parser_imports_no_heavy_module():
    result = _python("import sys, json\n"
                     "from leo_tutorial.cli import build_parser\n"
                     "build_parser()\n"
                     "import leo_tutorial, leo_tutorial.training, leo_tutorial.training.config\n"
                     f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})))")
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout) == []


def test_pybullet_banner_stays_off_stdout_and_stderr_and_other_output_gets_through():
    result = _python("import os, leo_tutorial, pybullet\n"
                     "from leo_tutorial.env._imports import banner_dropped\n"
                     "with banner_dropped():\n"
                     "    os.write(1, b'kept out\\n'); os.write(2, b'kept err\\npybullet build time: x\\n')\n"
                     "print(pybullet.isConnected())")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout == "kept out\n0\n" and result.stderr == "kept err\n"
    env = subprocess.run([sys.executable, "-c", "import leo_tutorial.env as e; e.make_env('BS').close()"],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert env.returncode == 0 and "pybullet build time" not in env.stdout + env.stderr, env.stderr[-2000:]


def test_lazy_packages_keep_every_public_name():
    import leo_tutorial.env as env
    import leo_tutorial.training as training
    import leo_tutorial.training.evaluate  # noqa: F401  (the submodule shares a name with its function)

    for package in (env, training):
        assert set(package.__all__) <= set(dir(package))
        for name in package.__all__:
            assert getattr(package, name) is not None
    from leo_tutorial.training import evaluate

    assert callable(evaluate) and evaluate is training.evaluate and evaluate.__module__ == "leo_tutorial.training.evaluate"
    import leo_tutorial.train as train_names

    assert all(getattr(train_names, name) is getattr(training, name) for name in training.__all__)


def test_every_train_config_field_has_a_flag_help():
    from leo_tutorial.cli.training import TRAIN_FLAG_HELP
    from leo_tutorial.training.config import TrainConfig

    fields = [f.name for f in dataclasses.fields(TrainConfig)]
    assert sorted(set(fields) - set(TRAIN_FLAG_HELP)) == [], "write a help text in TRAIN_FLAG_HELP for these"
    assert sorted(set(TRAIN_FLAG_HELP) - set(fields)) == [], "help texts of fields TrainConfig no longer has"
    assert all(len(TRAIN_FLAG_HELP[f]) > 15 for f in fields)


def _actions(parser: argparse.ArgumentParser, path: str = "leo"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _actions(sub, f"{path} {name}")
        elif not isinstance(action, argparse._HelpAction):
            yield path, action


def test_every_flag_says_what_it_does():
    from leo_tutorial.cli import build_parser

    vague = [f"{path} {action.option_strings or action.dest}" for path, action in _actions(build_parser())
             if not action.help or action.help.lower().startswith("default")]
    assert vague == [], "give these a help text that says what they do"


def test_the_choices_the_cli_checks_without_torch_are_the_librarys():
    from leo_tutorial.agent import ABSTRACTOR_KINDS, AGENT_KINDS, AGENT_NAMES, HDQN_REWARDS
    from leo_tutorial.cli.course import READ_TIMEOUT_SHOWN
    from leo_tutorial.cli.training import FLAT_AGENTS, TORCH_FREE_CHOICES
    from leo_tutorial.course.reading import READ_TIMEOUT
    from leo_tutorial.networks import PRESETS

    assert TORCH_FREE_CHOICES == {"agent": AGENT_NAMES, "abstractor": ABSTRACTOR_KINDS, "hdqn_reward": HDQN_REWARDS,
                                  "preset": tuple(PRESETS)}
    assert FLAT_AGENTS == tuple(name for name, (family, _) in AGENT_KINDS.items() if family == "flat")
    assert READ_TIMEOUT_SHOWN == f"{READ_TIMEOUT:g} s"


def test_argument_errors_come_before_any_heavy_import(tmp_path):
    """A misspelt choice, a bad number and a missing file: exit 2 and one line, and (run with
    ``-X importtime``) no torch imported on the way."""
    for args, words in ((["train", "--agent", "led"], "--agent led: choose one of dqn"),
                        (["train", "--updates", "many"], "'many': give a whole number"),
                        (["train", "--abstractor", "cnn"], "--abstractor cnn needs --abstractor-path"),
                        (["train", "--updates", "0", "--out", str(tmp_path / "r")], "updates=0 must be a positive int"),
                        (["train", "--epsilon-end", "0.9", "--out", str(tmp_path / "r")], "need 0 <= epsilon_end"),
                        (["eval", str(tmp_path / "nothing.pt")], "nothing.pt does not exist")):
        result = subprocess.run([sys.executable, "-X", "importtime", "-m", "leo_tutorial.cli", *args], cwd=REPO,
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 2 and words in result.stderr, result.stderr[-2000:]
        imported = {line.split("|")[-1].strip().split(".")[0] for line in result.stderr.splitlines()
                    if line.startswith("import time:")}
        assert not imported & set(HEAVY), sorted(imported & set(HEAVY))
