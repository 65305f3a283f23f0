# SPDX-License-Identifier: GPL-3.0-or-later
"""Closest Surface: exact closest points on meshes for snapping, measuring and aligning.

Kept lazy: Blender imports this package to register it, pytest imports it while
collecting tests (where bpy may be missing), so ``addon`` is only imported here.
"""


def register():
    from . import addon

    addon.register()


def unregister():
    from . import addon

    addon.unregister()
