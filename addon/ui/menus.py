"""Closest Surface in Blender's Snap menu (Shift+S), after Blender's own snapping."""

import bpy


def draw_snap_menu(self, context):
    """Object Mode moves objects, as Blender's Selection to Cursor does; Edit Mode the
    selected vertices or points. Snapping every vertex of whole meshes in Object Mode is
    the panel's, under a label that says so."""
    layout = self.layout
    layout.separator()
    if context.mode == 'OBJECT':
        layout.operator("closest_surface.snap_objects", text="Selected Objects onto Surface", icon='SNAP_FACE')
        layout.operator("closest_surface.snap_origins", text="Origins to Surface", icon='OBJECT_ORIGIN')
    else:
        layout.operator("closest_surface.snap", text="Selection to Surface", icon='SNAP_FACE')
    layout.operator("closest_surface.snap_cursor", text="Cursor to Surface", icon='PIVOT_CURSOR')


def register():
    bpy.types.VIEW3D_MT_snap.append(draw_snap_menu)


def unregister():
    bpy.types.VIEW3D_MT_snap.remove(draw_snap_menu)
