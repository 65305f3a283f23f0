"""Forget per-file state when another file is loaded; restore the overlay after it."""

import bpy
from bpy.app.handlers import persistent

from ..common import add_handlers, remove_handlers
from ..scene import surface
from ..state import undo_state
from . import overlay


@persistent
def _on_load_pre(*_args):
    overlay.set_enabled(False)
    overlay.clear()
    undo_state.clear()
    surface.clear_cache()


@persistent
def _on_load_post(*_args):
    scene = bpy.context.scene
    overlay.set_enabled(scene is not None and scene.closest_surface.show_overlay)


_handlers = (("load_pre", _on_load_pre), ("load_post", _on_load_post))


def register():
    add_handlers(_handlers)


def unregister():
    remove_handlers(_handlers)
