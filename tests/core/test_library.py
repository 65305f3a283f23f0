"""The core as the library users install: ``import closest_surface`` is the package asked
for (the wheel, in CI's numpy-2 run), with the API at its top level, and never imports bpy."""

import os
import subprocess
import sys
from pathlib import Path

import closest_surface

ROOT = Path(__file__).resolve().parents[2]


def test_the_package_is_the_installed_one_or_this_source_tree_as_asked():
    path = Path(closest_surface.__file__).resolve()
    if os.environ.get("CLOSEST_SURFACE_INSTALLED") == "1":
        assert "site-packages" in path.parts, f"{path}: the installed package was asked for, not the source tree"
        assert (path.parent / "py.typed").exists()
    else:
        assert path == ROOT / "core" / "__init__.py"


def test_the_top_level_is_the_api():
    for name in ("CovarianceTree", "SphereOctree", "BucketGrid", "SphereSearch", "LinearSearch",
                 "closest_points_on_triangles", "align", "hausdorff", "distance_statistics", "__version__"):
        assert name in closest_surface.__all__ and hasattr(closest_surface, name), name


def test_importing_it_never_imports_bpy():
    script = ("import sys; sys.path.insert(0, sys.argv[1]); import core_package; "
              "core_package.use_source_unless_installed(); import closest_surface; "
              "closest_surface.CovarianceTree([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).closest_points([[0, 0, 1]]); "
              "print(sorted(m for m in sys.modules if m.split('.')[0] in {'bpy', 'mathutils', 'bmesh'}))")
    run = subprocess.run([sys.executable, "-c", script, str(ROOT / "tests")], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": ""})
    assert run.stdout.strip() == "[]"
