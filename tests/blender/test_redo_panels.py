"""The tools' redo panels (their ``draw``), run against a recording layout: search fields
for the target, the collection and the source, every option drawn where it applies and
only there, the structure options in a closed Advanced sub-panel."""

import itertools
import sys

import numpy as np
import pytest

import blender_env
from scenes import add_source, add_target, expected_snap, float32_tolerance, select_only, world_positions
from test_panel import Layout

# Per tool, the options that are drawn only while another says they apply.
CONDITIONAL = {
    "measure": {"sign_method": "use_signed", "tolerance": "use_select_beyond", "heatmap_clamp": "use_heatmap",
                "hausdorff_subdivisions": "use_hausdorff", "frame_start": "use_frame_range",
                "frame_end": "use_frame_range", "frame_step": "use_frame_range", "use_keep_frames": "use_frame_range",
                "heatmap_min": ("heatmap_range", 'FIXED'), "heatmap_max": ("heatmap_range", 'FIXED'),
                "worst_radius": "worst_count"},
    "align": {"use_scale": ("method", 'point_to_point')},
}
# The switches the walk turns, per tool.
SWITCHES = {
    "measure": {"use_signed": (False, True), "use_select_beyond": (False, True), "use_heatmap": (False, True),
                "use_hausdorff": (False, True), "use_frame_range": (False, True),
                "heatmap_range": ('DATA', 'FIXED'), "worst_count": (0, 3)},
    "align": {"method": ('point_to_plane', 'point_to_point')},
}


class PanelLayout(Layout):
    def panel(self, idname, default_closed=False):
        self.calls.append(("panel", (idname, default_closed)))
        return Layout(self.bpy, self.calls), Layout(self.bpy, self.calls)


class Drawn:
    """An operator's ``self`` for its ``draw``: its options' values, its methods, a layout."""

    def __init__(self, cls, rna, values, layout):
        self._cls, self.bl_rna, self.layout = cls, rna, layout
        self.__dict__.update(values)

    def __getattr__(self, name):
        found = getattr(self._cls, name)
        return found.__get__(self) if callable(found) else found


def _operator(bpy, name):
    module = sys.modules[blender_env.MODULE].addon.operators
    classes = [cls for part in (module.snap, module.measure, module.align, module.build) for cls in part.classes]
    return next(cls for cls in classes if cls.bl_idname == f"closest_surface.{name}")


@pytest.mark.parametrize("name", ["snap", "snap_cursor", "snap_origins", "snap_objects", "measure", "align",
                                  "build_tree"])
def test_every_option_is_drawn_where_it_applies_and_only_there(bpy, scene, name):
    add_target(bpy)
    source = add_source(bpy)
    source.vertex_groups.new(name="Group")
    select_only(bpy, source)
    cls = _operator(bpy, name)
    rna = getattr(bpy.ops.closest_surface, name).get_rna_type()
    visible = {p.identifier for p in rna.properties if p.identifier != "rna_type" and not p.is_hidden}
    defaults = {p.identifier: (p.default if getattr(p, "array_length", 0) == 0 else tuple(p.default_array))
                for p in rna.properties if p.identifier != "rna_type"}
    switches = SWITCHES.get(name, {})
    conditional = CONDITIONAL.get(name, {})
    seen = set()
    for combination in itertools.product(*switches.values()):
        values = dict(defaults, **dict(zip(switches, combination)))
        calls = []
        cls.draw(Drawn(cls, rna, values, PanelLayout(bpy, calls)), bpy.context)
        drawn = [prop for kind, prop in calls if kind == "prop"]
        assert len(drawn) == len(set(drawn)), f"drawn twice: {drawn}"
        seen |= set(drawn)
        for option, condition in conditional.items():
            key, wanted = condition if isinstance(condition, tuple) else (condition, None)
            applies = values[key] == wanted if wanted is not None else bool(values[key])
            assert (option in drawn) == applies, (option, values)
        # The structure's options sit in a closed sub-panel, after everything else.
        assert ("panel", ("closest_surface_advanced", True)) in calls
        assert drawn[-2:] == ["structure", "leaf_size"]
    assert seen == visible, f"never drawn: {visible - seen}; not options: {seen - visible}"


def test_the_target_collection_and_source_fields_search_what_the_scene_holds(bpy, scene):
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    searched = []

    class Searching(PanelLayout):
        def prop_search(self, data, name, search_data, search_name, **kwargs):
            searched.append((name, search_data, search_name))
            super().prop_search(data, name, search_data, search_name, **kwargs)

    cls = _operator(bpy, "snap")
    rna = bpy.ops.closest_surface.snap.get_rna_type()
    values = {p.identifier: p.default for p in rna.properties if p.identifier != "rna_type"}
    cls.draw(Drawn(cls, rna, values, Searching(bpy, [])), bpy.context)
    assert ("target", bpy.context.scene, "objects") in searched
    assert ("target_collection", bpy.data, "collections") in searched
    assert ("source", bpy.context.scene, "objects") in searched
    assert ("vertex_group", bpy.data.objects["Source"], "vertex_groups") in searched


def test_without_a_target_the_active_object_is_the_target_of_the_other_selected_ones(bpy, scene):
    target, source = add_target(bpy), add_source(bpy)
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    source.select_set(True)
    target.select_set(True)
    bpy.context.view_layer.objects.active = target  # selected last: the active one
    assert bpy.ops.closest_surface.snap() == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    assert "selected to active" in bpy.ops.closest_surface.snap.get_rna_type().properties["target"].description
    # Alone, the active object is no target: the refusal says how to give one.
    select_only(bpy, source)
    with pytest.raises(RuntimeError, match="select the sources and then the target last"):
        bpy.ops.closest_surface.snap()

