"""Bad input is reported and changes nothing; undo restores every change bit for bit."""

import sys

import numpy as np
import pytest

import blender_env
from scenes import (add_source, add_target, assert_cancelled, edit_with_selection, local_positions, select_only,
                    source_over_target, undo_redo_check)


def test_no_target(bpy, scene):
    source = add_source(bpy)
    select_only(bpy, source)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(), "No target: set Target in the Closest Surface panel")


def test_missing_target(bpy, scene):
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Nope"), "No object named 'Nope' for the target")


def test_target_without_a_surface(bpy, scene):
    bpy.ops.object.light_add(type='POINT')
    bpy.context.object.name = "Lamp"
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Lamp"), "'Lamp' is a light, which has nothing to search")


def test_target_without_faces(bpy, scene):
    bpy.ops.mesh.primitive_plane_add()
    plane = bpy.context.object
    plane.name = "Wire"
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.delete(type='ONLY_FACE')
    bpy.ops.object.mode_set(mode='OBJECT')
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Wire"), "'Wire' has no faces")


@pytest.mark.parametrize("position, message", [
    ((float("nan"), 0.0, 0.0), r"has non-finite vertex positions \(NaN or inf\)"),
    ((2e19, 0.0, 0.0), r"has vertices beyond \+-1e\+18 in world space: scale it down"),
])
@pytest.mark.parametrize("role", ["target", "source"])
def test_positions_the_core_cannot_take(bpy, scene, role, position, message):
    target, source = add_target(bpy), add_source(bpy)
    select_only(bpy, source)
    (target if role == "target" else source).data.vertices[0].co = position
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"), f"The {role} '{role.title()}' {message}")


def test_source_equal_to_target(bpy, scene):
    target = add_target(bpy)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target", source="Target"), "is the target itself")
    edit_with_selection(bpy, target, range(10))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"), "is the target itself")


def test_nothing_selected(bpy, scene):
    add_target(bpy)
    select_only(bpy)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"), "Nothing selected")
    source = add_source(bpy)
    edit_with_selection(bpy, source, [])
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"), "no vertices are selected")


def test_objects_sharing_a_mesh_are_refused_together(bpy, scene):
    # Linked duplicates hold one set of vertices: the second snap would overwrite the first.
    add_target(bpy)
    source = add_source(bpy)
    twin = source.copy()
    twin.name = "Twin"
    twin.location.x += 0.5
    bpy.context.collection.objects.link(twin)
    select_only(bpy, source, twin)
    shared = "'Source' and 'Twin' share the mesh '.*', which holds one set of vertices for both"
    for call in (bpy.ops.closest_surface.snap, bpy.ops.closest_surface.measure):
        assert_cancelled(bpy, lambda: call(target="Target"), shared)
    select_only(bpy, twin)
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}


def test_objects_disabled_in_the_viewport_are_refused(bpy, scene):
    # Blender evaluates neither their modifiers nor their transform.
    target, source = add_target(bpy), add_source(bpy)
    select_only(bpy, source)
    disabled = "is disabled in the viewport .*: enable it, or hide it with the eye icon instead"
    target.hide_viewport = True
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"), "The target 'Target' " + disabled)
    group = bpy.data.collections.new("Targets")
    bpy.context.scene.collection.children.link(group)
    group.objects.link(target)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target_collection="Targets"),
                     "The target collection 'Targets' holds no objects to search .* enabled in the viewport")
    target.hide_viewport = False
    source.hide_viewport = True
    for call in (bpy.ops.closest_surface.snap, bpy.ops.closest_surface.measure, bpy.ops.closest_surface.align):
        assert_cancelled(bpy, lambda: call(target="Target", source="Source"), "The source 'Source' " + disabled)


def test_hausdorff_against_a_collection_is_refused(bpy, scene):
    target, source = add_target(bpy), add_source(bpy)
    group = bpy.data.collections.new("Targets")
    bpy.context.scene.collection.children.link(group)
    group.objects.link(target)
    group.objects.link(add_target(bpy, "Second"))
    select_only(bpy, source)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target_collection="Targets", use_hausdorff=True),
                     "Hausdorff distance needs one target object, not a collection")


def test_missing_vertex_group(bpy, scene):
    add_target(bpy)
    source = add_source(bpy)
    source.vertex_groups.new(name="Cuff")
    select_only(bpy, source)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target", vertex_group="Collar"),
                     r"'Source' has no vertex group 'Collar': it has \['Cuff'\]")


def test_linked_library_data_is_refused(bpy, scene, tmp_path):
    add_target(bpy)
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.name = "LinkedCube"
    library = tmp_path / "library.blend"
    bpy.data.libraries.write(str(library), {bpy.data.objects["LinkedCube"], bpy.data.objects["LinkedCube"].data})
    bpy.data.objects.remove(bpy.data.objects["LinkedCube"])
    with bpy.data.libraries.load(str(library), link=True) as (data_from, data_to):
        data_to.objects = ["LinkedCube"]
    linked = data_to.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    assert linked.library is not None
    for tool in (bpy.ops.closest_surface.snap, bpy.ops.closest_surface.measure):
        assert_cancelled(bpy, lambda: tool(target="Target", source="LinkedCube"),
                         "uses linked library data that cannot be edited")


def test_poll_outside_object_and_edit_mode(bpy, scene):
    source = add_source(bpy)
    select_only(bpy, source)
    bpy.ops.object.mode_set(mode='SCULPT')
    with pytest.raises(RuntimeError, match=r"Works in Object Mode, or Edit Mode of meshes, point clouds or Curves \(hair\) objects"):
        bpy.ops.closest_surface.snap(target="Source")


@pytest.mark.parametrize("align", [False, True], ids=["moved", "moved and turned"])
def test_undo_redo_cursor(bpy, scene, align):
    add_target(bpy)
    cursor = bpy.context.scene.cursor
    cursor.location, cursor.rotation_euler = (2.0, 1.0, 0.5), (0.2, 0.4, -0.3)
    rotation = tuple(cursor.rotation_euler)
    undo_redo_check(
        bpy, lambda: bpy.ops.closest_surface.snap_cursor('EXEC_DEFAULT', True, target="Target", use_align_normal=align),
        lambda: (tuple(cursor.location), tuple(cursor.rotation_euler)),
    )
    # Moved only, the cursor keeps its rotation bit for bit.
    assert (tuple(cursor.rotation_euler) != rotation) == align


def test_undo_redo_origins(bpy, scene):
    add_target(bpy)
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(2.5, -1.0, 1.0))
    bpy.ops.mesh.primitive_cone_add(location=(-2.0, 0.5, 2.0))
    select_only(bpy, bpy.data.objects["Cube"], bpy.data.objects["Cone"])
    undo_redo_check(
        bpy, lambda: bpy.ops.closest_surface.snap_origins('EXEC_DEFAULT', True, target="Target"),
        lambda: tuple(tuple(map(tuple, bpy.data.objects[n].matrix_world)) for n in ("Cube", "Cone")),
    )


@pytest.mark.parametrize("mode", ["OBJECT", "EDIT"])
def test_undo_redo_measure_attribute(bpy, scene, mode):
    source_over_target(bpy, mode, range(0, 40, 2))

    def read():
        obj = bpy.data.objects["Source"]
        if obj.mode == 'EDIT':
            obj.update_from_editmode()
        attribute = obj.data.attributes.get("surface_distance")
        return None if attribute is None else np.array([d.value for d in attribute.data]).tobytes()

    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target"), read)


def test_undo_redo_what_is_shown_beside_the_scene(bpy, scene):
    # The overlay's matches, the measurement Export Measurement writes and the heatmap's
    # legend live outside Blender's data: undo and redo must take them back and forth too.
    addon = sys.modules[blender_env.MODULE].addon
    add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    corners = local_positions(bpy, "Source")

    def shown():
        matches, legend = addon.state.shown.matches(), addon.ui.legend.current()
        summary = addon.operators.measure.last_measurement["summary"]
        return (tuple(sorted(matches)), tuple(m[2].tobytes() for m in matches.values()),
                None if legend is None else (legend.low, legend.high, legend.counts.tobytes()),
                None if summary is None else (summary["count"], summary["mean"]),
                bpy.ops.closest_surface.export_measurement.poll())

    nothing = shown()
    assert nothing == ((), (), None, None, False)
    measure = lambda **options: bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", **options)
    undo_redo_check(bpy, lambda: measure(use_heatmap=True), shown)
    heatmap = shown()
    assert heatmap[0] == ("Source",) and heatmap[2] is not None and heatmap[4]
    # A second measurement: to the target's edges, without the heatmap.
    undo_redo_check(bpy, lambda: measure(use_heatmap=False, target_element='EDGES'), shown)
    plain = shown()
    assert plain[2] is None and plain[1] != heatmap[1] and plain[3] != heatmap[3]
    # Undone step by step, each state comes back as it was shown; a snap's matches too.
    bpy.ops.ed.undo()
    assert shown() == heatmap
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target", target_element='POINTS'),
                    shown)
    assert shown()[1] != heatmap[1] and shown()[2:] == heatmap[2:]
    for _ in range(6):  # back through the steps pushed before each call, to before the first
        bpy.ops.ed.undo()
        if shown() != heatmap:
            break
    assert shown() == nothing
    np.testing.assert_array_equal(local_positions(bpy, "Source"), corners)


def test_matches_of_sources_measured_in_turn_are_all_shown_and_undo_takes_back_the_last(bpy, scene):
    addon = sys.modules[blender_env.MODULE].addon
    add_target(bpy)
    first, second = add_source(bpy, name="First"), add_source(bpy, name="Second")
    second.location.x += 0.2
    measured = []
    for source in (first, second):
        select_only(bpy, source)
        bpy.ops.ed.undo_push(message="before")
        assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
        measured.append(sorted(addon.state.shown.matches()))
    assert measured == [["First"], ["First", "Second"]]
    bpy.ops.ed.undo()
    assert sorted(addon.state.shown.matches()) == ["First"]


def test_a_refusal_is_the_last_result_scripts_read(bpy, scene):
    addon = sys.modules[blender_env.MODULE].addon
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    with pytest.raises(RuntimeError):
        bpy.ops.closest_surface.snap(target="Nope")
    last = addon.state.results.last()
    assert last == {"operator": "CLOSEST_SURFACE_OT_snap", "error": last["error"], "bad_input": True}
    assert last["error"].startswith("No object named 'Nope'") or "'Nope'" in last["error"]


@pytest.mark.parametrize("collection", [False, True], ids=["one target", "a collection"])
def test_building_shows_its_progress_and_names_the_targets_it_skips(bpy, scene, capfd, monkeypatch, collection):
    addon = sys.modules[blender_env.MODULE].addon
    # Every update printed: the progress starts after half a second, longer than these builds.
    monkeypatch.setattr(addon.scene.progress.Progress.__init__, "__defaults__", (0.0, False, None))
    target = add_target(bpy)
    options = {"target": "Target"}
    if collection:
        group = bpy.data.collections.new("Parts")
        bpy.context.scene.collection.children.link(group)
        loose = bpy.data.objects.new("Loose", bpy.data.meshes.new("Loose"))
        loose.data.from_pydata([(0, 0, 0), (1, 0, 0)], [], [])
        for obj in (target, loose):
            group.objects.link(obj)
        options = {"target_collection": "Parts"}
    capfd.readouterr()
    assert bpy.ops.closest_surface.build_tree(**options) == {'FINISHED'}
    out, err = capfd.readouterr()
    assert "Building the search tree: 100.0%" in err
    fractions = [float(part.split("%")[0]) for part in err.split("Building the search tree: ")[1:]]
    assert fractions == sorted(fractions) and len(fractions) >= 2  # a line at most every half second
    if collection:
        assert "Skipped 'Loose': no faces" in out + err


def test_hausdorff_with_too_many_samples_is_refused(bpy, scene, monkeypatch):
    # At 2 subdivisions a surface's samples are counted as its vertices and 4 per
    # triangle: the target's 42 + 4 * 80 = 362, the source's 642 + 4 * 1280 = 5762.
    add_source(bpy, name="Small", subdivisions=2, location=(3.0, 0.0, 0.0))
    select_only(bpy, add_source(bpy, subdivisions=4))
    measure = sys.modules[blender_env.MODULE].addon.operators.measure
    call = lambda: bpy.ops.closest_surface.measure(target="Small", use_hausdorff=True, hausdorff_subdivisions=2)
    monkeypatch.setattr(measure, "MAX_HAUSDORFF_SAMPLES", 361)
    assert_cancelled(bpy, call, r"The Hausdorff distance at 2 subdivisions would search up to 362 samples of 'Small' "
                                r"\(at most 361\): lower Hausdorff Subdivisions")
    # The source's, when its own surface is built (after the measurement: nothing written yet).
    monkeypatch.setattr(measure, "MAX_HAUSDORFF_SAMPLES", 5761)
    assert_cancelled(bpy, call, r"would search up to 5,762 samples of 'Source' \(at most 5,761\)")
    monkeypatch.setattr(measure, "MAX_HAUSDORFF_SAMPLES", 5762)
    assert call() == {'FINISHED'}


def test_undo_gives_the_viewports_their_colours_back(bpy, scene):
    # The heatmap switches the screen's viewports to attribute colours; Blender's undo
    # leaves screens alone, so the add-on gives each its colour type back, unless it
    # was changed by hand since.
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    screen = bpy.data.screens["Layout"]
    view = next(space for area in screen.areas for space in area.spaces if space.type == 'VIEW_3D')
    other = next(space for area in bpy.data.screens["Shading"].areas for space in area.spaces if space.type == 'VIEW_3D')
    view.shading.color_type, other.shading.color_type = 'OBJECT', 'TEXTURE'

    def measure(**options):
        with bpy.context.temp_override(screen=screen):
            assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", **options) == {'FINISHED'}

    bpy.ops.ed.undo_push(message="before the heatmap")
    measure(use_heatmap=True)
    assert (view.shading.color_type, other.shading.color_type) == ('VERTEX', 'TEXTURE')  # this screen's only
    bpy.ops.ed.undo()
    assert view.shading.color_type == 'OBJECT'
    assert "surface_distance_color" not in bpy.data.objects["Source"].data.attributes
    bpy.ops.ed.redo()
    assert view.shading.color_type == 'VERTEX'
    # A later step that shows no heatmap of its own keeps it; undoing that step too.
    bpy.ops.ed.undo_push(message="before the plain measurement")
    measure(use_heatmap=False)
    assert view.shading.color_type == 'VERTEX'
    bpy.ops.ed.undo()
    assert view.shading.color_type == 'VERTEX'
    # Changed by hand since: left as the user set it when the heatmap is undone.
    view.shading.color_type = 'SINGLE'
    for _ in range(3):
        bpy.ops.ed.undo()
        if "surface_distance_color" not in bpy.data.objects["Source"].data.attributes:
            break
    assert "surface_distance_color" not in bpy.data.objects["Source"].data.attributes
    assert view.shading.color_type == 'SINGLE'


def test_states_beside_the_scene_are_kept_for_the_undo_steps_only(bpy, scene):
    # Each kept state holds its matches and measurement arrays: as many as Blender keeps
    # undo steps, plus the one shown.
    undo_state = sys.modules[blender_env.MODULE].addon.state.undo_state
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    edit = bpy.context.preferences.edit
    steps = edit.undo_steps
    edit.undo_steps = 2
    try:
        for _ in range(5):
            assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
        assert len(undo_state._history) == 3
        assert bpy.context.scene.closest_surface.state_step in undo_state._history
    finally:
        edit.undo_steps = steps
