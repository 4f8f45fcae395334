"""The test tiers: ``extra`` checks are left out by default, and ``LEO_SLOW=1`` (or ``-m extra``) brings them in;
the fast tier is ``-m 'not slow and not extra'``.

Run on a two-test folder that uses this repository's conftest.py and the same ``addopts``."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _collected(folder: Path, env_slow: str | None, *args) -> set[str]:
    env = {k: v for k, v in os.environ.items() if k != "LEO_SLOW"}
    if env_slow is not None:
        env["LEO_SLOW"] = env_slow
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
                         cwd=folder, env=env, capture_output=True, text=True, timeout=120)
    return {line.split("::")[-1] for line in out.stdout.splitlines() if "::" in line}


def test_slow_tests_are_opt_in(tmp_path):
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    slow: tier\n    extra: long\n"
                                         "addopts = -m 'not extra'\n")
    (tmp_path / "test_two.py").write_text("import pytest\n\ndef test_quick():\n    pass\n\n"
                                          "@pytest.mark.slow\ndef test_tier():\n    pass\n\n"
                                          "@pytest.mark.extra\ndef test_long():\n    pass\n")
    assert _collected(tmp_path, None) == {"test_quick", "test_tier"} == _collected(tmp_path, "0")
    assert _collected(tmp_path, "1") == {"test_quick", "test_tier", "test_long"}
    assert _collected(tmp_path, None, "-m", "extra") == {"test_long"} == _collected(tmp_path, "1", "-m", "extra")
    assert _collected(tmp_path, None, "-m", "not slow and not extra") == {"test_quick"}
    assert _collected(tmp_path, None, "-m", "slow") == {"test_tier"}
