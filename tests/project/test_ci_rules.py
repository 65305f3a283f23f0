"""In CI a skipped test is a failure; outside CI it stays a skip."""

import shutil
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]


@pytest.mark.parametrize("ci, outcome", [("true", "failed"), ("", "skipped")])
def test_skips_fail_in_ci(pytester, monkeypatch, ci, outcome):
    tests = Path(__file__).resolve().parents[1]
    for name in ("conftest.py", "core_package.py"):
        shutil.copy(tests / name, pytester.path / name)
    for folder in ("tools", "core"):
        shutil.copytree(tests.parent / folder, pytester.path.parent / folder, dirs_exist_ok=True)
    pytester.makepyfile(test_skipping="import pytest\n\ndef test_needs_something():\n    pytest.skip('missing dependency')\n")
    monkeypatch.setenv("CI", ci)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(**{outcome: 1})
