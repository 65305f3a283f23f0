"""Undo and redo for the 3D cursor moves our tools make.

Blender keeps the 3D cursor where it is across undo by design, so an undone "Cursor to
Surface" would leave the cursor moved. Each cursor move records (before, after) under
an id stored in the scene; the undo and redo handlers put the cursor back accordingly,
its location and its rotation.
"""

import uuid

from bpy.app.handlers import persistent

from ..common import add_handlers, put_transform, remove_handlers, transform_state

_moves = {}
_undoing = {"step": ""}


def move_cursor(scene, location, rotation=None):
    """Move the scene's cursor to ``location`` and, if given, turn it to ``rotation``
    (a 3x3 ``mathutils.Matrix``), as one undoable step."""
    step = uuid.uuid4().hex
    before = transform_state(scene.cursor)
    if rotation is not None:
        matrix = rotation.to_4x4()
        matrix.translation = location
        scene.cursor.matrix = matrix  # the rotation in the cursor's own rotation mode
    scene.cursor.location = location
    _moves[step] = (before, transform_state(scene.cursor))
    scene.closest_surface.cursor_step = step


@persistent
def _on_undo_pre(scene, *_args):
    _undoing["step"] = scene.closest_surface.cursor_step


@persistent
def _on_undo_post(scene, *_args):
    step = _undoing["step"]
    if step in _moves and scene.closest_surface.cursor_step != step:
        put_transform(scene.cursor, _moves[step][0])


@persistent
def _on_redo_post(scene, *_args):
    step = scene.closest_surface.cursor_step
    if step in _moves:
        put_transform(scene.cursor, _moves[step][1])


_handlers = (("undo_pre", _on_undo_pre), ("undo_post", _on_undo_post), ("redo_post", _on_redo_post))


def register():
    add_handlers(_handlers)


def unregister():
    remove_handlers(_handlers)
    _moves.clear()
