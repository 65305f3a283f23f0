"""Measure distances from vertices to the target surface."""

import json
import time

import bpy
import numpy as np
from bpy.props import StringProperty

from .. import core
from . import overlay
from .operator_base import ReportingOperator, poll_modes
from .progress import Progress
from .properties import LimitProperties, TargetProperties
from .settings import scene_settings
from .sources import resolve_sources
from .surface import closest_on_surfaces

ATTRIBUTE = "surface_distance"


class CLOSEST_SURFACE_OT_measure(ReportingOperator, TargetProperties, LimitProperties, bpy.types.Operator):
    """Measure the distance from vertices (Edit Mode: the selected ones; Object Mode: all of the selected objects') to the target surface, and store it in the 'surface_distance' attribute"""

    bl_idname = "closest_surface.measure"
    bl_label = "Measure Distances"
    bl_options = {'REGISTER', 'UNDO'}

    source: StringProperty(options={'SKIP_SAVE'}, name="Source", description="Mesh object to measure; empty uses the selection")

    @classmethod
    def poll(cls, context):
        return poll_modes(cls, context, {'OBJECT', 'EDIT_MESH'}, "Works in Object Mode or mesh Edit Mode")

    def _run(self, context):
        start = time.perf_counter()
        targets, surfaces = self._surfaces(context)
        sources = resolve_sources(context, targets, self.source, allow_target=False)
        distances = []
        with Progress(context, "Measuring") as progress:
            for source in sources:
                matches = closest_on_surfaces(surfaces, source.world, progress=progress.update)
                overlay.store_matches(source.obj.name, source.world, matches.points, matches.distances)
                source.store_attribute(ATTRIBUTE, matches.distances)
                distances.append(matches.distances)
        summary = core.distance_statistics(np.concatenate(distances), self.limit())
        summary.update(
            sources=[s.obj.name for s in sources], targets=[t.name for t in targets],
            max_distance=self.limit(), seconds=time.perf_counter() - start,
        )
        scene_settings(context).last_measure = json.dumps(summary)
        message = format_summary(summary)
        return self._finish(context, message, statistics=summary)


def format_summary(summary):
    """One line for reports: count, min, mean, RMS, 95th percentile, max, beyond."""
    if summary["count"] == 0:
        return f"No vertex within {summary['max_distance']:g} of the target ({summary['beyond']} beyond)"
    text = (
        f"{summary['count']} vertices: min {summary['min']:.6g}, mean {summary['mean']:.6g}, "
        f"median {summary['median']:.6g}, RMS {summary['rms']:.6g}, 95% {summary['p95']:.6g}, max {summary['max']:.6g}"
    )
    if summary["max_distance"] is not None:
        text += f"; {summary['beyond']} beyond {summary['max_distance']:g}"
    return text


classes = (CLOSEST_SURFACE_OT_measure,)

register, unregister = bpy.utils.register_classes_factory(classes)
