"""Forget per-file state when another file is loaded."""

import bpy
from bpy.app.handlers import persistent

from . import surface


@persistent
def _on_load_post(*_args):
    surface.clear_cache()


def register():
    bpy.app.handlers.load_post.append(_on_load_post)


def unregister():
    if _on_load_post in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_on_load_post)
