"""Run in a fresh process: install the built zip into the bpy wheel's Blender through the
extension system, check it, disable and uninstall it, and print what was found as JSON.

Usage: python tests/project/install_zip.py ZIP   (BLENDER_USER_RESOURCES must point at a temporary folder)
"""

import json
import sys


def snapshot(bpy):
    """Everything an add-on can leave registered that Python can see."""
    handlers = {
        name: sorted(f"{getattr(h, '__module__', '')}.{getattr(h, '__name__', '')}" for h in getattr(bpy.app.handlers, name))
        for name in dir(bpy.app.handlers)
        if not name.startswith("_") and isinstance(getattr(bpy.app.handlers, name), list)
    }
    properties = {
        owner: sorted(p.identifier for p in getattr(bpy.types, owner).bl_rna.properties)
        for owner in ("Scene", "Object", "WindowManager", "Mesh", "SpaceView3D")
    }
    return {
        "types": sorted(name for name in dir(bpy.types)),
        "ops": sorted(dir(bpy.ops.closest_surface)),
        "handlers": handlers,
        "properties": properties,
    }


def main(zip_path):
    import bpy
    import addon_utils

    module = "bl_ext.user_default.closest_surface"
    before = snapshot(bpy)
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    enabled = module in bpy.context.preferences.addons
    installed = snapshot(bpy)
    addon_utils.disable(module, default_set=True)
    disabled_ok = module not in bpy.context.preferences.addons
    after_disable = snapshot(bpy)
    bpy.ops.extensions.package_uninstall(repo_index=_repo_index(bpy, "user_default"), pkg_id="closest_surface")
    after_uninstall = snapshot(bpy)
    import os

    directory = next(r.directory for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
    print("RESULT " + json.dumps({
        "enabled": enabled,
        "operators": installed["ops"],
        "new_types": sorted(set(installed["types"]) - set(before["types"])),
        "scene_properties": sorted(set(installed["properties"]["Scene"]) - set(before["properties"]["Scene"])),
        "disabled": disabled_ok,
        "left_after_disable": _difference(before, after_disable),
        "left_after_uninstall": _difference(before, after_uninstall),
        "files_left": os.path.exists(os.path.join(directory, "closest_surface")),
    }))


def _repo_index(bpy, module):
    return [r.module for r in bpy.context.preferences.extensions.repos].index(module)


def _difference(before, after):
    left = {}
    for key in ("types", "ops"):
        extra = sorted(set(after[key]) - set(before[key]))
        if extra:
            left[key] = extra
    for group in ("handlers", "properties"):
        for name, values in after[group].items():
            extra = sorted(set(values) - set(before[group].get(name, [])))
            if extra:
                left[f"{group}.{name}"] = extra
    return left


if __name__ == "__main__":
    main(sys.argv[1])
