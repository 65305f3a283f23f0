"""Undo and redo for the 3D cursor moves our tools make.

Blender keeps the 3D cursor where it is across undo by design, so an undone "Cursor to
Surface" would leave the cursor moved. Each cursor move records (before, after) under
an id stored in the scene; the undo and redo handlers put the cursor back accordingly.
"""

import uuid

from bpy.app.handlers import persistent

from .common import add_handlers, remove_handlers

_moves = {}
_undoing = {"step": ""}


def move_cursor(scene, location):
    """Move the scene's cursor to ``location`` as one undoable step."""
    step = uuid.uuid4().hex
    _moves[step] = (tuple(scene.cursor.location), tuple(location))
    scene.closest_surface.cursor_step = step
    scene.cursor.location = location


@persistent
def _on_undo_pre(scene, *_args):
    _undoing["step"] = scene.closest_surface.cursor_step


@persistent
def _on_undo_post(scene, *_args):
    step = _undoing["step"]
    if step in _moves and scene.closest_surface.cursor_step != step:
        scene.cursor.location = _moves[step][0]


@persistent
def _on_redo_post(scene, *_args):
    step = scene.closest_surface.cursor_step
    if step in _moves:
        scene.cursor.location = _moves[step][1]


_handlers = (("undo_pre", _on_undo_pre), ("undo_post", _on_undo_post), ("redo_post", _on_redo_post))


def register():
    add_handlers(_handlers)


def unregister():
    remove_handlers(_handlers)
    _moves.clear()
