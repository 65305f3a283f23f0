"""The "Closest Surface" tab in the 3D viewport's sidebar."""

import json

import bpy

from ..scene import heatmap, units
from ..scene.surface import cached_surface
from ..state.remembered import fill_call
from ..state.settings import scene_settings
from . import overlay


def _split_column(layout, context):
    """A column of label-and-field rows (as Blender's property panels), and the scene's settings."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout.column(), scene_settings(context)


def _toggled(column, settings, toggle, value, heading):
    """A row headed ``heading``: the setting ``toggle``'s box, then ``value``, greyed while it is off."""
    row = column.row(heading=heading)
    row.prop(settings, toggle, text="")
    sub = row.row()
    sub.active = getattr(settings, toggle)
    sub.prop(settings, value, text="")


class SidebarPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Closest Surface"


class SubPanel(SidebarPanel):
    bl_parent_id = "CLOSEST_SURFACE_PT_main"


class CLOSEST_SURFACE_PT_main(SidebarPanel, bpy.types.Panel):
    bl_label = "Closest Surface"

    def draw(self, context):
        layout = self.layout
        column, settings = _split_column(layout, context)
        column.prop(settings, "target")
        column.prop(settings, "target_collection", text="Collection")
        column.prop(settings, "target_element", text="Element")
        target = settings.target
        surface = cached_surface(target.name_full) if target is not None else None
        if surface is not None:
            s = surface.structure
            layout.label(text=f"{type(s).__name__}: {s.item_count} {surface.item_name}, {s.tree.node_count} nodes",
                         icon='OUTLINER_DATA_LATTICE')
        layout.operator("closest_surface.build_tree", icon='FILE_REFRESH')


class CLOSEST_SURFACE_PT_advanced(SubPanel, bpy.types.Panel):
    """How the search works: the structure built, its leaves, the threads searching."""

    bl_label = "Advanced"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        column, settings = _split_column(layout, context)
        column.prop(settings, "structure")
        column.prop(settings, "leaf_size")
        column.prop(settings, "threads")


def tool_button(layout, settings, idname, **kwargs):
    """A button calling the tool ``idname`` with the options the panel remembers."""
    properties = layout.operator(idname, **kwargs)
    fill_call(properties, settings, idname)
    return properties


class CLOSEST_SURFACE_PT_tools(SubPanel, bpy.types.Panel):
    """The tools, with the options they take from here (the redo panel then adjusts one call)."""

    bl_label = "Tools"

    def draw(self, context):
        layout = self.layout
        settings = scene_settings(context)
        column = layout.column(align=True)
        # In Object Mode Snap moves every vertex of the selected meshes: the label says so.
        every = context.mode == 'OBJECT'
        tool_button(column, settings, "closest_surface.snap", icon='SNAP_FACE',
                    text="Snap Every Vertex of Selected" if every else "Snap Selected to Surface")
        tool_button(column, settings, "closest_surface.snap_cursor", icon='PIVOT_CURSOR')
        tool_button(column, settings, "closest_surface.snap_origins", icon='OBJECT_ORIGIN')
        tool_button(column, settings, "closest_surface.snap_objects", icon='SNAP_VOLUME')
        row = column.row(align=True)
        tool_button(row, settings, "closest_surface.measure", icon='DRIVER_DISTANCE')
        live = row.row(align=True)
        live.enabled = bool(settings.live_options)  # it repeats a measurement
        live.prop(settings, "live_measure", text="", icon='REC' if settings.live_measure else 'PLAY', toggle=True)
        tool_button(column, settings, "closest_surface.align", icon='CON_OBJECTSOLVER')


class CLOSEST_SURFACE_PT_snap_options(SubPanel, bpy.types.Panel):
    """What the panel's Snap, Cursor and Origins buttons pass."""

    bl_label = "Snap Options"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        column, settings = _split_column(layout, context)
        column.prop(settings, "offset")
        _toggled(column, settings, "use_max_distance", "max_distance", "Limit")
        column.prop(settings, "influence", slider=True)
        column.prop(settings, "use_facing")
        obj = context.active_object
        if obj is not None and obj.type == 'MESH':
            column.prop_search(settings, "vertex_group", obj, "vertex_groups")
        else:
            column.prop(settings, "vertex_group")


class CLOSEST_SURFACE_PT_measure_options(SubPanel, bpy.types.Panel):
    """What the panel's Measure and heatmap buttons pass."""

    bl_label = "Measure Options"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        column, settings = _split_column(layout, context)
        _toggled(column, settings, "use_signed", "sign_method", "Signed")
        _toggled(column, settings, "use_select_beyond", "tolerance", "Select Beyond")
        column.prop(settings, "use_heatmap")
        heat = column.column()
        heat.active = settings.use_heatmap
        heat.prop(settings, "heatmap_range")
        if settings.heatmap_range == 'FIXED':
            heat.prop(settings, "heatmap_min")
            heat.prop(settings, "heatmap_max")
        heat.prop(settings, "heatmap_clamp")


class CLOSEST_SURFACE_PT_deviation(SubPanel, bpy.types.Panel):
    bl_label = "Deviation Map"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        column = layout.column(align=True)
        for signed, text in ((False, "Distance Ramp"), (True, "Signed Distance Ramp")):
            texture = heatmap.ramp_texture(signed, create=False)
            if texture is not None:
                column.label(text=text)
                column.template_color_ramp(texture, "color_ramp", expand=True)
        row = layout.row(align=True)
        settings = scene_settings(context)
        op = tool_button(row, settings, "closest_surface.measure", text="Heatmap", icon='COLORSET_04_VEC')
        op.use_heatmap = True
        op = tool_button(row, settings, "closest_surface.measure", text="Signed", icon='COLORSET_01_VEC')
        op.use_heatmap, op.use_signed = True, True
        layout.operator("closest_surface.export_measurement", icon='EXPORT')


class CLOSEST_SURFACE_PT_results(SubPanel, bpy.types.Panel):
    bl_label = "Last Result"

    def draw(self, context):
        layout = self.layout
        settings = scene_settings(context)
        if settings.live_measure and settings.live_status:
            layout.label(text=settings.live_status, icon='REC')
        elif settings.last_report:
            layout.label(text=settings.last_report, icon='INFO')
        if settings.last_measure:
            summary = json.loads(settings.last_measure)
            length = units.length_format(context.scene, [summary.get("max") or 0.0], digits=6)
            grid = layout.grid_flow(columns=2, even_columns=True)
            for key in ("count", "beyond", "min", "max", "mean", "median", "rms", "p95"):
                value = summary.get(key)
                grid.label(text=key.upper() if key in ("rms",) else key.title().replace("P95", "95th pct"))
                grid.label(text="-" if value is None else str(value) if key in ("count", "beyond") else length(value))
            for name, h in summary.get("hausdorff", {}).items():
                grid.label(text=f"Hausdorff {name}")
                grid.label(text=length(h['symmetric']))
                grid.label(text="Between the surfaces at most")
                grid.label(text=length(h['symmetric_bound']))
                grid.label(text="Closest approach")
                grid.label(text=f"{length(h['closest_approach_bound'])} to {length(h['closest_approach'])}")
            _draw_spots(layout, summary, length)


def _draw_spots(layout, summary, length):
    """The worst spots of a measurement, each with a button that goes to it."""
    worst = summary.get("worst")
    if not worst:
        return
    column = layout.column(align=True)
    column.label(text="Worst Spots")
    for number, spot in enumerate(worst, 1):
        row = column.row(align=True)
        row.label(text=f"{number}. {length(spot['distance'])}  {spot['source']} [{spot['index']}]")
        op = row.operator("closest_surface.select_spot", text="", icon='VIEWZOOM')
        op.source, op.index, op.location = spot["source"], spot["index"], spot["position"]
        op.size = summary.get("worst_radius", 0.0)


class CLOSEST_SURFACE_PT_overlay(SubPanel, bpy.types.Panel):
    bl_label = "Overlay"
    bl_options = {'DEFAULT_CLOSED'}

    def draw_header(self, context):
        self.layout.prop(scene_settings(context), "show_overlay", text="")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        settings = scene_settings(context)
        layout.active = settings.show_overlay
        column = layout.column()
        column.prop(settings, "overlay_depth")
        column.prop(settings, "overlay_levels")
        row = column.row(heading="Show")
        row.prop(settings, "overlay_show_tree", toggle=True)
        row.prop(settings, "overlay_show_spheres", toggle=True)
        row.prop(settings, "overlay_show_matches", toggle=True)
        row.prop(settings, "overlay_show_spots", toggle=True)
        column.prop(settings, "overlay_box_colour")
        column.prop(settings, "overlay_sphere_colour")
        column.prop(settings, "overlay_line_width")
        column.prop(settings, "overlay_max_nodes")
        if overlay.note():
            layout.label(text=overlay.note(), icon='INFO')


classes = (CLOSEST_SURFACE_PT_main, CLOSEST_SURFACE_PT_tools, CLOSEST_SURFACE_PT_snap_options,
           CLOSEST_SURFACE_PT_measure_options, CLOSEST_SURFACE_PT_overlay, CLOSEST_SURFACE_PT_deviation,
           CLOSEST_SURFACE_PT_results, CLOSEST_SURFACE_PT_advanced)

register, unregister = bpy.utils.register_classes_factory(classes)
