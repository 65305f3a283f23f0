"""Surface Probe: under the mouse, the closest point of the target surface, live.

A tool in the 3D viewport's toolbar (Object and Edit Mode) and the modal operator it
starts. Under the mouse the probe finds the point on the visible surface there (the
targets themselves looked through) or, where nothing is hit, the point under the mouse
on the view plane through the 3D cursor; it draws the line to that point's closest point
on the target and the distance in scene units. A click places the 3D cursor there
(Shift: turned to the surface normal), Ctrl+click snaps the selection (with the
panel's Snap Options), Esc or right-click leaves.

What the probe finds is :func:`probe`, a function of the view's matrices, the region's
size and the mouse position, so that it is tested with known cameras; its drawing is
:func:`draw_probe` and :func:`draw_probe_label`, tested in pixels offscreen.
"""

from dataclasses import dataclass
from typing import Optional

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..common import UserError, redraw_all
from ..drawing import geometry
from ..operators.operator_base import ReportingOperator, poll_modes
from ..operators.properties import AlignNormalProperties, TargetProperties, check_options
from ..scene import units
from ..scene.cursor_undo import move_cursor
from ..scene.surface import closest_on_surfaces
from ..state.remembered import remembered_options
from ..state.settings import scene_settings

PROBE_COLOUR = (0.2, 0.9, 1.0, 1.0)
#: What the status bar says while the probe runs, as Blender's own modal tools do.
STATUS = ("Surface Probe:  Click: 3D cursor there   Shift+Click: cursor along the normal   "
          "Ctrl+Click: snap the selection   Esc / Right-click: leave")
# Rays looked through a target this many times at most, to reach a surface behind it.
_LOOK_THROUGH = 16


@dataclass
class ProbeResult:
    """What the probe shows.

    Attributes
    ----------
    point : ndarray, shape (3,)
        World position under the mouse: on a surface hit, else on the view plane through the 3D cursor.
    on_surface : bool
        ``point`` lies on a surface the ray hit (not on the view plane).
    closest : ndarray, shape (3,)
        Its closest point on the targets (NaN where none was found).
    distance : float
    normal : ndarray, shape (3,)
        The target's interpolated unit normal at ``closest``.
    """

    point: np.ndarray
    on_surface: bool
    closest: np.ndarray
    distance: float
    normal: np.ndarray

    @property
    def found(self) -> bool:
        return bool(np.isfinite(self.distance))


def probe(scene, depsgraph, surfaces, targets, view, projection, size, mouse) -> Optional[ProbeResult]:
    """The probe for the mouse at pixel ``mouse`` of a region of ``size`` showing the view
    ``view``, ``projection`` (4x4): see the module. None where the ray meets neither a
    surface nor the view plane (the mouse beyond the horizon)."""
    origin, direction = geometry.mouse_ray(view, projection, size, mouse)
    names = {obj.name for obj in targets}
    start, point = Vector(origin), None
    for _ in range(_LOOK_THROUGH):
        hit, location, _normal, _index, obj, _matrix = scene.ray_cast(depsgraph, start, Vector(direction))
        if not hit:
            break
        if obj.original.name not in names:
            point = np.array(location)
            break
        start = location + Vector(direction) * 1e-6 * max(1.0, location.length)  # past the target's face
    on_surface = point is not None
    if not on_surface:
        forward = -np.linalg.inv(np.asarray(view, dtype=np.float64))[:3, 2]  # the view's direction
        point = geometry.ray_plane(origin, direction, np.array(scene.cursor.location), forward)
        if point is None:
            return None
    matches = closest_on_surfaces(surfaces, point[None])
    return ProbeResult(point=point, on_surface=on_surface, closest=matches.points[0],
                       distance=float(matches.distances[0]), normal=matches.normals[0])


def draw_probe(result, viewport_size, line_width=2.0):
    """Draw the probe's line and its two ends (world space, in the current view)."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    if result is None or not result.found:
        return
    ends = np.array([result.point, result.closest], dtype=np.float32)
    line = gpu.shader.from_builtin('POLYLINE_UNIFORM_COLOR')
    line.uniform_float("viewportSize", viewport_size)
    line.uniform_float("lineWidth", line_width)
    line.uniform_float("color", PROBE_COLOUR)
    batch_for_shader(line, 'LINES', {"pos": ends}).draw(line)
    dot = gpu.shader.from_builtin('POINT_UNIFORM_COLOR')
    dot.uniform_float("color", PROBE_COLOUR)
    gpu.state.point_size_set(8.0)
    batch_for_shader(dot, 'POINTS', {"pos": ends}).draw(dot)
    gpu.state.point_size_set(1.0)


def draw_probe_label(result, label, to_pixels, viewport_size):
    """Write ``label`` (the distance) beside the middle of the probe's line, in pixel
    space; ``to_pixels`` maps a world position to its pixel, or None out of view."""
    import blf
    import gpu

    from .offscreen import pixel_projection

    if result is None or not result.found:
        return
    at = to_pixels((result.point + result.closest) / 2)
    if at is None:
        return
    with gpu.matrix.push_pop():
        gpu.matrix.load_matrix(Matrix.Identity(4))
        gpu.matrix.load_projection_matrix(pixel_projection(*viewport_size))
        blf.size(0, 14)
        blf.color(0, *PROBE_COLOUR)
        blf.position(0, at[0] + 10, at[1] + 6, 0)
        blf.draw(0, label)


def distance_label(scene, result):
    """The distance, in the scene's units."""
    return units.length_format(scene, [result.distance], digits=5)(result.distance)


class CLOSEST_SURFACE_OT_probe(ReportingOperator, TargetProperties, AlignNormalProperties, bpy.types.Operator):
    """Show the closest point of the target surface to the point under the mouse, and the distance, as the mouse moves. Click: place the 3D cursor there (Shift: turned to the surface normal); Ctrl+Click: snap the selection; Esc or right-click: leave"""

    bl_idname = "closest_surface.probe"
    bl_label = "Surface Probe"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        if context.area is None or context.area.type != 'VIEW_3D':
            cls.poll_message_set("Works in a 3D viewport")
            return False
        return poll_modes(cls, context, {'OBJECT', 'EDIT_MESH'}, "Works in Object Mode or a mesh's Edit Mode")

    def invoke(self, context, event):
        try:
            check_options(self)
            self._targets, self._probe_surfaces = self._surfaces(context)
        except UserError as error:
            return self._refuse(error)
        self.result = None
        self._handles = (
            bpy.types.SpaceView3D.draw_handler_add(self._draw, (context,), 'WINDOW', 'POST_VIEW'),
            bpy.types.SpaceView3D.draw_handler_add(self._draw_label, (context,), 'WINDOW', 'POST_PIXEL'),
        )
        context.workspace.status_text_set(STATUS)
        self.follow(context, event)
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def follow(self, context, event):
        """Probe under the mouse of ``event`` in the region the tool runs in."""
        region, view = context.region, context.region_data
        self.result = probe(context.scene, context.evaluated_depsgraph_get(), self._probe_surfaces, self._targets,
                            view.view_matrix, view.window_matrix, (region.width, region.height),
                            (event.mouse_region_x, event.mouse_region_y))
        context.area.tag_redraw()

    def modal(self, context, event):
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS':
            self._end(context)
            return {'FINISHED'}
        if event.type in {'MOUSEMOVE', 'INBETWEEN_MOUSEMOVE'}:
            self.follow(context, event)
            return {'RUNNING_MODAL'}
        if event.type == 'LEFTMOUSE' and event.value == 'PRESS':
            self.click(context, ctrl=event.ctrl, shift=event.shift)
            return {'RUNNING_MODAL'}
        return {'PASS_THROUGH'}  # looking around, and what else the viewport does

    def click(self, context, ctrl=False, shift=False):
        """Ctrl: snap the selection (one undo step); else put the 3D cursor on the probe's
        closest point, turned to the normal with ``shift`` (one undo step)."""
        if self.result is None or not self.result.found:
            self.report({'WARNING'}, "Nothing of the target within reach under the mouse")
            return
        if ctrl:
            options = dict(remembered_options(scene_settings(context), "closest_surface.snap"), target=self.target,
                           target_collection=self.target_collection)
            try:
                bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, **options)
            except RuntimeError as error:  # its refusal, as its report says
                self.report({'WARNING'}, str(error).removeprefix("Error: ").strip())
            return
        cursor = context.scene.cursor
        rotation = self._turned(cursor.matrix, self.result.normal) if shift else None
        move_cursor(context.scene, self.result.closest.tolist(), rotation)
        bpy.ops.ed.undo_push(message="Surface Probe: 3D Cursor")
        self.report({'INFO'}, f"Cursor on the surface, {distance_label(context.scene, self.result)} from the probe")

    def cancel(self, context):
        self._end(context)

    def _end(self, context):
        for handle in self._handles:
            bpy.types.SpaceView3D.draw_handler_remove(handle, 'WINDOW')
        self._handles = ()
        context.workspace.status_text_set(None)
        redraw_all(context)

    def _draw(self, context):
        draw_probe(self.result, (context.region.width, context.region.height))

    def _draw_label(self, context):
        from bpy_extras.view3d_utils import location_3d_to_region_2d

        if self.result is None or not self.result.found:
            return
        region, view = context.region, context.region_data
        draw_probe_label(self.result, distance_label(context.scene, self.result),
                         lambda position: location_3d_to_region_2d(region, view, Vector(position)),
                         (region.width, region.height))


class SurfaceProbeTool(bpy.types.WorkSpaceTool):
    """The toolbar's Surface Probe in Object Mode: click in the viewport to start probing."""

    bl_space_type = 'VIEW_3D'
    bl_context_mode = 'OBJECT'
    bl_idname = "closest_surface.probe"
    bl_label = "Surface Probe"
    bl_description = ("Show the closest point of the target surface under the mouse, with the distance; click to "
                      "start, then click to place the 3D cursor there, Ctrl+Click to snap the selection, Esc to leave")
    bl_icon = "ops.generic.cursor"
    bl_keymap = (("closest_surface.probe", {"type": 'LEFTMOUSE', "value": 'PRESS'}, None),)


class SurfaceProbeEditTool(SurfaceProbeTool):
    """The toolbar's Surface Probe in a mesh's Edit Mode."""

    bl_context_mode = 'EDIT_MESH'


classes = (CLOSEST_SURFACE_OT_probe,)
TOOLS = (SurfaceProbeTool, SurfaceProbeEditTool)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    for tool in TOOLS:
        bpy.utils.register_tool(tool, separator=tool is TOOLS[0])


def unregister():
    for tool in reversed(TOOLS):
        bpy.utils.unregister_tool(tool)
    _unregister_classes()
