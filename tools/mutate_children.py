"""A pytest plugin for ``make mutate-addon``: lets mutmut's first pass see the functions
that the Blender processes launched by the tests call.

The command-line tests run the add-on in a child process. mutmut records which tests
reach which function in the test process only, so a function reached in a child would
count as reached by no test, and its mutants would be run against none (they are active
in the child: it inherits ``MUTANT_UNDER_TEST``). During that first pass this plugin puts
``mutate_site/`` on the children's path, whose ``sitecustomize`` writes the functions a
child reached to a file when it exits, and adds them to the test that launched it.
"""

import os
import tempfile
from pathlib import Path

import pytest

HITS = "MUTATE_CHILD_HITS"


def pytest_configure(config):
    if os.environ.get("MUTANT_UNDER_TEST") != "stats" or HITS in os.environ:
        return
    os.environ[HITS] = tempfile.mkdtemp(prefix="mutate-child-hits-")
    site = str(Path(__file__).with_name("mutate_site"))
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [site, os.environ.get("PYTHONPATH")]))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    yield
    folder = os.environ.get(HITS)
    if not folder:
        return
    from mutmut.state import state

    # Before mutmut's own teardown hook files this test's hits.
    for path in Path(folder).glob("*.hits"):
        state()._stats.update(path.read_text().split())
        path.unlink()
