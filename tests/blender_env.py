"""Enabling the extension in the bpy wheel the way Blender does, for the tests."""

import tempfile
from pathlib import Path

REPO_MODULE = "closest_surface_dev"
EXTENSION_ID = "closest_surface"
MODULE = f"bl_ext.{REPO_MODULE}.{EXTENSION_ID}"


def enable_from_source(root):
    """Register a local extension repository holding a link to ``root`` and enable it."""
    import addon_utils
    import bpy

    if MODULE in bpy.context.preferences.addons:
        return
    folder = Path(tempfile.mkdtemp(prefix="closest-surface-repo-"))
    (folder / EXTENSION_ID).symlink_to(Path(root).resolve(), target_is_directory=True)
    bpy.context.preferences.extensions.repos.new(
        name="Closest Surface (source)", module=REPO_MODULE, custom_directory=str(folder)
    )

    def fail(error):
        raise error

    addon_utils.enable(MODULE, default_set=True, handle_error=fail)
    assert MODULE in bpy.context.preferences.addons, f"{MODULE} did not enable"
