"""Align a mesh or point cloud object onto the target surface by ICP (moves its matrix, not its vertices)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from mathutils import Matrix

from ... import core
from ..common import UserError, WorkFailed, check_editable, check_evaluated, put_transform, source_object, transform_state
from ..drawing.geometry import capped
from ..scene import units
from ..scene.progress import Progress
from ..scene.surface import read_surface
from .operator_base import SteppedOperator, poll_modes
from .properties import LimitProperties, TargetProperties

# Points used from the source: more only slow the fit down.
_MAX_POINTS = 200_000
# Objects whose points are their shape: a curves object is drawn through or near its
# control points, not at them, so fitting those would fit another shape.
_ALIGNED_TYPES = ('MESH', 'POINTCLOUD')
# ICP iterations per timer event when run from a click.
_ITERATIONS_PER_STEP = 5


class CLOSEST_SURFACE_OT_align(SteppedOperator, TargetProperties, LimitProperties, bpy.types.Operator):
    """Move the source object (its transform, not its vertices) so that its surface fits the target's, by iterative closest points. Esc cancels"""

    bl_idname = "closest_surface.align"
    bl_label = "Align to Surface"
    bl_options = {'REGISTER', 'UNDO'}

    source: StringProperty(options={'SKIP_SAVE'}, name="Source",
                           description="Object to move; empty uses the active object (or the selected one that is not the target)")
    method: EnumProperty(
        options={'SKIP_SAVE'}, name="Method", default='point_to_plane',
        description="What each ICP step minimises: distances to the surface's tangent planes, or to the closest points",
        items=[('point_to_plane', "Point to Plane", "Fast convergence on surfaces"),
               ('point_to_point', "Point to Point", "Closed-form steps; allows uniform scale")],
    )
    use_scale: BoolProperty(options={'SKIP_SAVE'}, name="Uniform Scale", default=False,
                            description="Also fit a uniform scale (Point to Point)")
    overlap: FloatProperty(options={'SKIP_SAVE'}, name="Overlap", default=1.0, soft_min=0.05, soft_max=1.0, subtype='FACTOR',
                           description="Use only this fraction of the closest pairs (for partial scans and outliers)")
    iterations: IntProperty(options={'SKIP_SAVE'}, name="Iterations", default=100, soft_min=1, soft_max=10000,
                            description="Most ICP steps to take before giving up")
    use_principal_axes: BoolProperty(options={'SKIP_SAVE'}, name="Coarse Start", default=False,
                                     description="Start from matching principal axes, for misalignments over about 30 degrees")

    @classmethod
    def poll(cls, context):
        return poll_modes(cls, context, {'OBJECT'}, "Works in Object Mode")

    def _prepare(self, context):
        """The target, the source, the target's structure and the source's points: a
        generator, which yields while the structure is built."""
        if self.method == 'point_to_plane':
            if self.use_scale:
                raise UserError("Uniform Scale needs Method Point to Point: switch Method, or clear Uniform Scale")
            self._need_faces(context, "Point to Plane (the default method)")
        targets = resolve_single_target(self, context)
        source = self._source(context, targets[0])
        check_editable(source)
        _, surfaces = yield from self._surface_steps(context, targets)
        points = _world_points(source, context.evaluated_depsgraph_get())
        return targets[0], source, surfaces[0].structure, points

    def _source(self, context, target):
        if self.source:
            obj = source_object(self.source, "source", _ALIGNED_TYPES)
        else:
            active = context.active_object
            candidates = [o for o in context.selected_objects if o.type in _ALIGNED_TYPES and o != target]
            obj = active if active in candidates else (candidates[0] if candidates else None)
            if obj is None:
                raise UserError("Nothing to align: select the mesh or point cloud object to move (other than the target)")
        if obj == target:
            raise UserError(f"'{obj.name}' is the target itself: choose another object to align")
        return obj

    def _options(self):
        return dict(method=self.method, scale=self.use_scale, max_distance=self.limit(), overlap=self.overlap)

    def draw(self, context):
        layout = self.begin_draw(context)
        layout.prop_search(self, "source", context.scene, "objects")
        layout.prop(self, "method")
        if self.method == 'point_to_point':  # a scale is fitted in closed form only there
            layout.prop(self, "use_scale")
        self.draw_limit(layout)
        layout.prop(self, "overlap", slider=True)
        layout.prop(self, "iterations")
        layout.prop(self, "use_principal_axes")
        self.draw_advanced(layout)

    cancel_label = "Alignment cancelled"

    def _steps(self, context, interactive):
        target, source, structure, points = yield from self._prepare(context)
        with Progress(context, "Aligning") as progress:
            if not interactive:
                result = _aligned(points, structure, max_iterations=self.iterations, principal_axes=self.use_principal_axes,
                                  progress=progress.update, **self._options())
                return self._apply(context, target, source, result)
            # From a click: a few iterations per timer event, the object shown where they put it.
            start_matrix, start_transform = source.matrix_world.copy(), transform_state(source)
            result, done = None, 0
            try:
                while True:
                    latest = _aligned(points, structure, max_iterations=min(_ITERATIONS_PER_STEP, self.iterations - done),
                                      initial=None if result is None else result.transform,
                                      principal_axes=self.use_principal_axes and result is None, **self._options())
                    done += latest.iterations
                    result = latest if result is None else _continued(result, latest, done)
                    source.matrix_world = Matrix(latest.transform.tolist()) @ start_matrix
                    progress.update(done, self.iterations)
                    if latest.converged or done >= self.iterations:
                        break
                    yield
            finally:
                put_transform(source, start_transform)  # cancelled, failed, or to be applied once
                context.view_layer.update()  # matrix_world with it
        return self._apply(context, target, source, result)

    def _apply(self, context, target, source, result):
        if not result.converged:
            raise WorkFailed(f"Alignment of '{source.name}' failed: {result.warnings[0]}; nothing was moved")
        source.matrix_world = Matrix(result.transform.tolist()) @ source.matrix_world
        for warning in result.warnings:
            self.report({'WARNING'}, warning[0].upper() + warning[1:])
        length = units.length_format(context.scene, [result.rms_before, result.rms_after])
        before = "no pairs within Max Distance" if result.rms_before == float("inf") else length(result.rms_before)
        done = (f"'{source.name}' onto '{target.name}': RMS {before} -> {length(result.rms_after)} "
                f"({result.relative_rms:.2%} of the target's size) in {result.iterations} iterations, "
                f"{result.inlier_fraction:.0%} of points used")
        # A poor fit is never called aligned: it was moved, and undo takes it back.
        message = f"Poor fit, moved {done}; undo to put it back" if result.poor else f"Aligned {done}"
        return self._finish(context, message, transform=result.transform.tolist(),
                            rms_before=None if result.rms_before == float("inf") else result.rms_before,
                            rms_after=result.rms_after, relative_rms=result.relative_rms, poor=result.poor,
                            iterations=result.iterations, inlier_fraction=result.inlier_fraction,
                            warnings=result.warnings)


def _aligned(points, structure, **options):
    try:
        return core.align(points, structure, **options)
    except ValueError as error:
        raise UserError(str(error)) from None


def _continued(first, latest, iterations):
    """A result covering every slice so far: the first RMS, the latest everything else
    (its note on not converging counts the iterations of all slices)."""
    latest.rms_before = first.rms_before
    slice_note = f"did not converge in {latest.iterations} iterations"
    latest.warnings = [note.replace(slice_note, f"did not converge in {iterations} iterations") for note in latest.warnings]
    latest.iterations = iterations
    return latest


def resolve_single_target(operator, context):
    targets = operator.targets(context)
    if len(targets) != 1:
        raise UserError(f"Align needs one target object; the collection has {len(targets)}: name one with target=")
    return targets


def _world_points(obj, depsgraph):
    """The evaluated vertices (or points) of ``obj`` in world space (a spread subset of large ones)."""
    check_evaluated(obj, depsgraph, "source")
    vertices = read_surface(obj, depsgraph, "POINTS")[0]
    if len(vertices) < 3:
        raise UserError(f"'{obj.name}' has fewer than 3 vertices: nothing to fit")
    if len(vertices) > _MAX_POINTS:
        vertices = vertices[capped(len(vertices), _MAX_POINTS)]
    return vertices


classes = (CLOSEST_SURFACE_OT_align,)

register, unregister = bpy.utils.register_classes_factory(classes)
