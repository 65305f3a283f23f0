"""Everything that needs Blender, in layers whose imports run one way:

- ``ui/``: the panel, menus, viewport overlay and legend, file handlers, command line;
- ``operators/``: the tools, their options and what they share;
- ``scene/``: reading and writing Blender data (sources, targets and the search cache,
  attributes, files, units, progress);
- ``state/``: what the add-on keeps (scene settings, the undo states of what is shown,
  the last result);
- ``common.py`` (errors, object kinds, handlers) and ``drawing/`` (numpy-only geometry
  and colours) under all of them; ``core`` beneath.
"""

from .operators import align, build, measure, snap, spots
from .scene import cursor_undo
from .scene import surface
from .state import settings, undo_state
from .ui import command_line, file_handlers, legend, live, menus, overlay, panel, probe

_modules = (settings, file_handlers, cursor_undo, undo_state, overlay, legend, build, snap, measure, align, spots, live,
            probe, panel, menus, command_line)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
    surface.clear_cache()
