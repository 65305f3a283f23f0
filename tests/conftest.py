"""Test set-up: the core as the package ``closest_surface``, an isolated Blender profile,
and the rule that in CI (``CI=true``) a skipped test is a failure, so a missing install
step cannot hide."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tools"))
import blender_env  # noqa: E402
import core_package  # noqa: E402

core_package.use_source_unless_installed()

# Before any ``import bpy``: never touch the user's real Blender profile.
blender_env.isolate_profile()

IN_CI = os.environ.get("CI", "").lower() == "true"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if IN_CI and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"skipped in CI, which must run every test: {reason}"


@pytest.fixture(scope="session")
def bpy():
    """Blender (the bpy wheel) with Closest Surface enabled from this source tree."""
    bpy = pytest.importorskip("bpy", reason="the bpy 5.0.1 wheel is not installed (run make test)")
    blender_env.enable_from_source(ROOT)
    return bpy


@pytest.fixture
def scene(bpy):
    """An empty scene, fresh for each test, with the undo system started (tests that
    undo push their own step just before the operation they undo)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.ed.undo_push(message="empty scene")
    return bpy.context.scene
