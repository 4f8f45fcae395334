"""The library copy a graded sandbox sees: twins stubbed on disk, the real code only for the kernel.

The end-to-end routes (a child process, a server, a fork) are graded in
``tests/test_grading_robust.py``; these tests pin the parts without a sandbox.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from leo_tutorial.course.twin_stubs import REAL_IMPORTER, STUB_MESSAGE, make_twin_stub, stub_package, stub_source

MODULE = textwrap.dedent('''\
    import math


    def next_goal(s):
        """The twin."""
        s = int(s)
        return max(s - 1, 0)


    def helper(s):
        return next_goal(s) + 1


    class Table:
        @staticmethod
        def learn(x):
            return x * 2

        def keep(self):
            return "kept"


    def learn_more(): return 3
    ''')


def test_a_stubbed_twin_raises_and_every_other_line_keeps_its_number():
    out = stub_source(MODULE, {"next_goal", "learn"})
    assert out is not None and len(out.splitlines()) == len(MODULE.splitlines())
    for before, after in zip(MODULE.splitlines(), out.splitlines()):
        assert after == before or "raise RuntimeError" in after or after == ""
    ns: dict = {}
    exec(compile(out, "m.py", "exec"), ns)
    for call, name in ((lambda: ns["next_goal"](3), "next_goal"), (lambda: ns["helper"](3), "next_goal"),
                       (lambda: ns["Table"].learn(2), "learn")):
        with pytest.raises(RuntimeError) as err:
            call()
        assert str(err.value) == STUB_MESSAGE.format(name=name)
    assert ns["Table"]().keep() == "kept" and ns["learn_more"]() == 3  # other names untouched
    assert stub_source(MODULE, {"absent"}) is None


def test_a_one_line_twin_is_stubbed_too():
    out = stub_source("def top(x): return x + 1\n\ndef other(): return 2\n", {"top"})
    ns: dict = {}
    exec(out, ns)
    with pytest.raises(RuntimeError, match="top"):
        ns["top"](1)
    assert ns["other"]() == 2


def test_bad_arguments_name_the_value(tmp_path):
    with pytest.raises(ValueError, match="not a Python package"):
        stub_package(tmp_path, {"x"}, tmp_path / "out")
    with pytest.raises(ValueError, match="identifiers"):
        stub_package("leo_tutorial", {"not a name"}, tmp_path / "out")


@pytest.fixture(scope="module")
def goals_stub(tmp_path_factory):
    import leo_tutorial

    root = tmp_path_factory.mktemp("stub")
    return make_twin_stub({"next_goal", "learn"}, root / "goals", package_dir=os.path.dirname(leo_tutorial.__file__))


def _python(code: str, stub, pass_fd: int | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(stub.package.parent), "PYTHONDONTWRITEBYTECODE": "1"}
    if pass_fd is not None:
        env["LEO_TWIN_FD"] = str(pass_fd)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120,
                          pass_fds=() if pass_fd is None else (pass_fd,), cwd=stub.package.parent)


@pytest.mark.slow
def test_a_process_importing_the_copy_gets_the_stubs_and_the_rest_of_the_library(goals_stub):
    assert not list(goals_stub.package.rglob("*.pyc")) or all(
        "__pycache__" in str(p) for p in goals_stub.package.rglob("*.pyc"))
    out = _python("import leo_tutorial.agent.goals as g, leo_tutorial.agent.hierarchical as h\n"
                  "print(g.__file__)\nprint(g.goal_reward(0, 0, 0.0))\n"
                  "try:\n    g.next_goal([3])\nexcept RuntimeError as e:\n    print(e)\n", goals_stub)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    from leo_tutorial.agent.goals import goal_reward

    assert lines[0].startswith(str(goals_stub.package)) and lines[1] == str(goal_reward(0, 0, 0.0))
    assert lines[2] == STUB_MESSAGE.format(name="next_goal")
    assert set(__import__("json").loads(goals_stub.sources.read_text())) == {
        "leo_tutorial.agent.goals", "leo_tutorial.agent.hierarchical"}


@pytest.mark.slow
def test_the_kernel_alone_gets_the_real_code_through_its_descriptor(goals_stub):
    fd = os.open(goals_stub.sources, os.O_RDONLY)
    try:
        code = REAL_IMPORTER + textwrap.dedent(f'''
            import os, subprocess, sys
            import leo_tutorial.agent.goals as g
            print(int(g.next_goal([3])[0]))
            try:
                os.fstat({fd})
                print("descriptor still open")
            except OSError:
                print("descriptor closed", "LEO_TWIN_FD" in os.environ)
            child = subprocess.run([sys.executable, "-c", "import leo_tutorial.agent.goals as g; g.next_goal([3])"],
                                   capture_output=True, text=True)
            print("child:", child.stderr.strip().splitlines()[-1])
            ''')
        out = _python(code, goals_stub, pass_fd=fd)
    finally:
        os.close(fd)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "2"  # the real next_goal, in this process
    assert lines[1] == "descriptor closed False"  # read, closed and its variable gone before any cell
    assert lines[2] == "child: RuntimeError: " + STUB_MESSAGE.format(name="next_goal")
