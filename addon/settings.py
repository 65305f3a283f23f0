"""Scene settings behind the sidebar panel and the operators' defaults."""

import bpy
from bpy.props import EnumProperty, IntProperty, PointerProperty, StringProperty

from .. import core

_STRUCTURE_ITEMS = [
    (name, name, (cls.__doc__ or "").strip().splitlines()[0]) for name, cls in core.STRUCTURES.items()
]
# The per-structure option that the panel's "Leaf Size" controls.
_LEAF_OPTION = {"CovarianceTree": "leaf_size", "SphereOctree": "min_count", "BucketGrid": "bucket_size"}


def _is_mesh(_self, obj):
    return obj.type == 'MESH'


class ClosestSurfaceSettings(bpy.types.PropertyGroup):
    target: PointerProperty(
        name="Target", type=bpy.types.Object, poll=_is_mesh,
        description="Mesh whose surface the tools snap to and measure against",
    )
    target_collection: PointerProperty(
        name="Target Collection", type=bpy.types.Collection,
        description="Use every mesh in this collection as a target (the closest over all); overrides Target",
    )
    structure: EnumProperty(
        name="Structure", items=_STRUCTURE_ITEMS, default=core.DEFAULT_STRUCTURE.__name__,
        description="Search structure built over the target's triangles",
    )
    leaf_size: IntProperty(
        name="Leaf Size", default=8, min=1, max=256,
        description="Items per leaf (or per grid cell) of the search structure",
    )
    cursor_step: StringProperty(
        name="Cursor Step", options={'HIDDEN', 'SKIP_SAVE'},
        description="Internal: the cursor move this undo state belongs to",
    )
    last_report: StringProperty(name="Last Result", description="Summary of the last operation")
    last_measure: StringProperty(
        name="Last Measurement", description="Statistics of the last measurement, as JSON",
    )


def structure_options(structure, leaf_size):
    """Build options of ``structure`` for the panel's leaf size."""
    option = _LEAF_OPTION.get(structure)
    return {option: leaf_size} if option else {}


def scene_settings(context):
    return context.scene.closest_surface


def register_properties():
    bpy.types.Scene.closest_surface = PointerProperty(type=ClosestSurfaceSettings)


def unregister_properties():
    del bpy.types.Scene.closest_surface


classes = (ClosestSurfaceSettings,)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    register_properties()


def unregister():
    unregister_properties()
    _unregister_classes()
