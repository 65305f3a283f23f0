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


def public_callables():
    """Every public function of the API and every public method and property of its
    classes (their own and what they inherit from the core), by qualified name."""
    import inspect

    seen = {}
    for name in closest_surface.__all__:
        value = getattr(closest_surface, name)
        if inspect.isfunction(value):
            seen[value.__qualname__] = value
        elif inspect.isclass(value):
            for cls in value.__mro__:
                if not cls.__module__.startswith("closest_surface"):
                    continue
                for attribute, member in vars(cls).items():
                    if attribute.startswith("_") and attribute != "__init__":
                        continue
                    member = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                    if inspect.isfunction(member) and member.__module__.startswith("closest_surface"):
                        seen[member.__qualname__] = member
    return seen


def test_the_public_api_is_type_hinted_and_marked_typed():
    import inspect
    import typing

    callables = public_callables()
    assert {"SearchStructure.closest_points", "SearchStructure.k_closest", "closest_points_on_triangles",
            "align", "ClosestPoints.reshaped"} <= set(callables)
    missing = []
    for name, function in callables.items():
        signature = inspect.signature(function)
        hints = typing.get_type_hints(function)  # every annotation resolves
        for parameter in list(signature.parameters.values())[1 if "." in name else 0:]:
            if parameter.name not in hints:
                missing.append(f"{name}({parameter.name})")
        if "return" not in hints:
            missing.append(f"{name} -> ?")
    assert not missing, missing
    assert (Path(closest_surface.__file__).parent / "py.typed").exists()
