"""The sidebar panels' draw code, run against a recording layout (no screen in background
mode): every property and operator it names must exist."""

import json
import sys
import types

import numpy as np
import pytest

import blender_env
from scenes import add_source, add_target, assert_cancelled, select_only


class OperatorProperties:
    """What ``layout.operator`` returns: only the operator's own properties may be set."""

    def __init__(self, bpy, idname):
        module, name = idname.split(".")
        self._rna = getattr(getattr(bpy.ops, module), name).get_rna_type()

    def __setattr__(self, key, value):
        if not key.startswith("_"):
            assert key in self._rna.properties, f"{key} is not a property of {self._rna.identifier}"
        object.__setattr__(self, key, value)


class Layout:
    """Records what a panel draws and checks each name against Blender's RNA."""

    def __init__(self, bpy, calls):
        self.bpy, self.calls = bpy, calls
        self.use_property_split = self.use_property_decorate = False
        self.active = True

    def _child(self, *args, **kwargs):
        return Layout(self.bpy, self.calls)

    column = row = box = grid_flow = split = _child

    def _icon(self, kwargs):
        icons = self.bpy.types.UILayout.bl_rna.functions["prop"].parameters["icon"].enum_items.keys()
        assert kwargs.get("icon", "NONE") in icons, f"no icon {kwargs['icon']}"

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name}"
        self._icon(kwargs)
        self.calls.append(("prop", name))

    def operator(self, idname, **kwargs):
        self._icon(kwargs)
        properties = OperatorProperties(self.bpy, idname)
        self.calls.append(("operator", idname))
        self.calls.append(("operator properties", properties))
        return properties

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        assert name in data.bl_rna.properties and search_name in search_data.bl_rna.properties
        self._icon(kwargs)
        self.calls.append(("prop", name))

    def label(self, **kwargs):
        self._icon(kwargs)
        self.calls.append(("label", kwargs.get("text", "")))

    def separator(self, **kwargs):
        self.calls.append(("separator", ""))

    def template_color_ramp(self, data, name, **kwargs):
        assert name in data.bl_rna.properties
        self.calls.append(("ramp", name))


@pytest.fixture
def panels(bpy):
    return sys.modules[blender_env.MODULE].addon.ui.panel.classes


@pytest.mark.parametrize("mode", ['OBJECT', 'EDIT', 'SCULPT', 'VERTEX_PAINT', 'WEIGHT_PAINT', 'TEXTURE_PAINT'])
def test_every_panel_draws_with_real_names(bpy, scene, panels, mode):
    bpy.ops.mesh.primitive_monkey_add()
    bpy.context.scene.closest_surface.target = bpy.context.object
    bpy.ops.closest_surface.build_tree()
    bpy.ops.mesh.primitive_cube_add(location=(3, 0, 0))
    bpy.ops.closest_surface.measure(target="Suzanne", use_heatmap=True, use_hausdorff=True)
    bpy.context.scene.closest_surface.live_measure = True  # its toggle and status drawn too
    bpy.ops.object.mode_set(mode=mode)
    drawn = {}
    for cls in panels:
        calls = []
        panel = types.SimpleNamespace(layout=Layout(bpy, calls))
        if hasattr(cls, "draw_header"):
            cls.draw_header(panel, bpy.context)
        cls.draw(panel, bpy.context)
        drawn[cls.__name__] = calls
    operators = {name for calls in drawn.values() for kind, name in calls if kind == "operator"}
    assert {"closest_surface.build_tree", "closest_surface.snap", "closest_surface.snap_cursor",
            "closest_surface.snap_origins", "closest_surface.snap_objects", "closest_surface.measure",
            "closest_surface.align",
            "closest_surface.export_measurement"} <= operators
    assert ("prop", "show_overlay") in drawn["CLOSEST_SURFACE_PT_overlay"]
    assert ("prop", "target_element") in drawn["CLOSEST_SURFACE_PT_main"]
    assert [name for kind, name in drawn["CLOSEST_SURFACE_PT_advanced"] if kind == "prop"] == [
        "structure", "leaf_size", "threads"]
    assert ("ramp", "color_ramp") in drawn["CLOSEST_SURFACE_PT_deviation"]
    labels = [text for kind, text in drawn["CLOSEST_SURFACE_PT_results"] if kind == "label"]
    assert any(text.startswith("Hausdorff") for text in labels)
    assert any("CovarianceTree" in text for kind, text in drawn["CLOSEST_SURFACE_PT_main"] if kind == "label")
    assert ("prop", "live_measure") in drawn["CLOSEST_SURFACE_PT_tools"]
    bpy.ops.object.mode_set(mode='OBJECT')
    bpy.context.scene.closest_surface.live_measure = False


def test_the_snap_menu_lists_the_snapping_tools_until_unregistered(bpy, scene):
    import addon_utils

    menus = sys.modules[blender_env.MODULE].addon.ui.menus
    assert menus.draw_snap_menu in bpy.types.VIEW3D_MT_snap._dyn_ui_initialize()
    def listed():
        calls = []
        menus.draw_snap_menu(types.SimpleNamespace(layout=Layout(bpy, calls)), bpy.context)
        return [name for kind, name in calls if kind == "operator"]

    # Object Mode moves objects; whole meshes are not flattened from here.
    assert listed() == ["closest_surface.snap_objects", "closest_surface.snap_origins", "closest_surface.snap_cursor"]
    bpy.ops.mesh.primitive_cube_add()
    bpy.ops.object.mode_set(mode='EDIT')
    assert listed() == ["closest_surface.snap", "closest_surface.snap_cursor"]
    bpy.ops.object.mode_set(mode='OBJECT')
    addon_utils.disable(blender_env.MODULE, default_set=True)
    try:
        assert menus.draw_snap_menu not in bpy.types.VIEW3D_MT_snap._dyn_ui_initialize()
    finally:
        addon_utils.enable(blender_env.MODULE, default_set=True)


def test_worst_spots_are_listed_and_each_button_goes_to_its_vertex(bpy, scene, panels):
    add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    assert bpy.ops.closest_surface.measure(target="Target", worst_count=3) == {'FINISHED'}
    worst = json.loads(bpy.context.scene.closest_surface.last_measure)["worst"]
    calls = []
    results = next(cls for cls in panels if cls.__name__ == "CLOSEST_SURFACE_PT_results")
    results.draw(types.SimpleNamespace(layout=Layout(bpy, calls)), bpy.context)
    buttons = [value for kind, value in calls if kind == "operator properties"
               and value._rna.identifier == "CLOSEST_SURFACE_OT_select_spot"]
    assert [(b.source, b.index) for b in buttons] == [(s["source"], s["index"]) for s in worst]
    # A button's call selects exactly that vertex, in Object Mode and in Edit Mode.
    for mode in ('OBJECT', 'EDIT'):
        bpy.ops.object.mode_set(mode=mode)
        spot = buttons[1]
        assert bpy.ops.closest_surface.select_spot(source=spot.source, index=spot.index, location=spot.location,
                                                   size=spot.size) == {'FINISHED'}
        bpy.ops.object.mode_set(mode='OBJECT')
        assert [v.index for v in source.data.vertices if v.select] == [spot.index]
        assert bpy.context.view_layer.objects.active == source
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.select_spot(source="Source", index=10**6),
                     "'Source' has 42 vertices, not vertex 1000000: measure again")
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.select_spot(source="Gone", index=0), "No object named 'Gone'")


# Every option that is a length: typed in a field it takes the scene's units ("5 mm").
LENGTHS = {("snap", "offset"), ("snap", "max_distance"), ("snap_cursor", "offset"), ("snap_origins", "offset"),
           ("snap_origins", "max_distance"), ("snap_objects", "offset"), ("snap_objects", "max_distance"),
           ("measure", "max_distance"), ("measure", "tolerance"),
           ("measure", "heatmap_min"), ("measure", "heatmap_max"), ("measure", "worst_radius"),
           ("align", "max_distance"), ("select_spot", "size"), ("select_spot", "location"),
           # and the panel's remembered ones
           ("settings", "offset"), ("settings", "max_distance"), ("settings", "tolerance"), ("settings", "heatmap_min"),
           ("settings", "heatmap_max")}


def _all_properties(bpy):
    """(owner, property) for every option of every operator and every panel setting a person sees."""
    for name in dir(bpy.ops.closest_surface):
        for prop in getattr(bpy.ops.closest_surface, name).get_rna_type().properties:
            if prop.identifier != "rna_type" and not prop.is_hidden:
                yield name, prop
    for prop in bpy.types.Scene.bl_rna.properties["closest_surface"].fixed_type.properties:
        if prop.identifier not in ("rna_type", "name") and not prop.is_hidden:
            yield "settings", prop


def test_every_option_has_a_tooltip_and_lengths_take_the_scenes_units(bpy):
    walked = list(_all_properties(bpy))
    assert len(walked) > 80
    assert [(owner, p.identifier) for owner, p in walked if not p.description.strip()] == []
    lengths = {(owner, p.identifier) for owner, p in walked if p.type == 'FLOAT' and p.unit == 'LENGTH'}
    assert lengths == LENGTHS
    for owner, prop in walked:
        if (owner, prop.identifier) in LENGTHS:  # a distance (or a position), not a bare number
            assert prop.subtype in ('DISTANCE', 'TRANSLATION'), (owner, prop.identifier, prop.subtype)
    # What that gives a person typing "5 mm" into such a field in a metric scene:
    assert bpy.utils.units.to_value('METRIC', 'LENGTH', "5 mm") == pytest.approx(0.005)


REMEMBERED = dict(offset=0.25, use_max_distance=True, max_distance=0.5, vertex_group="Group", influence=0.5,
                  use_facing=True, use_signed=True, sign_method='winding_number', use_heatmap=True,
                  heatmap_range='FIXED', heatmap_min=0.1, heatmap_max=0.9, heatmap_clamp=False,
                  use_select_beyond=True, tolerance=0.2)


def _drawn_calls(bpy, panels, name):
    cls = next(c for c in panels if c.__name__ == name)
    calls = []
    cls.draw(types.SimpleNamespace(layout=Layout(bpy, calls)), bpy.context)
    return calls


def test_the_panels_buttons_pass_the_remembered_options_and_scripts_do_not_see_them(bpy, scene, panels):
    remembered = sys.modules[blender_env.MODULE].addon.state.remembered
    assert set(REMEMBERED) == set(remembered.remembered_names())  # every one set below
    target, source = add_target(bpy), add_source(bpy)
    select_only(bpy, source)
    source.vertex_groups.new(name="Group").add(list(range(len(source.data.vertices))), 1.0, 'REPLACE')
    settings = scene.closest_surface
    for name, value in REMEMBERED.items():
        setattr(settings, name, value)
    calls = _drawn_calls(bpy, panels, "CLOSEST_SURFACE_PT_tools") + _drawn_calls(bpy, panels,
                                                                                 "CLOSEST_SURFACE_PT_deviation")
    buttons = [(calls[k][1], calls[k + 1][1]) for k in range(len(calls) - 1) if calls[k][0] == "operator"]
    checked = set()
    for idname, properties in buttons:
        for name in remembered.BY_OPERATOR.get(idname, ()):
            assert getattr(properties, name) == pytest.approx(REMEMBERED[name]) if isinstance(REMEMBERED[name], float) \
                else getattr(properties, name) == REMEMBERED[name], (idname, name)
            checked.add(name)
    assert checked == set(REMEMBERED)
    # The options shown where they are set: every remembered one is drawn in one of the option panels.
    drawn = {name for panel in ("CLOSEST_SURFACE_PT_snap_options", "CLOSEST_SURFACE_PT_measure_options")
             for kind, name in _drawn_calls(bpy, panels, panel) if kind == "prop"}
    assert drawn == set(REMEMBERED)
    # A script's call gets its defaults, whatever the panel holds: vertices land on the surface.
    from scenes import expected_snap, float32_tolerance, world_positions
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    # The click's call, with the options copied from the panel, offsets them instead.
    snap = dict(next(vars(p) for i, p in buttons if i == "closest_surface.snap"))
    snap = {k: v for k, v in snap.items() if not k.startswith("_")}
    assert bpy.ops.closest_surface.snap(target="Target", **snap) == {'FINISHED'}
    moved = world_positions(source)
    assert not np.allclose(moved, expected, atol=1e-3)
