"""Operator properties shared by several tools (mixins, as Blender's ImportHelper is).

Every property is SKIP_SAVE: a call from a script or the command line gets exactly the
values it passes (or the defaults), never ones left over from an earlier call.

Number options give their valid range as soft limits only: Blender clamps a value beyond
hard limits without a word (a script's influence of 5 would become 1) and lets NaN
through, so :func:`check_options` refuses both before any work, naming the option.
"""

import math

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty
from mathutils import Vector

from ... import core
from ..common import UserError, check_target_type
from ..scene.surface import resolve_targets
from ..state.settings import ELEMENT_ITEMS, scene_settings
from ..state.remembered import operator_option

STRUCTURE_ITEMS = [('PANEL', "Panel Setting", "Use the structure chosen in the Closest Surface panel")] + [
    (name, name, (cls.__doc__ or "").strip().splitlines()[0]) for name, cls in core.STRUCTURES.items()
]


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def check_options(operator):
    """A :class:`UserError` naming the first number option of ``operator`` that is NaN,
    infinite or outside its range (the property's soft limits)."""
    for prop in operator.properties.bl_rna.properties:
        if prop.type not in {'FLOAT', 'INT'} or prop.is_hidden:
            continue
        value = getattr(operator.properties, prop.identifier)
        for number in (value[:] if prop.array_length else (value,)):
            # Blender stores float options as float32 and turns inf into its largest value.
            if not abs(number) < _FLOAT32_MAX:
                raise UserError(f"{prop.name} is {'NaN' if math.isnan(number) else 'infinite'}: give a finite number")
            if not prop.soft_min <= number <= prop.soft_max:
                raise UserError(f"{prop.name} is {number:g}, outside {_range_text(prop)}: give a number in that range")


def _range_text(prop):
    low, high = prop.soft_min, prop.soft_max
    # An unset maximum is the type's largest value: int32's or float32's.
    if high >= (2**31 - 1 if prop.type == 'INT' else _FLOAT32_MAX):
        return f"its range (at least {low:g})"
    return f"its range ({low:g} to {high:g})"


class TargetProperties:
    target: StringProperty(
        options={'SKIP_SAVE'}, name="Target",
        description="Object whose surface is searched; empty uses the panel's Target (or Collection), and without "
        "one, in Object Mode, the active object, the other selected ones being the sources (selected to active)",
    )
    target_collection: StringProperty(
        options={'SKIP_SAVE'}, name="Target Collection",
        description="Use every mesh in this collection as a target (the closest over all of them)",
    )
    target_element: EnumProperty(
        options={'SKIP_SAVE'}, name="Target Element", default='PANEL',
        items=[('PANEL', "Panel Setting", "Search what the Closest Surface panel chose")] + ELEMENT_ITEMS,
        description="What of the target to search: its faces, its edges or its vertices",
    )
    structure: EnumProperty(options={'SKIP_SAVE'}, name="Structure", items=STRUCTURE_ITEMS, default='PANEL',
                            description="Search structure built over the target")
    leaf_size: IntProperty(options={'SKIP_SAVE'}, name="Leaf Size", default=0, soft_min=0, soft_max=256,
                           description="Items per leaf; 0 uses the panel's setting")

    def structure_choice(self, context):
        """The structure searched and its build options: this call's, else the panel's."""
        settings = scene_settings(context)
        name = settings.structure if self.structure == 'PANEL' else self.structure
        leaf_option = core.STRUCTURES[name].leaf_option
        return name, {leaf_option: self.leaf_size or settings.leaf_size} if leaf_option else {}

    def targets(self, context):
        """The target objects: this call's target or collection, else the panel's, else (in
        Object Mode, with other objects selected) the active object."""
        if self.target or self.target_collection:
            return resolve_targets(context, self.target, self.target_collection)
        settings = scene_settings(context)
        if settings.target_collection is not None:
            return resolve_targets(context, collection=settings.target_collection.name)
        if settings.target is None:
            # Blender's "selected to active": the active object is the target, the other selected ones the sources.
            active = context.active_object
            if context.mode == 'OBJECT' and active is not None and active.select_get() and any(
                    obj is not active for obj in context.selected_objects):
                return [check_target_type(active)]
            raise UserError("No target: set Target in the Closest Surface panel, pass target='Name', or select the "
                            "sources and then the target last (the active object)")
        # The panel's field offers targets only, but a script can assign any object.
        return [check_target_type(settings.target)]

    def begin_draw(self, context):
        """The redo panel's layout, the target fields drawn first."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        self.draw_target(layout, context)
        return layout

    def draw_options(self, context, *names):
        """A whole redo panel: the target fields, the options ``names`` in turn
        (``"limit"`` for Limit Distance's row), then Advanced."""
        layout = self.begin_draw(context)
        for name in names:
            if name == "limit":
                self.draw_limit(layout)
            else:
                layout.prop(self, name)
        self.draw_advanced(layout)

    def draw_target(self, layout, context):
        """The redo panel's target fields: search fields over the scene's objects and the collections."""
        layout.prop_search(self, "target", context.scene, "objects")
        layout.prop_search(self, "target_collection", bpy.data, "collections", text="Collection")
        layout.prop(self, "target_element", text="Element")

    def draw_advanced(self, layout):
        """The structure options, in a closed sub-panel of the redo panel."""
        header, body = layout.panel("closest_surface_advanced", default_closed=True)
        header.label(text="Advanced")
        if body is not None:
            body.prop(self, "structure")
            body.prop(self, "leaf_size")

    def element(self, context):
        """The target element searched: this call's, else the panel's."""
        return scene_settings(context).target_element if self.target_element == 'PANEL' else self.target_element


class LimitProperties:
    use_max_distance: operator_option("use_max_distance")
    max_distance: operator_option("max_distance")

    def limit(self):
        return self.max_distance if self.use_max_distance else None

    def draw_limit(self, layout):
        """Limit Distance and, where it is on, Max Distance, in one row."""
        row = layout.row(heading="Limit Distance")
        row.prop(self, "use_max_distance", text="")
        sub = row.row()
        sub.active = self.use_max_distance
        sub.prop(self, "max_distance", text="")


#: Blender's last frame (MAXFRAME); frames run from its negative to it.
MAX_FRAME = 1048574


class FrameRangeProperties:
    use_frame_range: BoolProperty(
        options={'SKIP_SAVE'}, name="Frame Range", default=False,
        description="Measure at every frame from Start to End (each frame's statistics, the worst frame, and per "
        "vertex its worst distance over the frames); the scene returns to the frame it was on",
    )
    frame_start: IntProperty(options={'SKIP_SAVE'}, name="Start", default=1, soft_min=-MAX_FRAME, soft_max=MAX_FRAME,
                             description="First frame measured (a script that leaves it unset gets the scene's start)")
    frame_end: IntProperty(options={'SKIP_SAVE'}, name="End", default=250, soft_min=-MAX_FRAME, soft_max=MAX_FRAME,
                           description="Last frame measured (a script that leaves it unset gets the scene's end)")
    frame_step: IntProperty(options={'SKIP_SAVE'}, name="Step", default=1, soft_min=1, soft_max=100000,
                            description="Frames from one measured frame to the next")

    def take_scene_frames(self, context):
        """Start and End from the scene where the call did not set them (a click, so that
        the redo panel shows the frames measured)."""
        for name in ("frame_start", "frame_end"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(context.scene, name))

    def frame_numbers(self, context):
        """The frames measured: Start to End (the scene's where unset) by Step."""
        scene = context.scene
        start, end = (getattr(self, name) if self.properties.is_property_set(name) else getattr(scene, name)
                      for name in ("frame_start", "frame_end"))
        if end < start:
            raise UserError(f"Frame Range: End ({end}) is before Start ({start}): give an End at or after Start")
        return range(start, end + 1, self.frame_step)


class OffsetProperties:
    offset: operator_option("offset")

    def offset_points(self, points, normals, what):
        """``points`` (k, 3) moved Offset along ``normals``: a :class:`UserError` where that
        would put ``what`` (say "the vertices of 'Cube'") beyond the world the tools take."""
        placed = points + self.offset * normals
        if placed.size and not np.abs(placed).max() <= core.COORDINATE_LIMIT:  # NaN fails too
            raise UserError(f"Offset {self.offset:g} would put {what} beyond +-{core.COORDINATE_LIMIT:g} in world space: "
                            "give a smaller Offset")
        return placed


class AlignNormalProperties:
    use_align_normal: BoolProperty(
        options={'SKIP_SAVE'}, name="Align to Normal", default=False,
        description="Also turn the cursor or each object so that its Z axis points along the surface normal "
        "there (by the smallest turn from where it points now)",
    )

    def _turned(self, matrix, normal):
        """The 3x3 ``matrix`` (or the 3x3 part of a 4x4 one) turned by the smallest turn
        that takes its Z axis along ``normal``; as it was where either direction is
        undefined (a flat Z scale, a normal blended to nothing)."""
        linear = matrix.to_3x3()
        if linear.col[2].length == 0 or not np.any(normal):
            return linear
        return linear.col[2].rotation_difference(Vector(normal)).to_matrix() @ linear
