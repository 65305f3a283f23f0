"""Helpers shared by the operators: user errors, object lookup, editability."""

import bpy


def run_through(steps):
    """Run the generator ``steps`` to its end and return its value."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


class UserError(Exception):
    """A problem with the user's input; its text goes into the operator report."""


class WorkFailed(UserError):
    """The input was good but the work did not succeed (a fit that did not converge): reported
    and nothing changed, as for a :class:`UserError`, but the command line exits 1, not 2."""


class NothingToSearch(UserError):
    """A target without the element searched: ``what`` it lacks, "faces", "edges" or "vertices"."""

    def __init__(self, what, message):
        super().__init__(message)
        self.what = what


# What a target can be: a mesh, an object Blender makes a mesh of (``Object.to_mesh``),
# a point cloud (searched as points), or an empty instancing a collection (its meshes
# searched where the instance draws them).
TARGET_TYPES = {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META', 'POINTCLOUD'}


def is_collection_instance(obj):
    return obj.type == 'EMPTY' and obj.instance_type == 'COLLECTION' and obj.instance_collection is not None


def is_target_type(obj):
    return obj.type in TARGET_TYPES or is_collection_instance(obj)


# Every object type Blender 5.0 has, as messages name it.
_TYPE_WORDS = {
    'MESH': "mesh", 'CURVE': "curve", 'SURFACE': "NURBS surface", 'META': "metaball", 'FONT': "text object",
    'CURVES': "curves object", 'POINTCLOUD': "point cloud", 'VOLUME': "volume", 'GREASEPENCIL': "grease pencil object",
    'ARMATURE': "armature", 'LATTICE': "lattice", 'EMPTY': "empty", 'LIGHT': "light", 'LIGHT_PROBE': "light probe",
    'CAMERA': "camera", 'SPEAKER': "speaker",
}


def a_kind(obj):
    """What ``obj`` is, with its article: "a mesh", "an empty", "a grease pencil object"."""
    word = _TYPE_WORDS.get(obj.type, obj.type.lower().replace("_", " ") + " object")
    if is_collection_instance(obj):
        word = "collection instance"
    return ("an " if word[0] in "aeiou" else "a ") + word


def _named_object(name, role):
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise UserError(f"No object named '{name}' for the {role}: check the spelling")
    return obj


# What a source can be, in the words messages use: its vertices, or its points, are moved or measured.
SOURCE_KINDS = {'MESH': "mesh", 'POINTCLOUD': "point cloud", 'CURVES': "curves object"}


def source_object(name, role="source", types=tuple(SOURCE_KINDS)):
    """The object called ``name`` if its vertices or points can be worked on: a mesh,
    point cloud or curves object (or one of ``types``)."""
    obj = _named_object(name, role)
    if obj.type not in types:
        kinds = " or ".join(", ".join(SOURCE_KINDS[t] for t in types).rsplit(", ", 1))
        raise UserError(f"The {role} '{name}' is {a_kind(obj)}, not a {kinds}: pick a {kinds}")
    return obj


def target_object(name, role="target"):
    """The object called ``name`` if it can be searched: a mesh, curve, surface, text,
    metaball or point cloud object."""
    return check_target_type(_named_object(name, role), role)


def check_target_type(obj, role="target"):
    """``obj`` if it can be searched, else a :class:`UserError` saying what it is."""
    if not is_target_type(obj):
        raise UserError(f"The {role} '{obj.name}' is {a_kind(obj)}, which has nothing to search: "
                        "pick a mesh, curve, surface, text, metaball or point cloud object, or a collection instance")
    return obj


def check_evaluated(obj, depsgraph, role):
    """Refuse objects Blender does not evaluate: their modifiers are not applied and
    their transform is not kept up to date, so any answer about them would be wrong."""
    if not obj.evaluated_get(depsgraph).is_evaluated:
        raise UserError(
            f"The {role} '{obj.name}' is disabled in the viewport (or its collection is excluded or disabled), "
            "so Blender does not evaluate its modifiers or transform: enable it, or hide it with the eye icon instead"
        )


def check_editable(obj):
    """Refuse objects whose mesh comes from a linked library and cannot be changed."""
    for block in (obj, obj.data):
        if block is None:  # an empty has no data
            continue
        if block.library is not None or not getattr(block, "is_editable", True):
            raise UserError(
                f"'{obj.name}' uses linked library data that cannot be edited: "
                "make it local (Object > Relations > Make Local) first"
            )


# What a transform is made of, as an object or the 3D cursor stores it (the cursor has no scale).
_TRANSFORM = ("location", "rotation_euler", "rotation_quaternion", "rotation_axis_angle", "scale")


def transform_state(owner):
    """Copies of what ``owner``'s transform is made of: putting them back with
    :func:`put_transform` restores it bit for bit (setting a matrix would round it anew)."""
    return {name: tuple(getattr(owner, name)) for name in _TRANSFORM if hasattr(owner, name)}


def put_transform(owner, state):
    for name, value in state.items():
        setattr(owner, name, value)


def redraw_all(context):
    """Tag every 3D viewport for redraw (no-op without a window)."""
    screen = context.screen
    if screen is None:
        return
    for area in screen.areas:
        if area.type == 'VIEW_3D':
            area.tag_redraw()


def add_handlers(pairs):
    """Append ``(handler list name, function)`` pairs to ``bpy.app.handlers``."""
    for name, function in pairs:
        getattr(bpy.app.handlers, name).append(function)


def remove_handlers(pairs):
    """Remove what :func:`add_handlers` added (those still there)."""
    for name, function in pairs:
        handlers = getattr(bpy.app.handlers, name)
        if function in handlers:
            handlers.remove(function)
