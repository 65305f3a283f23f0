"""The options an artist sets once: defined here once, for the scene's settings (where
the panel keeps them) and for the operators (where a call gets them).

A panel button copies the scene's values into the call it makes (see ``ui/panel.py``),
so a click uses what the panel shows and its redo panel adjusts that one call; a
script's call gets what it passes, else the defaults, whatever the panel holds.
"""

from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

_DEFINITIONS = {
    "offset": (FloatProperty, dict(
        name="Offset", default=0.0, unit='LENGTH', subtype='DISTANCE',
        description="Distance to keep from the surface along its interpolated normal "
        "(from edges and points: away from them, towards where the point was)")),
    "use_max_distance": (BoolProperty, dict(
        name="Limit Distance", default=False,
        description="Leave points farther from the surface than Max Distance alone")),
    "max_distance": (FloatProperty, dict(
        name="Max Distance", default=1.0, soft_min=0.0, unit='LENGTH', subtype='DISTANCE',
        description="Points farther than this are left alone and reported")),
    "vertex_group": (StringProperty, dict(
        name="Vertex Group", description="Only move this group's vertices, each weighted by its weight")),
    "influence": (FloatProperty, dict(
        name="Influence", default=1.0, soft_min=0.0, soft_max=1.0, subtype='FACTOR',
        description="Fraction of the way to move towards the surface (times the vertex-group weight)")),
    "use_facing": (BoolProperty, dict(
        name="Facing Only", default=False,
        description="Ignore target faces whose normal points away from the vertex normal, "
        "so thin shells do not snap through to their back side (vertices in no face and points of point clouds or "
        "curves have no normal of their own and take the nearest face)")),
    "use_signed": (BoolProperty, dict(
        name="Signed", default=False, description="Negative inside the target, positive outside")),
    "sign_method": (EnumProperty, dict(
        name="Sign", default='pseudonormal', description="How inside is told from outside (with Signed)",
        items=[('pseudonormal', "Pseudo-Normal", "Exact and fast on closed, consistently oriented meshes"),
               ('winding_number', "Winding Number", "For open meshes, holes and some inverted faces")])),
    "use_heatmap": (BoolProperty, dict(
        name="Heatmap", default=False,
        description="Colour the vertices by distance (attribute 'surface_distance_color') and show a legend")),
    "heatmap_range": (EnumProperty, dict(
        name="Range", default='DATA', description="The distances the heatmap's colours and the histogram span",
        items=[('DATA', "From Data", "Span the measured distances (symmetric about 0 when signed)"),
               ('FIXED', "Fixed", "Span Range Min to Range Max")])),
    "heatmap_min": (FloatProperty, dict(
        name="Range Min", default=0.0, unit='LENGTH', subtype='DISTANCE',
        description="The distance the ramp's first colour stands for (with a Fixed range)")),
    "heatmap_max": (FloatProperty, dict(
        name="Range Max", default=0.1, unit='LENGTH', subtype='DISTANCE',
        description="The distance the ramp's last colour stands for (with a Fixed range)")),
    "heatmap_clamp": (BoolProperty, dict(
        name="Clamp", default=True, description="Distances outside the range take the end colours (else grey)")),
    "use_select_beyond": (BoolProperty, dict(
        name="Select Beyond Tolerance", default=False,
        description="Select the vertices farther from the target than Tolerance")),
    "tolerance": (FloatProperty, dict(
        name="Tolerance", default=0.01, soft_min=0.0, unit='LENGTH', subtype='DISTANCE',
        description="Distance beyond which Select Beyond Tolerance selects vertices (and, signed over a frame range, "
        "how deep inside a frame counts as inside)")),
}

#: What each panel button takes from the scene's settings.
BY_OPERATOR = {
    "closest_surface.snap": ("offset", "use_max_distance", "max_distance", "vertex_group", "influence", "use_facing"),
    "closest_surface.snap_cursor": ("offset",),
    "closest_surface.snap_origins": ("offset", "use_max_distance", "max_distance"),
    "closest_surface.snap_objects": ("offset", "use_max_distance", "max_distance"),
    "closest_surface.measure": ("use_max_distance", "max_distance", "use_signed", "sign_method", "use_heatmap",
                                "heatmap_range", "heatmap_min", "heatmap_max", "heatmap_clamp", "use_select_beyond",
                                "tolerance"),
    "closest_surface.align": ("use_max_distance", "max_distance"),
}


def option(name, **extra):
    """The property ``name`` (one of the remembered options), with ``extra`` settings
    (say ``options={'SKIP_SAVE'}`` for an operator's)."""
    kind, settings = _DEFINITIONS[name]
    return kind(**settings, **extra)


def operator_option(name):
    """The property ``name`` as an operator has it: every call gets exactly what it passes."""
    return option(name, options={'SKIP_SAVE'})


def remembered_names():
    """Every remembered option's name."""
    return tuple(_DEFINITIONS)


def remembered_options(settings, idname):
    """The options the scene's ``settings`` hold for the operator ``idname``, by name."""
    return {name: getattr(settings, name) for name in BY_OPERATOR.get(idname, ())}


def fill_call(properties, settings, idname):
    """Copy the scene's ``settings`` into the ``properties`` of a panel button's call of
    the operator ``idname``."""
    for name, value in remembered_options(settings, idname).items():
        setattr(properties, name, value)
