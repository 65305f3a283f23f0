"""Closest Surface in Blender's Snap menu (Shift+S), after Blender's own snapping."""

import bpy


def draw_snap_menu(self, context):
    layout = self.layout
    layout.separator()
    layout.operator("closest_surface.snap", text="Selection to Surface", icon='SNAP_FACE')
    layout.operator("closest_surface.snap_cursor", text="Cursor to Surface", icon='PIVOT_CURSOR')
    layout.operator("closest_surface.snap_origins", text="Origins to Surface", icon='OBJECT_ORIGIN')


def register():
    bpy.types.VIEW3D_MT_snap.append(draw_snap_menu)


def unregister():
    bpy.types.VIEW3D_MT_snap.remove(draw_snap_menu)
