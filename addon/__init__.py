"""Everything that needs Blender: settings, operators, panel, drawing, command line."""

from . import (align, build, command_line, cursor_undo, file_handlers, legend, measure, menus, overlay, panel, settings, snap,
               surface, undo_state)

_modules = (settings, file_handlers, cursor_undo, undo_state, overlay, legend, build, snap, measure, align, panel, menus,
            command_line)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
    surface.clear_cache()
