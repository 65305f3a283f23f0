"""Build (or refresh) the search structure of the target surface."""

import bpy

from .operator_base import SteppedOperator
from .properties import TargetProperties


class CLOSEST_SURFACE_OT_build_tree(SteppedOperator, TargetProperties, bpy.types.Operator):
    """Build the search structure over the target's evaluated surface (modifiers applied, world space) so that later snaps and measurements start at once"""

    bl_idname = "closest_surface.build_tree"
    bl_label = "Build Search Tree"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def draw(self, context):
        self.draw_options(context)

    cancel_label = "Build cancelled"

    def _steps(self, context, interactive):
        targets, surfaces = yield from self._surface_steps(context)
        parts = []
        for surface in surfaces:
            s = surface.structure
            how = "up to date"
            if surface.build_seconds:
                how = f"{'refitted' if surface.refitted else 'built'} in {surface.build_seconds * 1000:.1f} ms"
            parts.append(
                f"'{surface.name}': {type(s).__name__}, {s.item_count} {surface.item_name}, "
                f"{s.tree.node_count} nodes, depth {s.tree.depth}, {how}"
            )
        details = [
            {"target": x.name, "structure": type(x.structure).__name__, "element": x.element,
             "items": x.structure.item_count, "triangles": x.structure.item_count if x.element == "FACES" else 0,
             "nodes": x.structure.tree.node_count, "depth": x.structure.tree.depth, "build_seconds": x.build_seconds,
             "refitted": x.refitted}
            for x in surfaces
        ]
        return self._finish(context, "; ".join(parts), surfaces=details)


classes = (CLOSEST_SURFACE_OT_build_tree,)

register, unregister = bpy.utils.register_classes_factory(classes)
