"""Sources and targets read from files through Blender's own importers (PLY, OBJ, STL,
glTF), for jobs that start from scans and models rather than from a .blend."""

from pathlib import Path

import bpy

from ..common import UserError

# Importer operator and whether it takes forward/up axes, per file extension.
IMPORTERS = {
    ".ply": ("wm", "ply_import", True), ".obj": ("wm", "obj_import", True), ".stl": ("wm", "stl_import", True),
    ".gltf": ("import_scene", "gltf", False), ".glb": ("import_scene", "gltf", False),
}
AXES = ('X', 'Y', 'Z', 'NEGATIVE_X', 'NEGATIVE_Y', 'NEGATIVE_Z')


def checked_file(path, option):
    """``path`` as an absolute :class:`Path` if it names a non-empty file of a format
    Blender imports; a :class:`UserError` naming ``option`` otherwise."""
    path = Path(path).expanduser().absolute()
    if not path.is_file():
        raise UserError(f"{option} {path}: no such file")
    if path.suffix.lower() not in IMPORTERS:
        raise UserError(f"{option} {path}: '{path.suffix}' is not a format read here: give "
                        + ", ".join(sorted(IMPORTERS)))
    if path.stat().st_size == 0:
        raise UserError(f"{option} {path}: the file is empty")
    return path


def import_objects(path, option, scale=1.0, forward=None, up=None):
    """Import ``path`` into a new collection of the scene named after it; returns the
    objects it made, scaled by ``scale`` about the world origin. A :class:`UserError`
    naming ``option`` when Blender cannot read it or it holds no object."""
    module, name, takes_axes = IMPORTERS[path.suffix.lower()]
    options = {"filepath": str(path)}
    if takes_axes:
        options.update({k: v for k, v in (("forward_axis", forward), ("up_axis", up)) if v})
    elif forward or up:
        raise UserError(f"{option} {path}: glTF fixes its axes (Y up), so --forward and --up do not apply to it")
    before = set(bpy.data.objects)
    try:
        getattr(getattr(bpy.ops, module), name)(**options)
    except RuntimeError as error:
        raise UserError(f"{option} {path}: Blender cannot read it ({str(error).removeprefix('Error: ').strip()})") from None
    made = [obj for obj in bpy.data.objects if obj not in before]
    if not made:
        raise UserError(f"{option} {path}: the file holds nothing Blender imports as an object")
    group = bpy.data.collections.new(path.stem)
    bpy.context.scene.collection.children.link(group)
    for obj in made:
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        group.objects.link(obj)
        if obj.parent is None:  # children follow their parents
            obj.scale = [s * scale for s in obj.scale]
            obj.location = [c * scale for c in obj.location]
    bpy.context.view_layer.update()
    return made, group
