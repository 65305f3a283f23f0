"""Going to a worst spot of the last measurement: its vertex selected, the views framed."""

import bmesh
import bpy
import numpy as np
from bpy.props import FloatProperty, FloatVectorProperty, IntProperty, StringProperty

from ..common import UserError, source_object
from ..scene.mesh_data import write_point_selection
from .operator_base import ReportingOperator, poll_modes


def framing(location, size):
    """Where a 3D view looks and from how far to show a spot of ``size`` at ``location``:
    the spot's neighbourhood fills about a third of the view."""
    return tuple(float(c) for c in location), max(6.0 * float(size), 1e-3)


class CLOSEST_SURFACE_OT_select_spot(ReportingOperator, bpy.types.Operator):
    """Select the vertex (or point) of a worst spot and frame the 3D views on it"""

    bl_idname = "closest_surface.select_spot"
    bl_label = "Go to Spot"
    bl_options = {'REGISTER', 'UNDO'}

    source: StringProperty(options={'SKIP_SAVE'}, name="Source", description="The measured object")
    index: IntProperty(options={'SKIP_SAVE'}, name="Index", default=0, soft_min=0, soft_max=2**31 - 1,
                       description="The vertex (or point) of the spot")
    location: FloatVectorProperty(options={'SKIP_SAVE'}, name="Location", size=3, subtype='TRANSLATION',
                                  soft_min=-1e18, soft_max=1e18, description="The spot, world space")
    size: FloatProperty(options={'SKIP_SAVE'}, name="Size", default=0.1, soft_min=0.0, soft_max=1e18, unit='LENGTH',
                        subtype='DISTANCE',
                        description="The neighbourhood the spot stands for: the views show about three times it")

    @classmethod
    def poll(cls, context):
        return poll_modes(cls, context, {'OBJECT', 'EDIT_MESH'}, "Works in Object Mode or a mesh's Edit Mode")

    def _run(self, context):
        obj = source_object(self.source, "spot's object")
        count = len(obj.data.vertices) if obj.type == 'MESH' else len(obj.data.points)
        if not 0 <= self.index < count:
            raise UserError(f"'{obj.name}' has {count} vertices, not vertex {self.index}: measure again")
        if context.mode == 'EDIT_MESH' and obj not in context.objects_in_mode:
            raise UserError(f"'{obj.name}' is not in Edit Mode: leave Edit Mode to go to its spots")
        if obj.mode == 'EDIT':
            mesh = bmesh.from_edit_mesh(obj.data)
            for vertex in mesh.verts:
                vertex.select_set(False)
            mesh.verts.ensure_lookup_table()
            mesh.verts[self.index].select_set(True)
            mesh.select_flush_mode()
            bmesh.update_edit_mesh(obj.data)
        else:
            flags = np.zeros(count, dtype=bool)
            flags[self.index] = True
            if obj.type == 'MESH':
                obj.data.vertices.foreach_set("select", flags)
                obj.data.update()
            else:
                write_point_selection(obj.data, flags)
            for other in context.view_layer.objects:
                other.select_set(other == obj)
            context.view_layer.objects.active = obj
        location, distance = framing(self.location, self.size)
        for area in (context.screen.areas if context.screen else ()):
            if area.type == 'VIEW_3D':
                view = area.spaces.active.region_3d
                view.view_location, view.view_distance = location, distance
        return self._finish(context, f"Selected {'vertex' if obj.type == 'MESH' else 'point'} {self.index} of "
                            f"'{obj.name}'", source=obj.name, index=self.index)


classes = (CLOSEST_SURFACE_OT_select_spot,)

register, unregister = bpy.utils.register_classes_factory(classes)
