"""Viewport overlay: the search tree's nodes and the last matches, drawn with ``gpu``.

Geometry comes from ``drawing.geometry``; batches are made on the first draw after
the data or the settings change, never at import or register time. Drawing is
``draw(batches, viewport_size, ...)``, a function of its data and the viewport size, so
tests and the demo draw it offscreen from a camera (see :func:`render_offscreen`).
The draw handler does nothing in background mode, where Blender never calls it.
"""

import bpy
import numpy as np
from mathutils import Matrix

from ..common import is_target_type, redraw_all
from ..drawing import geometry
from ..scene import units
from ..scene.surface import cached_surface
from ..state import shown
from ..state.settings import scene_settings, subscribe
from .offscreen import draw_pixels

_state = {"handle": None, "labels": None, "key": None, "batches": None, "note": ""}
# The worst spots' markers and labels.
SPOT_COLOUR = (1.0, 0.25, 0.55, 1.0)


def clear():
    """Forget the batches (file load, unregister)."""
    _state.update(key=None, batches=None, note="")


class OverlayData:
    """What to draw, as numpy arrays in world space.

    Attributes
    ----------
    box_lines, sphere_lines, match_lines : ndarray (2k, 3) float32
    match_colours : ndarray (2k, 4) float32
    dots : ndarray (n, 3) float32 (closest points)
    spot_lines : ndarray (6k, 3) float32
        A cross at each of the last measurement's worst spots (see :func:`spots`).
    shown, total : int
        Nodes drawn and nodes in the chosen depth range.
    """

    def __init__(self):
        self.box_lines = np.empty((0, 3), np.float32)
        self.sphere_lines = np.empty((0, 3), np.float32)
        self.match_lines = np.empty((0, 3), np.float32)
        self.match_colours = np.empty((0, 4), np.float32)
        self.dots = np.empty((0, 3), np.float32)
        self.spot_lines = np.empty((0, 3), np.float32)
        self.shown = self.total = 0


def spots(scene):
    """The spots the overlay marks: the last measurement's worst spots, or else its
    largest deviation; ``(positions (k, 3), labels)``, the labels numbered with their
    distances in the scene's unit."""
    from ..operators.measure import last_measurement

    summary = last_measurement["summary"]
    if not summary or not scene.closest_surface.overlay_show_spots or "largest" not in summary:
        return np.empty((0, 3)), []  # nothing measured, or nothing found within reach
    marked = summary.get("worst") or [summary["largest"]]
    positions = np.array([s["position"] for s in marked], dtype=np.float64)
    length = units.length_format(scene, [abs(s["distance"]) for s in marked])
    return positions, [f"{number}: {length(s['distance'])}" for number, s in enumerate(marked, 1)]


def _spot_size():
    """Half the neighbourhood a worst spot stands for (the marker's arm), or of 2% of the
    measured points' extent (computed when the batches are made, not at every redraw)."""
    from ..operators.measure import last_measurement

    radius = last_measurement["summary"].get("worst_radius")
    if not radius:
        measured = np.concatenate([row.world for row in last_measurement["rows"]])
        radius = 0.02 * float(np.linalg.norm(np.ptp(measured, axis=0)))
    return 0.5 * radius


def overlay_surfaces(scene):
    """The cached surfaces of the panel's target (or target collection)."""
    settings = scene.closest_surface
    objects = []
    if settings.target_collection is not None:
        objects = [o for o in settings.target_collection.all_objects if is_target_type(o)]
    elif settings.target is not None:
        objects = [settings.target]
    pairs = [(o, cached_surface(o.name_full)) for o in objects]
    return [(o, s) for o, s in pairs if s is not None]


def overlay_data(scene):
    """Gather the geometry the scene's overlay settings ask for."""
    settings = scene.closest_surface
    data = OverlayData()
    boxes, spheres = [], []
    budget = settings.overlay_max_nodes
    for _obj, surface in overlay_surfaces(scene):
        structure = surface.structure
        depths = range(settings.overlay_depth, settings.overlay_depth + settings.overlay_levels)
        if settings.overlay_show_tree:
            # The bucket grid is drawn as its occupied cells, the others as their node boxes.
            geometry_of = getattr(structure, "cells", structure.node_boxes)
            corners = np.concatenate([geometry_of(d) for d in depths])
            data.total += len(corners)
            keep = geometry.capped(len(corners), max(budget - data.shown, 0))
            data.shown += len(keep)
            boxes.append(geometry.box_lines(corners[keep]))
        if settings.overlay_show_spheres and hasattr(structure, "spheres"):
            centres, radii = structure.spheres()
            keep = geometry.capped(len(radii), max(budget // 4, 1))
            spheres.append(geometry.sphere_lines(centres[keep], radii[keep], segments=16))
    if boxes:
        data.box_lines = np.concatenate(boxes)
    if spheres:
        data.sphere_lines = np.concatenate(spheres)
    if settings.overlay_show_matches and shown.matches():
        sources, closest, distances = (np.concatenate(parts) for parts in zip(*shown.matches().values()))
        keep = geometry.capped(len(distances), budget * 4)
        lines, found = geometry.match_lines(sources[keep], closest[keep])
        colours = geometry.distance_colours(distances[keep][found])
        data.match_lines = lines
        data.match_colours = np.repeat(colours, 2, axis=0)
        data.dots = np.ascontiguousarray(closest[keep][found], dtype=np.float32)
    positions, _ = spots(scene)
    if len(positions):
        data.spot_lines = geometry.spot_markers(positions, _spot_size())
    return data


def batches_for(data):
    """GPU batches for ``data`` (call with a GPU context)."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    uniform = gpu.shader.from_builtin('POLYLINE_UNIFORM_COLOR')
    flat = gpu.shader.from_builtin('POLYLINE_FLAT_COLOR')
    point = gpu.shader.from_builtin('POINT_UNIFORM_COLOR')
    batches = {}
    if len(data.box_lines):
        batches["boxes"] = (uniform, batch_for_shader(uniform, 'LINES', {"pos": data.box_lines}))
    if len(data.sphere_lines):
        batches["spheres"] = (uniform, batch_for_shader(uniform, 'LINES', {"pos": data.sphere_lines}))
    if len(data.match_lines):
        batches["matches"] = (flat, batch_for_shader(flat, 'LINES', {"pos": data.match_lines, "color": data.match_colours}))
        batches["dots"] = (point, batch_for_shader(point, 'POINTS', {"pos": data.dots}))
    if len(data.spot_lines):
        batches["spots"] = (uniform, batch_for_shader(uniform, 'LINES', {"pos": data.spot_lines}))
    return batches


def draw(batches, viewport_size, line_width=1.5, box_colour=(1.0, 0.6, 0.1, 0.9),
         sphere_colour=(0.35, 0.7, 1.0, 0.6), dot_colour=(1.0, 1.0, 1.0, 1.0), dot_size=5.0):
    """Draw overlay batches with the current view and projection matrices."""
    import gpu

    gpu.state.blend_set('ALPHA')
    gpu.state.depth_test_set('LESS_EQUAL')
    for name, colour in (("boxes", box_colour), ("spheres", sphere_colour), ("matches", None)):
        if name in batches:
            shader, batch = batches[name]
            shader.bind()
            shader.uniform_float("viewportSize", viewport_size)
            shader.uniform_float("lineWidth", line_width)
            if colour is not None:
                shader.uniform_float("color", colour)
            batch.draw(shader)
    if "dots" in batches:
        shader, batch = batches["dots"]
        gpu.state.point_size_set(dot_size)
        shader.bind()
        shader.uniform_float("color", dot_colour)
        batch.draw(shader)
    gpu.state.depth_test_set('NONE')
    gpu.state.blend_set('NONE')


def _current_batches(scene):
    """Batches for the scene, rebuilt only when data or settings changed."""
    settings = scene.closest_surface
    surfaces = overlay_surfaces(scene)
    key = (
        tuple(s.revision for _, s in surfaces), settings.overlay_depth, settings.overlay_levels,
        settings.overlay_show_tree, settings.overlay_show_spheres, settings.overlay_show_matches,
        settings.overlay_max_nodes, shown.matches_version(), settings.overlay_show_spots, _measurement_key(),
    )
    if _state["key"] != key:
        data = overlay_data(scene)
        _state["batches"] = batches_for(data)
        _state["key"] = key
        _state["note"] = f"Showing {data.shown} of {data.total} nodes" if data.shown < data.total else ""
    return _state["batches"], surfaces


def _measurement_key():
    """Changes whenever the last measurement does (undo and redo included)."""
    from ..operators.measure import last_measurement

    return last_measurement["version"]


def _model_matrix(surfaces):
    """Follow the object's transform since the structure was built (one target)."""
    if len(surfaces) != 1:
        return Matrix.Identity(4)
    obj, surface = surfaces[0]
    return obj.matrix_world @ Matrix(surface.matrix.tolist()).inverted_safe()


def draw_scene(scene, viewport_size):
    """Draw the scene's overlay with the current matrices (viewport or offscreen)."""
    import gpu

    settings = scene.closest_surface
    if not settings.show_overlay:
        return
    batches, surfaces = _current_batches(scene)
    with gpu.matrix.push_pop():
        gpu.matrix.multiply_matrix(_model_matrix(surfaces))
        draw(batches, viewport_size, settings.overlay_line_width, tuple(settings.overlay_box_colour),
             tuple(settings.overlay_sphere_colour))
    if "spots" in batches:  # where the measurement found them, in front of everything
        shader, batch = batches["spots"]
        gpu.state.blend_set('ALPHA')
        shader.bind()
        shader.uniform_float("viewportSize", viewport_size)
        shader.uniform_float("lineWidth", settings.overlay_line_width + 1.0)
        shader.uniform_float("color", SPOT_COLOUR)
        batch.draw(shader)
        gpu.state.blend_set('NONE')


def draw_spot_labels(scene, to_pixels, viewport_size):
    """Write each marked spot's label beside it, in pixel space; ``to_pixels`` maps a
    world position to its (x, y) pixel, or None where it is not in view."""
    import blf
    import gpu

    from .offscreen import pixel_projection

    if not scene.closest_surface.show_overlay:
        return
    positions, labels = spots(scene)
    font = 0
    with gpu.matrix.push_pop():
        gpu.matrix.load_matrix(Matrix.Identity(4))
        gpu.matrix.load_projection_matrix(pixel_projection(*viewport_size))
        blf.size(font, 13)
        blf.color(font, *SPOT_COLOUR)
        for position, label in zip(positions, labels):
            at = to_pixels(position)
            if at is not None:
                blf.position(font, at[0] + 8, at[1] + 6, 0)
                blf.draw(font, label)


def _draw_labels_callback():
    from bpy_extras.view3d_utils import location_3d_to_region_2d

    context = bpy.context
    region, view = context.region, context.region_data
    if context.scene is None or region is None or view is None:
        return
    draw_spot_labels(context.scene, lambda p: location_3d_to_region_2d(region, view, p), (region.width, region.height))


def _draw_callback():
    context = bpy.context
    region = context.region
    if context.scene is None or region is None:
        return
    draw_scene(context.scene, (region.width, region.height))


def render_offscreen(scene, camera, width, height):
    """Draw the scene's overlay from ``camera`` into an offscreen buffer.

    Returns
    -------
    ndarray, shape (height, width, 4), float32
        RGBA pixels, row 0 at the bottom, transparent where nothing was drawn.
    """
    view = camera.matrix_world.inverted()
    projection = camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=width, y=height)
    matrix = np.array(projection @ view)

    def to_pixels(position):
        h = matrix @ np.append(position, 1.0)
        if h[3] <= 0:
            return None
        return (h[0] / h[3] + 1) / 2 * width, (h[1] / h[3] + 1) / 2 * height

    def draw_all():
        draw_scene(scene, (width, height))
        draw_spot_labels(scene, to_pixels, (width, height))

    return draw_pixels(width, height, view, projection, draw_all)


def note():
    """Panel note when the node cap hides some nodes."""
    return _state["note"]


def set_enabled(enabled):
    """Add or remove the viewport draw handler (no GPU work happens here)."""
    handle = _state["handle"]
    if enabled and handle is None:
        _state["handle"] = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), 'WINDOW', 'POST_VIEW')
        _state["labels"] = bpy.types.SpaceView3D.draw_handler_add(_draw_labels_callback, (), 'WINDOW', 'POST_PIXEL')
    elif not enabled and handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(handle, 'WINDOW')
        bpy.types.SpaceView3D.draw_handler_remove(_state["labels"], 'WINDOW')
        _state.update(handle=None, labels=None, key=None, batches=None)


def is_enabled():
    return _state["handle"] is not None


def _on_show_overlay(settings, context):
    """Follow the Show Overlay setting."""
    set_enabled(settings.show_overlay)
    redraw_all(context)


class CLOSEST_SURFACE_OT_overlay(bpy.types.Operator):
    """Show or hide the search tree and the last matches in the viewport"""

    bl_idname = "closest_surface.overlay"
    bl_label = "Toggle Overlay"
    bl_options = {'REGISTER'}

    def execute(self, context):
        settings = scene_settings(context)
        settings.show_overlay = not settings.show_overlay
        return {'FINISHED'}


classes = (CLOSEST_SURFACE_OT_overlay,)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    subscribe("show_overlay", _on_show_overlay)


def unregister():
    subscribe("show_overlay", None)
    set_enabled(False)
    clear()
    _unregister_classes()
