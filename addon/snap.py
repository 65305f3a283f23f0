"""Snap vertices onto the closest point of a target surface."""

import time

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatProperty, StringProperty

from .common import UserError, mesh_object, redraw_all
from .settings import scene_settings, structure_options
from .sources import SourceVertices
from .surface import target_surface


def resolve_target(context, name):
    """The target object: ``name`` if given, else the panel's target."""
    if name:
        return mesh_object(name, "target")
    target = scene_settings(context).target
    if target is None:
        raise UserError("No target: set Target in the Closest Surface panel or pass target='Name'")
    if target.type != 'MESH':
        raise UserError(f"The target '{target.name}' is not a mesh: pick a mesh object")
    return target


def resolve_sources(context, target, source_name, vertex_group):
    """The vertices to move: edit mode's selection, or the selected objects' vertices."""
    if source_name:
        objects, edit_mode = [mesh_object(source_name, "source")], False
    elif context.mode == 'EDIT_MESH':
        objects, edit_mode = list(context.objects_in_mode_unique_data), True
    else:
        objects = [o for o in context.selected_objects if o.type == 'MESH' and o != target]
        edit_mode = False
        if not objects:
            raise UserError("Nothing to snap: select the mesh objects to move (other than the target)")
    for obj in objects:
        if obj == target or obj.data == target.data and edit_mode:
            raise UserError(f"'{obj.name}' is the target itself: snap another mesh onto it")
    sources = [SourceVertices(obj, edit_mode and obj.mode == 'EDIT', vertex_group) for obj in objects]
    if sum(len(s.indices) for s in sources) == 0:
        what = "no vertices are selected" if edit_mode else "the chosen objects have no vertices"
        raise UserError(f"Nothing to snap: {what}")
    for source in sources:
        source.check_writable()
    return sources


class CLOSEST_SURFACE_OT_snap(bpy.types.Operator):
    """Move vertices onto the closest point of the target's surface (edit mode: the selected vertices; object mode: every vertex of the selected objects)"""

    bl_idname = "closest_surface.snap"
    bl_label = "Snap to Surface"
    bl_options = {'REGISTER', 'UNDO'}

    target: StringProperty(name="Target", description="Mesh object to snap onto; empty uses the panel's target")
    source: StringProperty(
        name="Source", description="Mesh object whose vertices move; empty uses the selection",
    )
    vertex_group: StringProperty(
        name="Vertex Group", description="Only move this group's vertices, weighted by their weight",
    )
    offset: FloatProperty(
        name="Offset", default=0.0, unit='LENGTH', subtype='DISTANCE',
        description="Distance to keep from the surface along its interpolated normal",
    )
    use_max_distance: BoolProperty(
        name="Limit Distance", default=False,
        description="Leave vertices that are farther from the surface than Max Distance",
    )
    max_distance: FloatProperty(
        name="Max Distance", default=1.0, min=0.0, unit='LENGTH', subtype='DISTANCE',
        description="Vertices farther than this stay where they are",
    )
    influence: FloatProperty(
        name="Influence", default=1.0, min=0.0, max=1.0, subtype='FACTOR',
        description="Fraction of the way to move towards the surface",
    )

    @classmethod
    def poll(cls, context):
        if context.mode not in {'OBJECT', 'EDIT_MESH'}:
            cls.poll_message_set("Works in Object Mode or mesh Edit Mode")
            return False
        return True

    def execute(self, context):
        try:
            return self._run(context)
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}

    def _run(self, context):
        start = time.perf_counter()
        settings = scene_settings(context)
        target = resolve_target(context, self.target)
        sources = resolve_sources(context, target, self.source, self.vertex_group)
        depsgraph = context.evaluated_depsgraph_get()
        surface = target_surface(
            target, depsgraph, settings.structure, structure_options(settings.structure, settings.leaf_size)
        )
        limit = self.max_distance if self.use_max_distance else None
        moved = far = 0
        with_modifiers = []
        for source in sources:
            result = surface.structure.closest_points(source.world, max_distance=limit)
            found = result.indices >= 0
            goal = result.points.copy()
            if self.offset:
                goal[found] += self.offset * surface.normals(result)[found]
            step = (self.influence * source.weights)[:, None]
            new = source.world.copy()
            new[found] += step[found] * (goal[found] - source.world[found])
            source.write(new)
            moved += int(found.sum())
            far += int((~found).sum())
            if source.edit_mode and not found.all():
                source.select_only(~found)
            if any(m.show_viewport for m in source.obj.modifiers):
                with_modifiers.append(source.obj.name)
        message = f"Snapped {moved} vertices onto '{target.name}' in {time.perf_counter() - start:.2f} s"
        if far:
            message += f"; {far} farther than {self.max_distance:g} left in place"
            message += " (now selected)" if sources[0].edit_mode else ""
        settings.last_report = message
        self.report({'INFO'}, message)
        if with_modifiers:
            self.report({'WARNING'}, f"Modifiers of {', '.join(with_modifiers)} were not applied: their base vertices moved")
        redraw_all(context)
        return {'FINISHED'}


classes = (CLOSEST_SURFACE_OT_snap,)

register, unregister = bpy.utils.register_classes_factory(classes)
