"""Measure distances from vertices to the target surface."""

import copy
import json
import time
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ... import core
from ..common import UserError, check_editable
from ..drawing import colours
from ..scene import heatmap, output_files, units
from ..scene.progress import Progress, progress_part
from ..scene.sources import measured_noun, resolve_sources
from ..scene.surface import closest_in_slices, target_surface_steps
from ..state import shown, undo_state
from ..state.settings import scene_settings
from ..state.remembered import operator_option
from .operator_base import STEP_POINTS, SteppedOperator, poll_modes
from .properties import FrameRangeProperties, LimitProperties, TargetProperties

ATTRIBUTE = "surface_distance"
CLOSEST_ATTRIBUTE = "surface_closest"
OFFSET_ATTRIBUTE = "surface_offset"
#: The last measurement, per source: what the CSV export writes (as undo_state shows it);
#: its "version" changes whenever it does (the overlay's spots follow it).
#: With a frame range, "series" is its ``core.FrameSeries`` (None otherwise).
last_measurement = {"rows": [], "summary": None, "message": "", "series": None, "version": 0}


def _show_measurement(shown):
    version = last_measurement["version"] + 1
    last_measurement.update(shown or {"rows": [], "summary": None, "message": "", "series": None}, version=version)


undo_state.add_part("measurement", _show_measurement)


class MeasuredSource:
    """What the CSV export writes of one source's measurement, kept for undo as long as
    Blender keeps the step: only these arrays (as the overlay draws them, shared), not
    the matches' normals and weights nor the target surfaces and their structures.

    Attributes
    ----------
    name : str
    indices : ndarray, shape (k,), int64
        The vertices (or points) measured.
    world, points : ndarray, shape (k, 3), float64
        Their world positions and closest points.
    distances : ndarray, shape (k,), float64
    items : ndarray, shape (k,), int64
        The triangle, edge or vertex matched (-1 for none), of ``targets[target[i]]``.
    target : ndarray, shape (k,), int32
        Which of ``targets`` (names) each match lies on.
    faces, loop_triangles : ndarray, shape (k,), int32, or None
        For faces, the face (polygon) of the target's mesh each match lies on, as Blender
        numbers them, and its loop triangle (None for edges and points).
    element : str
        "FACES", "EDGES" or "POINTS".
    """

    def __init__(self, name, indices, world, matches, targets):
        self.name, self.indices, self.world = name, indices, world
        self.points, self.distances, self.items = matches.points, matches.distances, matches.indices
        self.target = matches.surface.astype(np.int32)
        self.targets = [t.name for t in targets]
        self.element = matches.surfaces[0].element
        self.faces = self.loop_triangles = None
        if self.element == "FACES":  # where each matched triangle comes from; -1 for no match
            self.faces, self.loop_triangles = (np.full(len(indices), -1, dtype=np.int32) for _ in range(2))
            for number, surface in enumerate(matches.surfaces):
                rows = self.target == number
                self.faces[rows] = surface.corner_normals.faces[self.items[rows]]
                self.loop_triangles[rows] = surface.corner_normals.loop_triangles[self.items[rows]]
        #: With a frame range, the frame each row comes from (its vertex's worst), else None.
        self.frames = None
        for array in (self.indices, self.world, self.points, self.distances, self.items):
            array.flags.writeable = False  # shared with the overlay's undo states

    #: The per-vertex arrays, taken whole from the worst frame of each vertex by :meth:`worse_at`.
    _PER_VERTEX = ("world", "points", "distances", "items", "target", "faces", "loop_triangles", "frames")

    def worse_at(self, later, worse, frame):
        """This source's rows with those of ``later`` (the same vertices measured at
        ``frame``) where ``worse`` (k,) says that frame is their worst so far (this
        source's ``frames`` set)."""
        if self.targets != later.targets:  # a collection's members can change over frames: number them alike
            raise UserError(f"The targets changed between frames ({self.targets} and {later.targets}): a frame range "
                            "needs the same target objects at every frame")
        later.frames = np.full(len(later.indices), frame, dtype=np.int64)
        merged = copy.copy(self)
        for name in self._PER_VERTEX:
            mine, theirs = getattr(self, name), getattr(later, name)
            if mine is not None:
                chosen = np.where(worse.reshape(-1, *[1] * (mine.ndim - 1)), theirs, mine)
                chosen.flags.writeable = False
                setattr(merged, name, chosen)
        return merged


# Samples of one surface a Hausdorff distance may search: some 0.5 GB of them, and
# minutes of searching at a million triangles.
MAX_HAUSDORFF_SAMPLES = 20_000_000


class CLOSEST_SURFACE_OT_measure(SteppedOperator, TargetProperties, LimitProperties, FrameRangeProperties,
                                 bpy.types.Operator):
    """Measure the distance from vertices (Edit Mode: the selected ones; Object and Sculpt Mode: all of the selected meshes', point clouds' and curves objects') to the target surface, and store it in the 'surface_distance' attribute. Esc cancels"""

    bl_idname = "closest_surface.measure"
    bl_label = "Measure Distances"
    bl_options = {'REGISTER', 'UNDO'}

    source: StringProperty(options={'SKIP_SAVE'}, name="Source",
                           description="Mesh, point cloud or curves object to measure (several: one name a line); empty "
                           "uses the selection")
    use_signed: operator_option("use_signed")
    sign_method: operator_option("sign_method")
    use_hausdorff: BoolProperty(options={'SKIP_SAVE'}, name="Hausdorff", default=False,
                                description="Also the two-way Hausdorff distance between the source and target surfaces")
    hausdorff_subdivisions: IntProperty(
        options={'SKIP_SAVE'}, name="Hausdorff Subdivisions", default=1, soft_min=1, soft_max=32,
        description="The Hausdorff distance's samples: each surface's vertices and triangle centroids, and above 1 "
        "the lattice that cuts each triangle into n x n similar ones; more samples narrow the range the distance "
        "between the surfaces themselves lies in (the report gives its upper end)",
    )
    use_heatmap: operator_option("use_heatmap")
    heatmap_range: operator_option("heatmap_range")
    heatmap_min: operator_option("heatmap_min")
    heatmap_max: operator_option("heatmap_max")
    heatmap_clamp: operator_option("heatmap_clamp")
    use_select_beyond: operator_option("use_select_beyond")
    tolerance: operator_option("tolerance")
    use_store_closest: BoolProperty(
        options={'SKIP_SAVE'}, name="Store Closest Points", default=False,
        description="Also store each vertex's closest surface point, in the object's own space, in the "
        "'surface_closest' attribute (a vertex not measured keeps its own position), for Geometry Nodes to snap, blend or offset "
        "without changing the mesh",
    )
    use_store_offset: BoolProperty(
        options={'SKIP_SAVE'}, name="Store Offsets", default=False,
        description="Also store each vertex's offset from its closest surface point, X, Y and Z in world axes (the "
        "CSV's dx, dy, dz), in the 'surface_offset' attribute (NaN where nothing was found or the vertex was not measured)",
    )
    use_base_mesh: BoolProperty(
        options={'SKIP_SAVE'}, name="Base Mesh", default=False,
        description="Measure the mesh's own vertices (the active shape key's positions) instead of where the viewport "
        "shows them (the shape-key mix and deforming modifiers)",
    )
    worst_count: IntProperty(
        options={'SKIP_SAVE'}, name="Worst Spots", default=0, soft_min=0, soft_max=1000,
        description="List this many of the largest deviations in the statistics, one per place (each the worst "
        "point within Spot Radius of itself); 0 lists none",
    )
    worst_radius: FloatProperty(
        options={'SKIP_SAVE'}, name="Spot Radius", default=0.0, soft_min=0.0, unit='LENGTH', subtype='DISTANCE',
        description="The neighbourhood one worst spot stands for; 0 uses 2% of the measured points' extent "
        "(their bounding box diagonal)",
    )
    bands: StringProperty(
        options={'SKIP_SAVE'}, name="Tolerance Bands", default="",
        description="Count the points within each of these distances, in the scene's units, separated by commas "
        "(as 0.1, 0.5, 1 or 1 mm, 5 mm); the statistics give each band's count and fraction",
    )
    histogram_bins: IntProperty(options={'SKIP_SAVE'}, name="Histogram Bins", default=20, soft_min=2, soft_max=200,
                                 description="Bars of the legend's histogram and of the summary's")

    use_follow: BoolProperty(
        options={'HIDDEN', 'SKIP_SAVE'}, name="Follow Changes", default=False,
        description="Follow a changed target as over frames: refit whatever moved (unless searches after refits came "
        "to cost more than a build), move the queries where only its transform did; what Live does",
    )
    use_keep_frames: BoolProperty(
        options={'SKIP_SAVE'}, name="Keep Every Frame", default=False,
        description="With Frame Range: keep every frame's per-vertex distances for export (8 bytes a vertex a frame)",
    )

    def draw(self, context):
        layout = self.begin_draw(context)
        layout.prop_search(self, "source", context.scene, "objects")
        layout.prop(self, "use_base_mesh")
        self.draw_limit(layout)
        for flag, details in (("use_signed", ("sign_method",)),
                              ("use_select_beyond", ("tolerance",)),
                              ("use_heatmap", ("heatmap_clamp",)),
                              ("use_hausdorff", ("hausdorff_subdivisions",)),
                              ("use_frame_range", ("frame_start", "frame_end", "frame_step", "use_keep_frames"))):
            layout.prop(self, flag)
            if getattr(self, flag):  # what only applies with it
                column = layout.column()
                for name in details:
                    column.prop(self, name)
        # The range spans the heatmap's colours and the histogram, with or without the heatmap.
        layout.prop(self, "heatmap_range")
        if self.heatmap_range == 'FIXED':
            layout.prop(self, "heatmap_min")
            layout.prop(self, "heatmap_max")
        layout.prop(self, "histogram_bins")
        layout.prop(self, "worst_count")
        if self.worst_count:
            layout.prop(self, "worst_radius")
        layout.prop(self, "bands")
        layout.prop(self, "use_store_closest")
        layout.prop(self, "use_store_offset")
        self.draw_advanced(layout)

    cancel_label = "Measurement cancelled"

    @classmethod
    def poll(cls, context):
        # Measuring moves nothing, so Sculpt Mode is no obstacle (Live while sculpting).
        return poll_modes(cls, context, {'OBJECT', 'EDIT_MESH', 'EDIT_POINTCLOUD', 'EDIT_CURVES', 'SCULPT'},
                          "Works in Object Mode, Sculpt Mode, or Edit Mode of meshes, point clouds or Curves (hair) "
                          "objects")

    def invoke(self, context, event):
        self.take_scene_frames(context)
        return SteppedOperator.invoke(self, context, event)

    def _steps(self, context, interactive):
        if self.use_frame_range:
            return (yield from self._frame_steps(context, interactive))
        start = time.perf_counter()
        bands, targets, sources = self._checked_inputs(context)
        targets, surfaces = yield from self._surface_steps(context, targets, animated=self.use_follow,
                                                           signed=self.use_signed)
        if self.use_hausdorff:  # refused before the searches; the sources' own surfaces when they are built
            self._check_hausdorff_samples(targets[0].name, surfaces[0].structure)
        sign = self.sign_method if self.use_signed else None
        per_source = []
        searched = time.perf_counter()
        for number, source in enumerate(sources, 1):
            label = "Measuring" if len(sources) == 1 else f"Measuring '{source.obj.name}' ({number}/{len(sources)})"
            with Progress(context, label, announce=len(sources) > 1) as progress:
                per_source.append((source, (yield from closest_in_slices(
                    surfaces, source.world, STEP_POINTS if interactive else None, progress=progress.update, sign=sign,
                    workers=context.scene.closest_surface.threads))))
        if self.use_follow:  # how searches after refits compare with those after a build
            for surface in surfaces:
                surface.note_search(time.perf_counter() - searched)
        distances = np.concatenate([m.distances for _, m in per_source])
        summary = core.distance_statistics(distances, self.limit(), bands)
        low, high = colours.colour_range(distances, bool(sign), *self._fixed_range())
        counts, edges = core.histogram(distances, low, high, self.histogram_bins)
        summary.update(
            sources=[s.obj.name for s in sources], targets=[t.name for t in targets], signed=bool(sign),
            sign_method=sign, max_distance=self.limit(), histogram={"counts": counts.tolist(), "edges": edges.tolist()},
        )
        rows = [MeasuredSource(source.obj.name, source.indices, source.world, matches, targets)
                for source, matches in per_source]
        if len(rows) > 1:  # each source's own figures beside the whole's
            summary["per_source"] = [dict(source=row.name, **core.distance_statistics(row.distances, self.limit(), bands))
                                     for row in rows]
        summary.update(_extremes(rows, bool(sign), self.worst_count, self.worst_radius))
        if self.use_hausdorff:
            summary["hausdorff"] = yield from self._hausdorff(context, sources, surfaces, interactive)
        self._store(per_source, bool(sign), low, high)
        if self.use_select_beyond:
            summary["selected_beyond_tolerance"] = int((np.abs(distances) > self.tolerance).sum())
        summary["seconds"] = time.perf_counter() - start
        message = format_summary(summary, units.length_format(context.scene, [summary.get("max") or 0.0], digits=6),
                                 measured_noun(sources))
        self._record_shown(context, sources, rows, summary, message, bool(sign), (low, high, counts))
        settings = scene_settings(context)
        settings.last_measure = json.dumps(summary)
        settings.live_options = json.dumps(self._live_options(sources))
        return self._finish(context, message, statistics=summary)

    def _checked_inputs(self, context, warn=True):
        """The tolerance bands, targets and sources, every option checked before any work
        (``warn``: report what the sources' modifiers make of them)."""
        # A fixed range also spans the histogram, with or without the heatmap.
        if self.heatmap_range == 'FIXED' and not self.heatmap_max > self.heatmap_min:
            raise UserError("The heatmap's Range Max must be above Range Min")
        if self.use_signed:
            self._need_faces(context, "A signed distance (inside or outside)")
        try:
            bands = units.parse_lengths(context.scene, self.bands, "Tolerance Bands") if self.bands.strip() else []
        except ValueError as error:
            raise UserError(str(error)) from None
        if self.use_frame_range:
            self._check_frame_range(context)
        targets = self.targets(context)
        if self.use_hausdorff:
            self._need_faces(context, "The Hausdorff distance between surfaces")
            if len(targets) != 1:
                raise UserError("Hausdorff distance needs one target object, not a collection")
        sources = resolve_sources(context, targets, self.source, allow_target=False,
                                  read="key" if self.use_base_mesh else "evaluated")
        # Where modifiers make other vertices, the distances can only be stored on the base ones.
        changed = [f"'{s.obj.name}'" for s in sources
                   if s.obj.type == 'MESH' and not (s.edit_mode or s.shown or self.use_base_mesh)]
        if changed and warn:
            self.report({'WARNING'}, f"Modifiers of {', '.join(changed)} add or remove vertices: the base vertices were "
                        "measured, as the distances are stored on them")
        for source in sources:  # the distances are written into its mesh
            check_editable(source.obj)
            if self.use_store_closest and source.has_zero_scale():
                raise UserError(f"'{source.obj.name}' has a zero scale: its own space cannot hold the closest points")
        return bands, targets, sources

    def _check_frame_range(self, context):
        """A :class:`UserError` for what a frame range cannot do."""
        if context.mode != 'OBJECT':
            raise UserError("Frame Range measures in Object Mode: the mesh being edited does not follow the animation; "
                            "leave Edit Mode")
        for option, name in ((self.use_hausdorff, "Hausdorff"), (self.use_store_closest, "Store Closest Points"),
                             (self.use_store_offset, "Store Offsets")):
            if option:
                raise UserError(f"{name} is for one frame: turn it (or Frame Range) off; Keep Every Frame keeps "
                                "each frame's distances")
        self.frame_numbers(context)

    def _frame_steps(self, context, interactive):
        """:meth:`_steps` at every frame of the range: the scene set to each frame, the
        target followed (see ``TargetSurface.follow``, animated), the sources measured,
        each frame's statistics kept; then, back at the frame the scene was on, each
        vertex's worst distance over the frames stored and summarised."""
        start = time.perf_counter()
        scene = context.scene
        frames = self.frame_numbers(context)
        sign = self.sign_method if self.use_signed else None
        series = core.FrameSeries(signed=bool(sign), keep=self.use_keep_frames)
        step, workers = STEP_POINTS if interactive else None, scene.closest_surface.threads
        original, worst_rows, first_sources = (scene.frame_current, scene.frame_subframe), None, None
        label = f"Measuring frames {frames[0]} to {frames[-1]}" if len(frames) > 1 else f"Measuring frame {frames[0]}"
        try:
            with Progress(context, label, announce=True) as progress:
                for number, frame in enumerate(frames):
                    progress.label = f"{label}: frame {frame} ({number + 1}/{len(frames)})"
                    scene.frame_set(frame)
                    bands, targets, sources = self._checked_inputs(context, warn=number == 0)
                    shape = [(s.obj.name, len(s.indices)) for s in sources]
                    if first_sources is None:
                        first_sources = shape
                    elif shape != first_sources:
                        raise UserError(f"The sources changed at frame {frame} ({shape}, before {first_sources}): a frame "
                                        "range measures the same vertices at every frame")
                    targets, surfaces = yield from self._surface_steps(context, targets, animated=True,
                                                                       signed=bool(sign))
                    searched, per_source = time.perf_counter(), []
                    frame_progress = progress_part(progress.update, number, len(frames))
                    for k, source in enumerate(sources):
                        per_source.append((source, (yield from closest_in_slices(
                            surfaces, source.world, step, sign=sign, workers=workers,
                            progress=progress_part(frame_progress, k, len(sources))))))
                    seconds = time.perf_counter() - searched
                    for surface in surfaces:
                        surface.note_search(seconds)
                    rows = [MeasuredSource(source.obj.name, source.indices, source.world, matches, targets)
                            for source, matches in per_source]
                    distances = np.concatenate([row.distances for row in rows])
                    summary = core.distance_statistics(distances, self.limit(), bands)
                    summary.update(_extremes(rows, bool(sign), 0, 0), search_seconds=seconds,
                                   target_update=" ".join(sorted({surface.update for surface in surfaces})),
                                   build_seconds=sum(surface.build_seconds for surface in surfaces))
                    if self.use_select_beyond:
                        summary["beyond_tolerance"] = int((np.abs(distances) > self.tolerance).sum())
                    worse = series.add(frame, distances, summary)
                    starts = np.cumsum([0] + [len(row.indices) for row in rows])
                    worst_rows = rows if worst_rows is None else [
                        kept.worse_at(row, worse[starts[k]:starts[k + 1]], frame)
                        for k, (kept, row) in enumerate(zip(worst_rows, rows))]
                    if worst_rows is rows:
                        for row in rows:
                            row.frames = np.full(len(row.indices), frame, dtype=np.int64)
        finally:
            scene.frame_set(original[0], subframe=original[1])
        signed = bool(sign)
        distances = series.worst
        summary = core.distance_statistics(distances, self.limit(), bands)
        low, high = colours.colour_range(distances, signed, *self._fixed_range())
        counts, edges = core.histogram(distances, low, high, self.histogram_bins)
        overview = series.overview(self.tolerance if self.use_select_beyond and signed else None)
        summary.update(
            sources=[s.obj.name for s in sources], targets=[t.name for t in targets], signed=signed,
            sign_method=sign, max_distance=self.limit(), histogram={"counts": counts.tolist(), "edges": edges.tolist()},
            frame_range=dict(overview, start=frames[0], end=frames[-1], step=frames.step), frames=series.summaries,
        )
        summary.update(_extremes(worst_rows, signed, self.worst_count, self.worst_radius))
        self._store([(source, row) for source, row in zip(sources, worst_rows)], signed, low, high)
        if self.use_select_beyond:
            summary["selected_beyond_tolerance"] = int((np.abs(distances) > self.tolerance).sum())
        summary["seconds"] = time.perf_counter() - start
        length = units.length_format(context.scene, [summary.get("max") or 0.0], digits=6)
        message = format_frames(summary, length, measured_noun(sources))
        self._record_shown(context, sources, worst_rows, summary, message, signed, (low, high, counts), series=series)
        # The panel shows the range's figures; each frame's are in the result and the export.
        settings = scene_settings(context)
        settings.last_measure = json.dumps({k: v for k, v in summary.items() if k != "frames"})
        settings.live_options = json.dumps(self._live_options(sources))
        return self._finish(context, message, statistics=summary)

    # What Live does not repeat: the frames (it follows the current one), the slow
    # Hausdorff distance, and the sources, which it names.
    _NOT_LIVE = ("rna_type", "source", "use_follow", "use_frame_range", "frame_start", "frame_end", "frame_step",
                 "use_keep_frames", "use_hausdorff", "hausdorff_subdivisions")

    def _live_options(self, sources):
        """This call's options as Live repeats them: on the sources measured, by name."""
        options = {prop.identifier: getattr(self, prop.identifier) for prop in self.properties.bl_rna.properties
                   if prop.identifier not in self._NOT_LIVE}
        options.update(source="\n".join(source.obj.name for source in sources), use_follow=True)
        return options

    def _store(self, per_source, signed, low, high):
        """Write each source's distances (and closest points, offsets, heatmap colours,
        selection) into it."""
        for source, matches in per_source:
            source.store_attribute(ATTRIBUTE, matches.distances)
            if self.use_store_closest:
                source.store_position_attribute(CLOSEST_ATTRIBUTE, matches.points)
            if self.use_store_offset:  # as the CSV's dx, dy, dz: from the closest point to the vertex
                source.store_vector_attribute(OFFSET_ATTRIBUTE, source.world - matches.points)
            if self.use_heatmap:
                heatmap.apply(source, matches.distances, signed, low, high, clamp=self.heatmap_clamp)
            if self.use_select_beyond:
                source.select(~(np.abs(matches.distances) <= self.tolerance))

    def _record_shown(self, context, sources, rows, summary, message, signed, histogram, series=None):
        """Record what the overlay, the legend and Export Measurement show of this
        measurement, with this operator's undo step; a frame range's ``series`` draws no
        matches (each vertex's lies where it was at its worst frame)."""
        low, high, counts = histogram
        legend_data = None
        if self.use_heatmap:
            texture = heatmap.ramp_texture(signed)
            length = units.length_format(context.scene, (low, high))
            labels = [length(v) for v in (low, (low + high) / 2, high)]
            legend_data = shown.LegendData(heatmap.ramp_lut(texture), low, high, counts,
                                           "Signed distance" if signed else "Distance", labels)
        drawn = {} if series is not None else {row.name: (row.world, row.points, row.distances) for row in rows}
        state = dict(matches=shown.matches_with(drawn), legend=legend_data,
                     measurement={"rows": rows, "summary": summary, "message": message, "series": series})
        if self.use_heatmap:
            state["shading"] = heatmap.show_attribute_colours(context)
            unshown = [f"'{s.obj.name}'" for s in sources if s.obj.type != 'MESH']
            if unshown:
                self.report({'WARNING'}, f"Heatmap: Solid shading shows attribute colours on meshes only; the points of "
                            f"{', '.join(unshown)} hold theirs in the attribute '{heatmap.COLOR_ATTRIBUTE}' "
                            "(for a material's Attribute node)")
        undo_state.record(context.scene, self, **state)

    def _fixed_range(self):
        return (self.heatmap_min, self.heatmap_max) if self.heatmap_range == 'FIXED' else (None, None)

    def _hausdorff(self, context, sources, surfaces, interactive):
        """Two-way Hausdorff between each source's surface and the one target (a
        generator, which yields while the source's structure is built and between the
        searches' slices)."""
        result = {}
        step, workers = STEP_POINTS if interactive else None, context.scene.closest_surface.threads
        for source in sources:
            own = (yield from target_surface_steps(context, [source.obj], *self.structure_choice(context), "FACES",
                                                   role="source"))[0]
            self._check_hausdorff_samples(source.obj.name, own.structure)
            (a, covering_a), (b, covering_b) = (core.hausdorff_samples(surface.structure, self.hausdorff_subdivisions)
                                                for surface in (own, surfaces[0]))
            total = len(a) + len(b)
            with Progress(context, "Hausdorff distance") as progress:
                forward = yield from closest_in_slices(surfaces[:1], a, step, workers=workers,
                                                       progress=lambda done, _: progress.update(done, total))
                backward = yield from closest_in_slices([own], b, step, workers=workers,
                                                        progress=lambda done, _: progress.update(len(a) + done, total))
            h = core.HausdorffResult.from_distances(a, forward.distances, b, backward.distances, covering_a, covering_b)
            result[source.obj.name] = {
                "forward": h.forward, "backward": h.backward, "symmetric": h.symmetric, "forward_bound": h.forward_bound,
                "backward_bound": h.backward_bound, "symmetric_bound": h.symmetric_bound,
                "closest_approach": h.closest_approach, "closest_approach_bound": h.closest_approach_bound,
                "subdivisions": self.hausdorff_subdivisions,
            }
        return result


    def _check_hausdorff_samples(self, name, structure):
        """A :class:`UserError` where the Hausdorff distance's samples of a surface would
        be more than MAX_HAUSDORFF_SAMPLES (counted as if no two triangles shared an edge)."""
        n = self.hausdorff_subdivisions
        count = structure.vertex_count + structure.item_count * (3 * (n - 1) + (n - 1) * (n - 2) // 2 + 1)
        if count > MAX_HAUSDORFF_SAMPLES:
            raise UserError(f"The Hausdorff distance at {n} subdivisions would search up to {count:,} samples of "
                            f"'{name}' (at most {MAX_HAUSDORFF_SAMPLES:,}): lower Hausdorff Subdivisions")


def _extremes(rows, signed, count, radius):
    """Where the largest deviation lies (and the most negative, signed), and with ``count``
    the worst spots (see ``core.worst_spots``), each as source, index, world position,
    closest point, distance, target, the triangle, edge or vertex matched (``item``) and,
    for faces, the target's face."""
    world = np.concatenate([row.world for row in rows])
    distances = np.concatenate([row.distances for row in rows])
    found = np.isfinite(distances)
    if not found.any():
        return {}
    starts = np.cumsum([0] + [len(row.indices) for row in rows])

    def spot(k):
        number = int(np.searchsorted(starts, k, side="right")) - 1
        row, local = rows[number], k - starts[number]
        entry = {"source": row.name, "index": int(row.indices[local]), "position": world[k].tolist(),
                 "closest": row.points[local].tolist(), "distance": float(distances[k]),
                 "target": row.targets[row.target[local]], "item": int(row.items[local])}
        if row.faces is not None:
            entry["face"] = int(row.faces[local])
        if row.frames is not None:
            entry["frame"] = int(row.frames[local])
        return entry

    magnitude = np.where(found, np.abs(distances), -np.inf)
    result = {"largest": spot(int(np.argmax(magnitude)))}
    if signed:
        result["smallest"] = spot(int(np.argmin(np.where(found, distances, np.inf))))
    if count:
        if not radius:
            radius = 0.02 * float(np.linalg.norm(np.ptp(world[found], axis=0)))
        result["worst"] = [spot(int(k)) for k in core.worst_spots(world, distances, count, radius)]
        result["worst_radius"] = radius
    return result


def format_summary(summary, length=None, noun="vertices"):
    """One line for reports: count, min, mean, RMS, 95th percentile, max, beyond, with
    lengths written by ``length`` (a function; plain numbers without) and the measured
    things called ``noun``."""
    length = length or (lambda value: f"{value:.6g}")
    if summary["count"] == 0:
        return f"No {noun} within {length(summary['max_distance'])} of the target ({summary['beyond']} beyond)"
    text = (
        f"{summary['count']} {noun}: min {length(summary['min'])}, mean {length(summary['mean'])}, "
        f"median {length(summary['median'])}, RMS {length(summary['rms'])}, 95% {length(summary['p95'])}, "
        f"max {length(summary['max'])}"
    )
    if summary["max_distance"] is not None:
        text += f"; {summary['beyond']} beyond {length(summary['max_distance'])}"
    for name, h in summary.get("hausdorff", {}).items():
        text += (f"; Hausdorff '{name}' {length(h['symmetric'])} (to target {length(h['forward'])}, back "
                 f"{length(h['backward'])}; between the surfaces themselves at most {length(h['symmetric_bound'])}); "
                 f"closest approach {length(h['closest_approach'])} (at least {length(h['closest_approach_bound'])})")
    return text


def format_frames(summary, length, noun="vertices"):
    """One line for a frame range's report: the frames, the worst one (and, signed, the
    deepest inside and how many frames went inside beyond the tolerance), then
    :func:`format_summary` of each vertex's worst distance over them."""
    frames = summary["frame_range"]
    text = f"Frames {frames['start']} to {frames['end']}" + (f" by {frames['step']}" if frames["step"] > 1 else "")
    text += f" ({frames['frame_count']} measured)"
    if frames["worst_frame"] is not None:
        text += f": worst at frame {frames['worst_frame']} ({length(frames['worst_distance'])})"
    if frames.get("deepest_frame") is not None:
        text += f", deepest inside at frame {frames['deepest_frame']} ({length(frames['deepest_distance'])})"
    if "frames_inside" in frames:
        text += f", {len(frames['frames_inside'])} frames inside by more than the tolerance"
    return f"{text}; worst of each over the frames: {format_summary(summary, length, noun)}"


def measurement_files(path):
    """The per-vertex CSV files :func:`write_measurement` writes for ``path`` (one per
    source: with several, ``path``'s stem plus the source's name) and the JSON summary
    beside them, as ``(csv paths, summary path)``."""
    rows = last_measurement["rows"]
    if last_measurement["summary"] is None:
        raise UserError("Nothing measured yet: run Measure Distances first")
    path = Path(path)
    tables = [path if len(rows) == 1 else path.with_name(f"{path.stem}_{bpy.path.clean_name(row.name)}{path.suffix}")
              for row in rows]
    if len(rows) > 1:  # and one row per source
        tables.append(path.with_name(f"{path.stem}_sources{path.suffix}"))
    if last_measurement["series"] is not None:  # and one row per frame
        tables.append(path.with_name(f"{path.stem}_frames{path.suffix}"))
    return tables, path.with_suffix(".json")


#: What the per-frame table adds to each frame's statistics, where the frames have it.
FRAME_COLUMNS = ("target_update", "build_seconds", "search_seconds", "beyond_tolerance")


def write_frame_distances(path):
    """Write every frame's per-vertex distances of the last frame range (measured with
    Keep Every Frame) to ``path`` as a numpy ``.npz``: ``frames`` (f,), ``distances``
    (f, n) float64 (inf: nothing within Max Distance), and per column ``source`` (n,),
    an index into ``sources`` (names), and ``index`` (n,), the vertex or point."""
    series, rows = last_measurement["series"], last_measurement["rows"]
    if series is None or not series.keep:
        raise UserError("No frames kept: measure a Frame Range with Keep Every Frame (--store-frames) first")

    def save(temporary):
        with open(temporary, "wb") as file:
            np.savez(file, frames=np.array(series.frames), distances=series.distances,
                     sources=np.array([row.name for row in rows]),
                     source=np.repeat(np.arange(len(rows)), [len(row.indices) for row in rows]),
                     index=np.concatenate([row.indices for row in rows]))

    output_files.write_whole(Path(path), save)
    return Path(path)


def measurement_record():
    """The last measurement as a summary record (the schema ``--json`` writes)."""
    summary = last_measurement["summary"]
    return output_files.summary_record({"operator": CLOSEST_SURFACE_OT_measure.bl_idname,
                                        "message": last_measurement["message"], "statistics": summary})


def write_measurement(path, summary=True):
    """Write the last measurement: per-vertex CSV at ``path`` (an absolute path) and, with
    ``summary``, its summary record as JSON beside it (see :func:`measurement_files`).
    Returns the files written; each is written whole or not at all."""
    tables, summary_path = measurement_files(path)
    rows, series = last_measurement["rows"], last_measurement["series"]
    if series is not None:
        extra = [name for name in FRAME_COLUMNS if name in series.summaries[0]]
        output_files.write_text(tables[-1], series.table(extra))
    if len(rows) > 1:
        per_source = last_measurement["summary"]["per_source"]
        output_files.write_text(tables[len(rows)], core.statistics_table([s["source"] for s in per_source], per_source))
    for table, row in zip(tables, rows):
        item_name = {"FACES": "triangle", "EDGES": "edge", "POINTS": "vertex"}[row.element]
        names = np.array(row.targets + [""], dtype=object)[row.target]  # -1, no match: no target
        columns = [] if row.faces is None else [("face", row.faces), ("loop_triangle", row.loop_triangles)]
        if row.frames is not None:  # each vertex's row is its worst frame's
            columns.append(("frame", row.frames))
        offset = row.world - row.points  # from the closest point to the point, world axes (NaN: no match)
        output_files.write_text(table, core.csv_table(row.indices, row.world, row.points, row.distances,
                                                              row.items, item_name, names, columns, offset))
    if not summary:
        return tables
    output_files.write_summary(summary_path, measurement_record())
    return tables + [summary_path]


class CLOSEST_SURFACE_OT_export_measurement(bpy.types.Operator, ExportHelper):
    """Write the last measurement as a per-vertex CSV (index, world position, closest point, distance, the triangle, edge or vertex matched) and a JSON summary"""

    bl_idname = "closest_surface.export_measurement"
    bl_label = "Export Measurement"
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        if last_measurement["summary"] is None:
            cls.poll_message_set("Measure distances first")
            return False
        return True

    def execute(self, context):
        try:
            files = write_measurement(output_files.output_path(self.filepath, "Export Measurement"))
        except (UserError, OSError) as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Wrote {', '.join(f.name for f in files)}")
        return {'FINISHED'}


classes = (CLOSEST_SURFACE_OT_measure, CLOSEST_SURFACE_OT_export_measurement)

register, unregister = bpy.utils.register_classes_factory(classes)
