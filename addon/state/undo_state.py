"""What the add-on shows from outside Blender's data, following undo and redo: the
overlay's last matches, the last measurement (which Export Measurement writes), the
heatmap's legend and the viewports it switched to attribute colours.

Blender's undo restores its own data only (not the screens), so these would keep showing an operation
that was undone. Each change of them is recorded as a whole state under a fresh id kept
in the scene, which undo and redo restore with the rest of it; after either, the state
recorded under the scene's id is shown again (nothing where none was: a file just
loaded, or a step older than the states kept).

The states kept are bounded: only those of operators that recorded an undo step (a
script's call without ``'EXEC_DEFAULT', True`` records none, and Blender registers an
operator exactly when it records its step, so ``window_manager.operators`` tells, once
the operator has finished: at once in the UI, at the next call from a script),
no more than Blender keeps undo steps, and no more than ``MAX_BYTES`` of arrays beyond
the current state (a measurement of 500k vertices holds 40 MB), the oldest going
first; with undo off in the preferences only the current state is kept.
"""

import uuid

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..common import add_handlers, remove_handlers

#: Bytes of arrays the states of earlier undo steps may hold together.
MAX_BYTES = 256 * 2**20
# Part name -> ``show(value)``, called with the part's value, or None for nothing.
_parts = {}
_history = {}  # state id -> {part name: value}, oldest first
_pending = {}  # state id -> pointer of the operator that recorded it, until it is known to have made an undo step
_shown = {}


def add_part(name, show):
    """Let ``record`` keep a part called ``name``, shown by ``show(value or None)``."""
    _parts[name] = show


def record(scene, operator, **values):
    """Show the current state with the parts ``values`` replaced, as the state of
    ``scene``'s undo step under way (call from ``operator``'s run, which has the UNDO option)."""
    _settle()
    state = {**_shown, **values}
    step = uuid.uuid4().hex
    _history[step] = state
    _pending[step] = operator.as_pointer()
    if not bpy.app.background:  # right after the operator finishes (background mode has no event loop)
        bpy.app.timers.register(_settle, first_interval=0.0)
    edit = bpy.context.preferences.edit
    # The states of as many undo steps as Blender keeps, and the current one.
    steps = edit.undo_steps if edit.use_global_undo else 0
    while len(_history) > steps + 1:
        del _history[next(iter(_history))]
    current = _array_bytes([state], set())
    while len(_history) > 1 and _array_bytes(_history.values(), set()) - current > MAX_BYTES:
        del _history[next(iter(_history))]
    scene.closest_surface.state_step = step
    _show(state)


def _settle():
    """Forget the states of finished operators that recorded no undo step: no undo or
    redo can bring them back. The state shown stays shown."""
    if _pending:
        registered = {o.as_pointer() for o in bpy.context.window_manager.operators}
        for step, pointer in list(_pending.items()):
            del _pending[step]
            if pointer not in registered:
                _history.pop(step, None)


def history_bytes():
    """Bytes of the arrays all kept states hold (each array counted once)."""
    return _array_bytes(_history.values(), set())


def _array_bytes(values, seen):
    """Bytes of the numpy arrays reachable from ``values`` (in containers and objects'
    attributes), each buffer counted once across calls sharing ``seen``."""
    total = 0
    for value in values:
        if isinstance(value, np.ndarray):
            owner = value if value.base is None else value.base
            if id(owner) not in seen:
                seen.add(id(owner))
                total += owner.nbytes if isinstance(owner, np.ndarray) else value.nbytes
        elif isinstance(value, dict):
            total += _array_bytes(value.values(), seen)
        elif isinstance(value, (list, tuple)):
            total += _array_bytes(value, seen)
        elif hasattr(value, "__dict__") and id(value) not in seen and not isinstance(value, bpy.types.bpy_struct):
            seen.add(id(value))
            total += _array_bytes(vars(value).values(), seen)
    return total


def current(name):
    """The value of part ``name`` shown now, or None."""
    return _shown.get(name)


def clear():
    """Forget every state and show nothing (file load, unregister)."""
    _history.clear()
    _pending.clear()
    _show({})


def _show(state):
    _shown.clear()
    _shown.update(state)
    for name, show in _parts.items():
        show(state.get(name))


@persistent
def _on_undo_or_redo(scene, *_args):
    _show(_history.get(scene.closest_surface.state_step, {}))


@persistent
def _before_undo_or_redo(_scene, *_args):
    # Undo clears window_manager.operators before this runs: what is still pending can no
    # longer be told apart, so it is kept (the byte and step bounds still hold).
    _pending.clear()


_handlers = (("undo_pre", _before_undo_or_redo), ("redo_pre", _before_undo_or_redo),
             ("undo_post", _on_undo_or_redo), ("redo_post", _on_undo_or_redo))


def register():
    add_handlers(_handlers)


def unregister():
    remove_handlers(_handlers)
    if bpy.app.timers.is_registered(_settle):
        bpy.app.timers.unregister(_settle)
    clear()
