"""A dask worker preload for the tests: ``import closest_surface`` in the worker
processes resolves as in the tests (this source tree, or the installed package with
``CLOSEST_SURFACE_INSTALLED=1``), so that the structures they are sent unpickle."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import core_package  # noqa: E402

core_package.use_source_unless_installed()
