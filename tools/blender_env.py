"""Running Closest Surface inside the bpy wheel: an isolated profile and the extension
enabled from this source tree through a local extension repository (as Blender does)."""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

REPO_MODULE = "closest_surface_dev"
EXTENSION_ID = "closest_surface"
MODULE = f"bl_ext.{REPO_MODULE}.{EXTENSION_ID}"


def _temporary_folder(prefix):
    """A new folder under the system's temporary one, removed when this process exits
    (test and benchmark runs would otherwise leave one behind each)."""
    folder = tempfile.mkdtemp(prefix=prefix)
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def isolate_profile():
    """Point Blender at a temporary user folder; call before ``import bpy``. A child
    process inherits its parent's folder."""
    if "BLENDER_USER_RESOURCES" not in os.environ:
        os.environ["BLENDER_USER_RESOURCES"] = _temporary_folder("closest-surface-user-")


def enable_from_source(root=ROOT):
    """Register a local extension repository holding a link to ``root`` and enable it."""
    import bpy
    import addon_utils

    if MODULE in bpy.context.preferences.addons:
        return
    folder = Path(_temporary_folder("closest-surface-repo-"))
    (folder / EXTENSION_ID).symlink_to(Path(root).resolve(), target_is_directory=True)
    bpy.context.preferences.extensions.repos.new(
        name="Closest Surface (source)", module=REPO_MODULE, custom_directory=str(folder)
    )

    def fail(error):
        raise error

    addon_utils.enable(MODULE, default_set=True, handle_error=fail)
    assert MODULE in bpy.context.preferences.addons, f"{MODULE} did not enable"


def evaluated_arrays(obj):
    """An object's evaluated mesh as numpy: local vertices (v, 3) float32, triangles (m, 3) int32."""
    import bpy
    import numpy as np

    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        evaluated.to_mesh_clear()
    return co.reshape(-1, 3), tris.reshape(-1, 3)


def suzanne(level):
    """Blender's Suzanne with ``level`` Subdivision levels in an empty file (968 triangles
    at 0, four times more per level); returns its evaluated arrays."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    obj = bpy.context.object
    if level:
        obj.modifiers.new("Subdivision", 'SUBSURF').levels = level
    return evaluated_arrays(obj)


def subdivided_suzanne(level, name="Target", size=2.0):
    """A new empty file holding Suzanne subdivided ``level`` times with the subdivision
    applied (a mesh of 968 x 4**level triangles, none to evaluate each frame), as the
    object ``name``, which it returns."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add(size=size)
    obj = bpy.context.object
    obj.name = name
    obj.modifiers.new("Subdivision", 'SUBSURF').levels = level
    bpy.ops.object.modifier_apply(modifier="Subdivision")
    return obj
