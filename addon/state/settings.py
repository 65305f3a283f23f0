"""Scene settings behind the sidebar panel and the operators' defaults."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty, StringProperty

from ... import core
from ..common import is_target_type
from .remembered import option

_STRUCTURE_ITEMS = [
    (name, name, (cls.__doc__ or "").strip().splitlines()[0]) for name, cls in core.STRUCTURES.items()
]
# What the tools search on a target, as Geometry Nodes' Geometry Proximity node offers.
ELEMENT_ITEMS = [
    ('FACES', "Faces", "The closest point on the target's surface"),
    ('EDGES', "Edges", "The closest point on the target's edges (wireframes, outlines, loose edges)"),
    ('POINTS', "Points", "The closest of the target's vertices (point clouds, scans without faces)"),
]


def _is_target_type(_self, obj):
    return is_target_type(obj)


# Per toggle, called as ``f(settings, context)`` when it changes: the overlay and live
# measurement subscribe when they register, so that the settings need not know them.
_listeners = {"show_overlay": None, "live_measure": None}


def subscribe(toggle, listener):
    """Have ``listener(settings, context)`` called when the setting ``toggle`` ("show_overlay"
    or "live_measure") changes (None: nobody)."""
    if toggle not in _listeners:
        raise KeyError(f"no toggle {toggle!r}: one of {sorted(_listeners)}")
    _listeners[toggle] = listener


def _notifier(toggle):
    def notify(settings, context):
        if _listeners[toggle] is not None:
            _listeners[toggle](settings, context)
    return notify


class ClosestSurfaceSettings(bpy.types.PropertyGroup):
    target: PointerProperty(
        name="Target", type=bpy.types.Object, poll=_is_target_type,
        description="Object whose surface the tools snap to and measure against (a mesh, a curve, surface, text or metaball as the mesh Blender makes of it, or a point cloud's points)",
    )
    target_collection: PointerProperty(
        name="Target Collection", type=bpy.types.Collection,
        description="Use every mesh, curve, surface, text, metaball and point cloud in this collection as a target (the closest over all); overrides Target",
    )
    target_element: EnumProperty(
        name="Target Element", items=ELEMENT_ITEMS, default='FACES',
        description="What of the target the tools search: its faces, its edges or its vertices",
    )
    structure: EnumProperty(
        name="Structure", items=_STRUCTURE_ITEMS, default=core.DEFAULT_STRUCTURE.__name__,
        description="Search structure built over the target's faces, edges or points",
    )
    threads: IntProperty(
        name="Threads", default=1, min=1, max=64,
        description="Threads building the tree and searching blocks of points at once (on 2 cores, 2 searched "
                    "1.5-1.7x as fast, and built up to 1.3x as fast from 250k triangles up)",
    )
    leaf_size: IntProperty(
        name="Leaf Size", default=8, min=1, max=256,
        description="Items per leaf (or per grid cell) of the search structure",
    )
    show_overlay: BoolProperty(
        name="Show Overlay", default=False, update=_notifier("show_overlay"),
        description="Draw the target's search tree and the last matches in the viewport",
    )
    overlay_depth: IntProperty(name="Depth", default=4, min=0, max=64, description="First tree depth drawn (the root is 0)")
    overlay_levels: IntProperty(name="Levels", default=1, min=1, max=64, description="How many depths to draw from Depth down")
    overlay_show_tree: BoolProperty(name="Nodes", default=True, description="Draw the node boxes (oriented for the covariance tree)")
    overlay_show_spheres: BoolProperty(name="Spheres", default=False, description="Draw the triangles' bounding spheres (sphere structures)")
    overlay_show_matches: BoolProperty(name="Matches", default=True, description="Draw lines from measured points to their closest points, coloured by distance")
    overlay_show_spots: BoolProperty(
        name="Spots", default=True,
        description="Mark the last measurement's worst spots (or its largest deviation), numbered, with their distances",
    )
    overlay_max_nodes: IntProperty(
        name="Node Limit", default=20000, min=1, max=1000000,
        description="Draw at most this many nodes so the viewport stays interactive",
    )
    overlay_line_width: FloatProperty(name="Line Width", default=1.5, min=0.5, max=10.0, subtype='PIXEL',
                                      description="Width of the overlay's lines, in pixels")
    overlay_box_colour: FloatVectorProperty(
        name="Node Colour", subtype='COLOR', size=4, min=0.0, max=1.0, default=(1.0, 0.6, 0.1, 0.9),
        description="Colour of the node boxes (and cells) drawn",
    )
    overlay_sphere_colour: FloatVectorProperty(
        name="Sphere Colour", subtype='COLOR', size=4, min=0.0, max=1.0, default=(0.35, 0.7, 1.0, 0.6),
        description="Colour of the triangles' bounding spheres drawn",
    )
    cursor_step: StringProperty(
        name="Cursor Step", options={'HIDDEN', 'SKIP_SAVE'},
        description="Internal: the cursor move this undo state belongs to",
    )
    state_step: StringProperty(
        name="State Step", options={'HIDDEN', 'SKIP_SAVE'},
        description="Internal: the matches, measurement and legend shown in this undo state",
    )
    live_measure: BoolProperty(
        name="Live", default=False, update=_notifier("live_measure"),
        description="Repeat the last Measure Distances (its options, its sources and targets) whenever they change: "
        "edits, sculpting, transforms, the target's deformation and frames as the timeline plays. Adds no undo steps; "
        "off when a file is loaded",
    )
    live_options: StringProperty(
        name="Live Options", options={'HIDDEN', 'SKIP_SAVE'},
        description="Internal: the last Measure Distances call's options, as JSON, which Live repeats",
    )
    live_status: StringProperty(name="Live Status", options={'SKIP_SAVE'},
                                description="What the last live update did, or why it could not")
    # The options an artist sets once, which the panel's buttons pass to the tools (see remembered.py).
    offset: option("offset")
    use_max_distance: option("use_max_distance")
    max_distance: option("max_distance")
    vertex_group: option("vertex_group")
    influence: option("influence")
    use_facing: option("use_facing")
    use_signed: option("use_signed")
    sign_method: option("sign_method")
    use_heatmap: option("use_heatmap")
    heatmap_range: option("heatmap_range")
    heatmap_min: option("heatmap_min")
    heatmap_max: option("heatmap_max")
    heatmap_clamp: option("heatmap_clamp")
    use_select_beyond: option("use_select_beyond")
    tolerance: option("tolerance")
    last_report: StringProperty(name="Last Result", description="Summary of the last operation")
    last_measure: StringProperty(
        name="Last Measurement", description="Statistics of the last measurement, as JSON",
    )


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
