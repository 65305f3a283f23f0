"""The extension as users get it: a validated manifest, a zip built by Blender's own
builder, installed and removed cleanly through Blender's extension system."""

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import closest_surface as core

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def built_zip(bpy, tmp_path_factory):
    sys.path.insert(0, str(ROOT / "tools"))
    import build_dist

    return build_dist.build(tmp_path_factory.mktemp("dist"))


def test_manifest_says_what_the_extension_is():
    with open(ROOT / "blender_manifest.toml", "rb") as f:
        manifest = tomllib.load(f)
    assert manifest["id"] == "closest_surface"
    assert manifest["name"] == "Closest Surface"
    assert manifest["blender_version_min"] == "5.0.0"
    assert manifest["version"] == core.__version__  # a pickled structure records the core's
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert len(manifest["tagline"]) <= 64 and not manifest["tagline"].endswith(".")
    assert set(manifest.get("permissions", {})) <= {"files"}


def test_manifest_validates_with_blenders_validator(bpy):
    from bl_pkg import bl_extension_cli

    assert bl_extension_cli.cli_extension_handler(["validate", str(ROOT)]) == 0


def test_zip_holds_the_extension_and_nothing_else(built_zip):
    version = tomllib.loads((ROOT / "blender_manifest.toml").read_text())["version"]
    assert built_zip.name == f"closest_surface-{version}.zip"
    names = zipfile.ZipFile(built_zip).namelist()
    for required in ("blender_manifest.toml", "__init__.py", "README.md", "LICENSE", "addon/__init__.py", "core/__init__.py"):
        assert required in names
    tops = {name.split("/")[0] for name in names}
    assert tops <= {"blender_manifest.toml", "__init__.py", "README.md", "LICENSE", "addon", "core"}, tops
    assert not any("__pycache__" in name or name.endswith(".pyc") for name in names)


def test_zip_installs_enables_and_uninstalls_cleanly(built_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    run = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "project" / "install_zip.py"), str(built_zip)],
        env=env, capture_output=True, text=True, timeout=300,
    )
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert run.returncode == 0 and lines, run.stdout + run.stderr
    result = json.loads(lines[-1][len("RESULT "):])
    assert result["enabled"]
    assert {"snap"} <= set(result["operators"])
    assert "CLOSEST_SURFACE_OT_snap" in result["new_types"]
    assert result["scene_properties"] == ["closest_surface"]
    assert result["disabled"]
    assert result["left_after_disable"] == {}
    assert result["left_after_uninstall"] == {}
    assert not result["files_left"]


def test_tests_enable_the_extension_from_source(bpy):
    import blender_env

    assert blender_env.MODULE in bpy.context.preferences.addons
    module = sys.modules[blender_env.MODULE]
    assert Path(module.__file__).resolve() == (ROOT / "__init__.py").resolve()
