"""Files the tools write: paths resolved the way Blender resolves them, checked before any
work, written whole or not at all, and one versioned schema for every summary."""

import json
import os
import tempfile
from pathlib import Path

import bpy

from ..common import UserError

#: Version of the summary records (``--json``, the JSON beside an exported CSV); see docs/summary.md.
SUMMARY_SCHEMA = 1


def output_path(path, option):
    """The absolute :class:`Path` ``path`` names: a Blender-relative one (``//name``)
    against the saved .blend, any other relative one against the working folder. A
    :class:`UserError` if the .blend is unsaved (for ``//``) or the folder is missing or
    refuses a new file (tried for real: as root, ``os.access`` says yes to read-only mounts)."""
    text = str(path)
    if not text:
        raise UserError(f"Cannot write {option}: no file name given")
    if text.startswith("//"):
        if not bpy.data.filepath:
            raise UserError(f"Cannot write {option} {text}: it is relative to the .blend file, which is not saved yet: "
                            "save it first, or give a full path")
        text = bpy.path.abspath(text)
    resolved = Path(os.path.abspath(text))
    if resolved.is_dir():
        raise UserError(f"Cannot write {option} {text}: it is a folder; give a file name")
    folder = resolved.parent
    if not folder.is_dir():
        raise UserError(f"Cannot write {option} {text}: the folder {folder} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".closest_surface-"):
            pass
    except OSError as error:
        raise UserError(f"Cannot write {option} {text}: the folder {folder} is not writable ({error.strerror})") from None
    return resolved


def write_whole(path, write):
    """Call ``write(temporary_path)`` for a file beside ``path``, then rename it into place,
    so that ``path`` holds either its old content or the whole new one."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    os.close(handle)
    try:
        write(temporary)
        # mkstemp's file is the owner's only: give it the mode the file had, or a new file's.
        os.chmod(temporary, path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise


def _umask():
    mask = os.umask(0o022)  # reading the mask means setting it: put it straight back
    os.umask(mask)
    return mask


def write_text(path, text):
    """:func:`write_whole` for a text file."""
    write_whole(path, lambda temporary: Path(temporary).write_text(text, encoding="utf-8"))


def summary_record(result, **extra):
    """The summary record of an operator's ``result`` (as ``state.results`` holds it): the schema
    version, ``extra`` (say the command), then the result's fields."""
    return {"schema": SUMMARY_SCHEMA, **extra, **result}


def write_summary(path, record):
    write_text(path, json.dumps(record, indent=2) + "\n")
