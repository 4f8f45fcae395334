"""Test order for `pytest -n 2 --dist loadfile` (the README's command): the longest files first.

xdist's loadfile hands whole files to its two workers in collection order (pyproject's addopts
has `--no-loadscope-reorder`; by default xdist would sort the files by their number of tests), so
a file of several minutes collected last (the Ray sweep, the solutions' notebook run) would run
alone at the end while the other core idles: in a clean-clone CI run without this order the
3-test sweep file started last and ran alone for its last 4 minutes. Starting the longest first
(largest-first scheduling) is meant to keep both cores busy to the end; measured, it gained
nothing within the noise (tests 1,140 s without this order, 1,152 s with it, two clean-clone CI
runs of `bash .ci/run` on this machine), so it is kept only for its fairer worst case. The order below is from `pytest
--durations=60` on this 2-core machine; files not named keep their alphabetical place after
these. Order only: no test is skipped or changed, and a plain `pytest` (one process) runs the
same tests in this order too.
"""

LONGEST_FIRST = (
    "test_notebooks.py",          # every solution notebook under nbval, quick mode (5-8 min)
    "test_student_notebooks.py",  # every student notebook up to its exercises (5-7 min)
    "test_sweep.py",              # Ray sweep with a killed worker, then the same runs alone (4-5 min)
    "test_train.py",              # kill -9 and resume, snapshots, other abstractors (4-5 min)
    "test_grading_adversarial.py",
    "test_grading_robust.py",     # attacks graded through `leo grade`: three kernel fixtures (about 2.5 min)
    "test_checkpoints.py",
    "test_book.py",
    "test_grading.py",
    "test_networks.py",
    "test_envpool.py",
)


def pytest_configure(config):
    """``LEO_SLOW=1`` (pyproject's marker text) opts in to the ``extra`` checks too: it lifts addopts'
    ``-m 'not extra'`` when no other -m was given. The tiers: the fast one (``-m 'not slow and not
    extra'``, the edit loop), the slow one (``-m slow``); the README's command runs both."""
    import os

    if os.environ.get("LEO_SLOW") == "1" and config.option.markexpr == "not extra":
        config.option.markexpr = ""


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
