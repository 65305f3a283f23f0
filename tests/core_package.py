"""``import closest_surface`` in the tests, as a user imports the library.

By default that is this source tree's ``core/`` under the package's name; with
``CLOSEST_SURFACE_INSTALLED=1`` it is whatever ``pip install`` put on the path (CI runs
the core tests so against the built wheel, and ``make mutate`` against its mutated copy).
"""

import importlib.util
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def use_source_unless_installed():
    if os.environ.get("CLOSEST_SURFACE_INSTALLED") == "1" or "closest_surface" in sys.modules:
        return
    spec = importlib.util.spec_from_file_location("closest_surface", ROOT / "core" / "__init__.py",
                                                  submodule_search_locations=[str(ROOT / "core")])
    sys.modules["closest_surface"] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sys.modules["closest_surface"])
