"""What the add-on shows from outside Blender's data, following undo and redo: the
overlay's last matches, the last measurement (which Export Measurement writes), the
heatmap's legend and the viewports it switched to attribute colours.

Blender's undo restores its own data only (not the screens), so these would keep showing an operation
that was undone. Each change of them is recorded as a whole state under a fresh id kept
in the scene, which undo and redo restore with the rest of it; after either, the state
recorded under the scene's id is shown again (nothing where none was: a file just
loaded, or a step older than the states kept).
"""

import uuid

import bpy
from bpy.app.handlers import persistent

from .common import add_handlers, remove_handlers

# Part name -> ``show(value)``, called with the part's value, or None for nothing.
_parts = {}
_history = {}  # state id -> {part name: value}, oldest first
_shown = {}


def add_part(name, show):
    """Let ``record`` keep a part called ``name``, shown by ``show(value or None)``."""
    _parts[name] = show


def record(scene, **values):
    """Show the current state with the parts ``values`` replaced, as the state of
    ``scene``'s undo step under way (call from an operator with the UNDO option)."""
    state = {**_shown, **values}
    step = uuid.uuid4().hex
    _history[step] = state
    # The states of as many undo steps as Blender keeps, and the current one.
    while len(_history) > bpy.context.preferences.edit.undo_steps + 1:
        del _history[next(iter(_history))]
    scene.closest_surface.state_step = step
    _show(state)


def current(name):
    """The value of part ``name`` shown now, or None."""
    return _shown.get(name)


def clear():
    """Forget every state and show nothing (file load, unregister)."""
    _history.clear()
    _show({})


def _show(state):
    _shown.clear()
    _shown.update(state)
    for name, show in _parts.items():
        show(state.get(name))


@persistent
def _on_undo_or_redo(scene, *_args):
    _show(_history.get(scene.closest_surface.state_step, {}))


_handlers = (("undo_post", _on_undo_or_redo), ("redo_post", _on_undo_or_redo))


def register():
    add_handlers(_handlers)


def unregister():
    remove_handlers(_handlers)
    clear()
