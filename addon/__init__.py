"""Everything that needs Blender: settings, operators, panel, drawing, command line."""

from . import settings, snap

_modules = (settings, snap)


def register():
    for module in _modules:
        module.register()


def unregister():
    from . import surface

    for module in reversed(_modules):
        module.unregister()
    surface.clear_cache()
