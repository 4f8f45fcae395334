"""The course's training API under the name notebooks 07-09 and the README import:
``from leo_tutorial.train import TrainConfig, train, resume, load_agent, read_log, ...``.

It holds no code: every name is :mod:`leo_tutorial.training`'s (the loop in
``training/loop.py``, the config in ``training/config.py``, ...). It stays so that the lessons'
executed book copies, and the students' notebooks, keep working unchanged.
"""
from leo_tutorial.training import *  # noqa: F401,F403
from leo_tutorial.training import __all__  # noqa: F401
