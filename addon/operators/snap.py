"""Snap vertices, the 3D cursor or object origins onto the closest surface point."""

import time

import bpy
import numpy as np
from bpy.props import StringProperty
from mathutils import Vector

from ..common import UserError, check_editable, is_target_type
from ..scene import units
from ..scene.cursor_undo import move_cursor
from ..scene.progress import Progress
from ..scene.sources import measured_noun, resolve_sources
from ..scene.surface import closest_in_slices, closest_on_surfaces, read_surface
from ..state import shown
from ..state.remembered import operator_option
from .operator_base import STEP_POINTS, PointTool, ReportingOperator, SteppedOperator, poll_modes
from .properties import AlignNormalProperties, LimitProperties, OffsetProperties, TargetProperties


class CLOSEST_SURFACE_OT_snap(PointTool, SteppedOperator, TargetProperties, LimitProperties, OffsetProperties, bpy.types.Operator):
    """Move vertices onto the closest point of the target surface (Edit Mode: the selected vertices or points; Object Mode: every vertex or point of the selected meshes, point clouds and curves objects). Esc cancels"""

    bl_idname = "closest_surface.snap"
    bl_label = "Snap to Surface"
    bl_options = {'REGISTER', 'UNDO'}

    source: StringProperty(options={'SKIP_SAVE'}, name="Source", description="Mesh, point cloud or curves object whose vertices or points move; empty uses the selection")
    vertex_group: operator_option("vertex_group")
    influence: operator_option("influence")
    use_facing: operator_option("use_facing")

    def draw(self, context):
        layout = self.begin_draw(context)
        layout.prop_search(self, "source", context.scene, "objects")
        source = context.scene.objects.get(self.source) or context.active_object
        if source is not None and source.type == 'MESH':
            layout.prop_search(self, "vertex_group", source, "vertex_groups")
        else:
            layout.prop(self, "vertex_group")
        layout.prop(self, "offset")
        self.draw_limit(layout)
        layout.prop(self, "influence", slider=True)
        layout.prop(self, "use_facing")
        self.draw_advanced(layout)

    cancel_label = "Snap cancelled"

    def _steps(self, context, interactive):
        start = time.perf_counter()
        targets = self.targets(context)
        if self.use_facing:
            self._need_faces(context, "Facing Only")
        sources = resolve_sources(context, targets, self.source, self.vertex_group)
        for source in sources:
            source.check_writable()
        targets, surfaces = yield from self._surface_steps(context, targets)
        per_source = []
        unfiltered = 0  # vertices in no face: Facing Only cannot apply to them
        with Progress(context, "Snapping") as progress:
            for source in sources:
                normals = source.vertex_normals() if self.use_facing else None
                unfiltered += 0 if normals is None else int(np.isnan(normals[:, 0]).sum())
                per_source.append((source, (yield from closest_in_slices(
                    surfaces, source.world, STEP_POINTS if interactive else None, normals, progress.update,
                    max_distance=self.limit(), workers=context.scene.closest_surface.threads))))
        # Nothing is written until every vertex has its match: a cancel changes nothing.
        moved = far = 0
        with_modifiers = []
        shown.store_matches(context.scene, self, {s.obj.name: (s.world, m.points, m.distances) for s, m in per_source})
        placed, stuck = [], {}
        for source, matches in per_source:  # every new position checked before any is written
            movable = source.movable
            if not movable.all():
                stuck[source.obj.name] = (source.key_name, int((matches.found & ~movable).sum()))
            found = matches.found & movable
            goal = self.offset_points(matches.points[found], matches.normals[found], f"the vertices of '{source.obj.name}'")
            step = (self.influence * source.weights[found])[:, None]
            new = source.world.copy()
            new[found] += step * (goal - source.world[found])
            placed.append(new)
        for (source, matches), new in zip(per_source, placed):
            found = matches.found & source.movable
            source.write(new, found)
            moved += int(found.sum())
            far += int((~matches.found).sum())  # those the shape key cannot move are reported apart
            if source.edit_mode and not found.all():
                source.select(~found)
            if any(m.show_viewport for m in source.obj.modifiers):
                with_modifiers.append(source.obj.name)
        message = self._reported(context, targets, sources, moved, far, time.perf_counter() - start)
        self._warn(stuck, with_modifiers, unfiltered)
        return self._finish(context, message, moved=moved, left=far, sources=[s.obj.name for s in sources],
                            facing_unfiltered=unfiltered)

    def _reported(self, context, targets, sources, moved, far, seconds):
        """The snap's report: how many moved, and why the rest were left in place."""
        names = ", ".join(f"'{t.name}'" for t in targets)
        length = units.length_format(context.scene, [self.max_distance])
        message = f"Snapped {moved} {measured_noun(sources)} onto {names} in {seconds:.2f} s"
        if far:
            what = {(True, False): "facing none of the target's faces",
                    (False, True): f"farther than {length(self.max_distance)}",
                    (True, True): f"farther than {length(self.max_distance)} or facing none of the target's faces within it",
                    }.get((self.use_facing, self.use_max_distance), "with no match")
            message += f"; {far} {what} left in place" + (" (now selected)" if sources[0].edit_mode else "")
        return message

    def _warn(self, stuck, with_modifiers, unfiltered):
        """Warn of the vertices a shape key could not move, of modifiers not applied, and
        of points Facing Only could not filter."""
        for name, (key, count) in stuck.items():
            if count:
                self.report({'WARNING'}, f"{count} vertices of '{name}' left in place: its active shape key '{key}' does "
                            "not move them (value 0, muted, or outside its vertex group); pick another key or set its value")
        if with_modifiers:
            self.report({'WARNING'}, f"Modifiers of {', '.join(with_modifiers)} were not applied; their base vertices moved")
        if unfiltered:
            self.report({'WARNING'}, f"Facing Only: {unfiltered} vertices in no face (or only in faces of no area) or "
                        "points of point clouds or curves have no normal of their own and took the nearest face")


class CLOSEST_SURFACE_OT_snap_cursor(ReportingOperator, TargetProperties, OffsetProperties, AlignNormalProperties,
                                     bpy.types.Operator):
    """Move the 3D cursor onto the closest point of the target surface"""

    bl_idname = "closest_surface.snap_cursor"
    bl_label = "Cursor to Surface"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def draw(self, context):
        self.draw_options(context, "offset", "use_align_normal")

    def _run(self, context):
        cursor = context.scene.cursor
        if self.use_align_normal:
            self._need_faces(context, "Align to Normal")
        targets, surfaces = self._surfaces(context)
        matches = closest_on_surfaces(surfaces, np.array([cursor.location[:]]))
        point = self.offset_points(matches.points[:1], matches.normals[:1], "the cursor")[0]
        distance = matches.distances[0]
        move_cursor(context.scene, point.tolist(),
                    self._turned(cursor.matrix, matches.normals[0]) if self.use_align_normal else None)
        name = targets[matches.surface[0]].name
        length = units.length_format(context.scene, [distance], digits=6)
        return self._finish(context, f"Cursor moved {length(distance)} onto '{name}'", location=point.tolist(),
                            distance=float(distance))


class CLOSEST_SURFACE_OT_snap_origins(ReportingOperator, TargetProperties, LimitProperties, OffsetProperties,
                                      AlignNormalProperties, bpy.types.Operator):
    """Move the selected objects so that their origins lie on the closest point of the target surface"""

    bl_idname = "closest_surface.snap_origins"
    bl_label = "Origins to Surface"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return poll_modes(cls, context, {'OBJECT'}, "Works in Object Mode")

    def draw(self, context):
        self.draw_options(context, "offset", "limit", "use_align_normal")

    def _run(self, context):
        targets = self.targets(context)
        if self.use_align_normal:
            self._need_faces(context, "Align to Normal")
        objects = [o for o in context.selected_objects if o not in targets]
        if not objects:
            raise UserError("Nothing selected: select the objects to move (other than the target)")
        for obj in objects:
            check_editable(obj)
            if abs(obj.matrix_world.to_3x3().determinant()) < 1e-30:
                raise UserError(f"'{obj.name}' (or a parent of it) has a zero scale: its origin cannot be placed "
                                "through its own transform; give it and its parents a scale")
        _, surfaces = self._surfaces(context, targets)
        origins = np.array([o.matrix_world.translation[:] for o in objects])
        matches = closest_on_surfaces(surfaces, origins, self.limit())
        goal = self.offset_points(matches.points[matches.found], matches.normals[matches.found], "the origins")
        goal = dict(zip(np.flatnonzero(matches.found).tolist(), goal))
        # Parents first, each placed before its children are read: moving a parent moves them.
        order = sorted(goal, key=lambda number: _depth(objects[number]))
        for number in order:
            self._place(objects[number], goal[number], matches.normals[number])
            context.view_layer.update()
        moved = len(goal)
        return self._finish(context, _moved_message(context, moved, len(objects), self.max_distance), moved=moved,
                            objects=[o.name for o in objects])

    def _place(self, obj, location, normal):
        """Put ``obj``'s origin at ``location`` (world) and, with Align to Normal, its world Z
        axis along ``normal``, through its own transform (``matrix_basis``): what its parents
        do to it (non-uniform or negative scale, shear) is undone in their space, where a
        world matrix set directly would be decomposed and lose the shear."""
        basis = obj.matrix_basis
        parent = obj.matrix_world @ basis.inverted_safe()  # everything above the object's own transform
        linear = basis.to_3x3()
        if self.use_align_normal:
            linear = self._turned(linear, parent.to_3x3().inverted_safe() @ Vector(normal))
        placed = linear.to_4x4()
        placed.translation = parent.inverted_safe() @ Vector(location)
        obj.matrix_basis = placed


class CLOSEST_SURFACE_OT_snap_objects(ReportingOperator, TargetProperties, LimitProperties, OffsetProperties,
                                      bpy.types.Operator):
    """Move each selected object, without turning it, until it touches the target surface where it comes closest to it (its nearest vertex onto the surface; an object without vertices by its origin)"""

    bl_idname = "closest_surface.snap_objects"
    bl_label = "Selected Objects onto Surface"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return poll_modes(cls, context, {'OBJECT'}, "Works in Object Mode")

    def draw(self, context):
        self.draw_options(context, "offset", "limit")

    def _run(self, context):
        targets = self.targets(context)
        objects = [o for o in context.selected_objects if o not in targets]
        if not objects:
            raise UserError("Nothing selected: select the objects to move (other than the target)")
        for obj in objects:
            check_editable(obj)
        _, surfaces = self._surfaces(context, targets)
        moved = 0
        # Parents first, each moved before its children are read: moving a parent moves them.
        for obj in sorted(objects, key=_depth):
            context.view_layer.update()
            points = _world_points(obj, context.evaluated_depsgraph_get())
            matches = closest_on_surfaces(surfaces, points, self.limit())
            if not matches.found.any():
                continue
            nearest = int(np.argmin(np.where(matches.found, matches.distances, np.inf)))
            goal = self.offset_points(matches.points[nearest:nearest + 1], matches.normals[nearest:nearest + 1],
                                      f"'{obj.name}'")[0]
            shift = Vector(goal - points[nearest])
            parent = obj.matrix_world @ obj.matrix_basis.inverted_safe()
            basis = obj.matrix_basis.copy()
            basis.translation = parent.inverted_safe() @ (obj.matrix_world.translation + shift)
            obj.matrix_basis = basis
            moved += 1
        return self._finish(context, _moved_message(context, moved, len(objects), self.max_distance), moved=moved,
                            objects=[o.name for o in objects])


def _world_points(obj, depsgraph):
    """Where ``obj`` is drawn, for touching a surface: its evaluated vertices in world space
    (those of the mesh Blender makes of a curve, text or metaball, a point cloud's points,
    the instances it makes), or its origin where it has none."""
    if is_target_type(obj):
        vertices = read_surface(obj, depsgraph, "POINTS")[0]
        if len(vertices):
            return vertices
    return np.array([obj.matrix_world.translation[:]])


def _moved_message(context, moved, count, max_distance):
    """The report of a tool that moved ``moved`` of ``count`` objects, the others beyond ``max_distance``."""
    message = f"Moved {moved} of {count} objects onto the surface"
    if moved < count:
        length = units.length_format(context.scene, [max_distance])
        message += f"; {count - moved} farther than {length(max_distance)} left in place"
    return message


def _depth(obj):
    depth = 0
    while obj.parent is not None:
        obj, depth = obj.parent, depth + 1
    return depth


classes = (CLOSEST_SURFACE_OT_snap, CLOSEST_SURFACE_OT_snap_cursor, CLOSEST_SURFACE_OT_snap_origins,
           CLOSEST_SURFACE_OT_snap_objects)

register, unregister = bpy.utils.register_classes_factory(classes)
