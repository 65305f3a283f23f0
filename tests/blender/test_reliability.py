"""Edges where work could be lost or wrong: sources in Edit Mode named by scripts, number
options that are NaN, infinite or out of range, collection instances as targets, targets
a script set to anything, linked duplicates and what the messages call things."""

import math
import re

import numpy as np
import pytest

from oracle import closest_on_mesh
from scenes import (add_source, add_target, edit_with_selection, expected_snap, float32_tolerance, select_only,
                    world_positions)
from scenes import assert_cancelled, scene_state

NAN, INF = float("nan"), float("inf")


def test_snap_of_a_named_source_in_edit_mode_is_kept_after_leaving_it(bpy, scene):
    target, source = add_target(bpy), add_source(bpy)
    chosen = np.arange(0, 42, 3)
    edit_with_selection(bpy, source, chosen)
    before = world_positions(source)
    expected, _ = expected_snap(bpy, before[chosen], [target])
    assert bpy.ops.closest_surface.snap(target="Target", source="Source") == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    after = world_positions(source)
    np.testing.assert_allclose(after[chosen], expected, atol=float32_tolerance(expected))
    others = np.setdiff1d(np.arange(len(before)), chosen)
    np.testing.assert_array_equal(after[others], before[others])


def test_measure_of_a_named_source_in_edit_mode_stores_its_selection(bpy, scene):
    target, source = add_target(bpy), add_source(bpy)
    chosen = np.arange(5, 30)
    edit_with_selection(bpy, source, chosen)
    _, distances = expected_snap(bpy, world_positions(source)[chosen], [target])
    assert bpy.ops.closest_surface.measure(target="Target", source="Source") == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored[chosen], distances, rtol=1e-5, atol=1e-6)
    assert np.isnan(np.delete(stored, chosen)).all()


def _number_options(bpy):
    """(operator, option, extra arguments) for every number option of every tool."""
    cases = []
    for name in ("snap", "snap_cursor", "snap_origins", "measure", "align", "build_tree", "select_spot"):
        rna = getattr(bpy.ops.closest_surface, name).get_rna_type()
        for prop in rna.properties:
            if prop.type in {'FLOAT', 'INT'} and not prop.is_hidden:
                cases.append((name, prop))
    return cases


def _call_with(bpy, name, prop, value, **more):
    """Calls tool ``name`` on the scene's Source and Target with option ``prop`` set to
    ``value`` (its first component, for a vector)."""
    extra = {"source": "Source"} if name in {"snap", "measure", "align", "select_spot"} else {}
    if name != "select_spot":
        extra["target"] = "Target"
    given = (value,) + (0,) * (prop.array_length - 1) if prop.array_length else value
    return getattr(bpy.ops.closest_surface, name)(**extra, **more, **{prop.identifier: given})


def test_every_number_option_refuses_nan_inf_and_values_out_of_range(bpy, scene):
    """Walks every number option of every tool: NaN, inf, -inf, below and above its
    range and a huge value are each refused by name, with the scene as it was."""
    add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    cases = _number_options(bpy)
    assert {(n, p.identifier) for n, p in cases} >= {
        ("snap", "offset"), ("snap", "influence"), ("snap", "max_distance"), ("measure", "tolerance"),
        ("measure", "heatmap_min"), ("measure", "hausdorff_subdivisions"), ("align", "overlap"), ("align", "iterations")}
    checked = 0
    for name, prop in cases:
        bad = [] if prop.type == 'INT' else [NAN, INF, -INF]
        if prop.soft_min > -1e38:
            bad.append(prop.soft_min - (1 if prop.type == 'INT' else max(1.0, abs(prop.soft_min))))
        if prop.soft_max < 1e38 and prop.soft_max < 2**31 - 1:
            bad.append(prop.soft_max + (1 if prop.type == 'INT' else max(1.0, abs(prop.soft_max))))
        # The range in words; a maximum left at the type's largest value is not one to print
        # (no option leaves its minimum unset and has a maximum).
        largest = 2**31 - 1 if prop.type == 'INT' else float(np.finfo(np.float32).max)
        assert prop.soft_min > -largest or prop.soft_max >= largest, prop.identifier
        words = f"at least {prop.soft_min:g}" if prop.soft_max >= largest else f"{prop.soft_min:g} to {prop.soft_max:g}"
        for value in bad:
            expected = f"^Error: {prop.name} is " + (
                "NaN: give a finite number" if math.isnan(value) else "infinite: give a finite number"
                if math.isinf(value) else re.escape(f"{value:g}, outside its range ({words}): give a number in"))
            assert_cancelled(bpy, lambda: _call_with(bpy, name, prop, value), expected)
            checked += 1
    assert checked > 30 and ("select_spot", "index") in {(n, p.identifier) for n, p in cases}


@pytest.mark.parametrize("operator, options", [
    ("snap", dict(source="Source", offset=1e30)),
    ("snap_cursor", dict(offset=-1e30)),
    ("snap_origins", dict(offset=3e38)),
])
def test_an_offset_that_would_leave_the_world_is_refused(bpy, scene, operator, options):
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: getattr(bpy.ops.closest_surface, operator)(target="Target", **options),
                     r"Offset .* would put .* beyond \+-1e\+18 in world space: give a smaller Offset")


def _instanced_cube(bpy, offset=(0.5, 0.0, 0.0), linked=False):
    """A cube in its own collection (not linked to the scene unless ``linked``), instanced
    by a turned, scaled empty; returns the empty and the cube's world vertices and
    triangles where the instance draws it, worked out by hand."""
    from mathutils import Matrix

    collection = bpy.data.collections.new("Parts")
    collection.instance_offset = offset
    mesh = bpy.data.meshes.new("Cube")
    corners = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh.from_pydata(corners, [], faces)
    cube = bpy.data.objects.new("Cube", mesh)
    cube.location = (0.2, 0.1, -0.3)
    collection.objects.link(cube)
    if linked:
        bpy.context.scene.collection.children.link(collection)
    empty = bpy.data.objects.new("Instance", None)
    empty.instance_type = 'COLLECTION'
    empty.instance_collection = collection
    empty.location = (3.0, -1.0, 2.0)
    empty.rotation_euler = (0.3, 0.5, -0.2)
    empty.scale = (1.5, 0.7, 1.2)
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.view_layer.update()
    matrix = np.array(empty.matrix_world @ Matrix.Translation([-c for c in offset]) @ cube.matrix_world)
    co = np.array(corners) @ matrix[:3, :3].T + matrix[:3, 3]
    tris = np.array([(f[0], f[i], f[i + 1]) for f in faces for i in (1, 2)])
    return empty, co, tris


def test_a_collection_instance_is_searched_where_it_is_drawn(bpy, scene):
    empty, co, tris = _instanced_cube(bpy)
    points = co.mean(axis=0) + np.random.default_rng(3).normal(scale=1.5, size=(60, 3))
    mesh = bpy.data.meshes.new("Probe")
    mesh.from_pydata(points.tolist(), [], [])
    probe = bpy.data.objects.new("Probe", mesh)
    bpy.context.scene.collection.objects.link(probe)
    select_only(bpy, probe)
    assert bpy.ops.closest_surface.measure(target="Instance") == {'FINISHED'}
    stored = np.array([d.value for d in probe.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, closest_on_mesh(points, co, tris)[1], rtol=1e-5, atol=1e-6)
    # A collection holding only that instance is a target collection too.
    holder = bpy.data.collections.new("Holder")
    bpy.context.scene.collection.children.link(holder)
    holder.objects.link(empty)
    bpy.context.scene.collection.objects.unlink(empty)
    assert bpy.ops.closest_surface.snap(target_collection="Holder") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(probe), closest_on_mesh(points, co, tris)[0], atol=1e-5)


def test_a_target_collection_outside_the_scene_is_refused_with_its_instance_named(bpy, scene):
    _instanced_cube(bpy)
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target_collection="Parts"),
                     "The target collection 'Parts' is not in the scene.*pick its instance 'Instance' as the target")


def test_a_panel_target_a_script_set_to_a_camera_is_refused(bpy, scene):
    camera = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(camera)
    bpy.context.scene.closest_surface.target = camera
    select_only(bpy, add_source(bpy))
    for operator in ("snap", "measure", "snap_cursor", "build_tree"):
        assert_cancelled(bpy, getattr(bpy.ops.closest_surface, operator),
                         "The target 'Cam' is a camera, which has nothing to search")


def test_linked_duplicates_are_told_they_share_a_mesh(bpy, scene):
    target = add_target(bpy)
    twin = bpy.data.objects.new("Twin", target.data)
    bpy.context.scene.collection.objects.link(twin)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target", source="Twin"),
                     "'Twin' and the target 'Target' share the mesh 'Suzanne' \\(linked duplicates\\)")


def test_point_clouds_sharing_their_data_are_refused_together(bpy, scene):
    from scenes import add_cloud

    add_target(bpy)
    cloud = add_cloud(bpy)
    twin = cloud.copy()
    twin.name = "Twin"
    bpy.context.collection.objects.link(twin)
    select_only(bpy, cloud, twin)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"),
                     "'Cloud' and 'Twin' share the data '.*', which holds one set of vertices for both: select only "
                     "one of them, or give each its own data")


def test_the_bytes_an_undo_state_holds_count_each_buffer_once(bpy):
    # What the undo states' byte budget adds up: arrays in containers and objects'
    # attributes, a view as its base, each buffer once however often it is reached.
    from scenes import addon

    class Holder:
        pass

    a, b, c, d = (np.zeros(n) for n in (10, 200, 3000, 40000))
    holder = Holder()
    holder.d, holder.view, holder.again, holder.me = d, b[5:], a, holder  # a cycle, too
    values = [a, {"x": b, "y": [a, (c, 7)]}, holder, "text", bpy.context.scene]
    seen = set()
    assert addon().state.undo_state._array_bytes(values, seen) == a.nbytes + b.nbytes + c.nbytes + d.nbytes
    assert addon().state.undo_state._array_bytes([b, holder], seen) == 0  # counted already
    assert addon().state.undo_state._array_bytes([], set()) == 0


@pytest.mark.parametrize("kind, words", [
    ('EMPTY', "an empty"), ('LIGHT', "a light"), ('CAMERA', "a camera"), ('FONT', "a text object"),
    ('GREASEPENCIL', "a grease pencil object"), ('ARMATURE', "an armature"), ('LATTICE', "a lattice"),
    ('SPEAKER', "a speaker"), ('VOLUME', "a volume"), ('LIGHT_PROBE', "a light probe"),
])
def test_what_messages_call_each_kind_of_object(bpy, scene, kind, words):
    makers = {'EMPTY': lambda: None, 'LIGHT': lambda: bpy.data.lights.new("X", 'POINT'),
              'CAMERA': lambda: bpy.data.cameras.new("X"), 'FONT': lambda: bpy.data.curves.new("X", 'FONT'),
              'GREASEPENCIL': lambda: bpy.data.grease_pencils.new("X"), 'ARMATURE': lambda: bpy.data.armatures.new("X"),
              'LATTICE': lambda: bpy.data.lattices.new("X"), 'SPEAKER': lambda: bpy.data.speakers.new("X"),
              'VOLUME': lambda: bpy.data.volumes.new("X"), 'LIGHT_PROBE': lambda: bpy.data.lightprobes.new("X", 'SPHERE')}
    made = makers[kind]()
    obj = bpy.data.objects.new("Thing", made)
    bpy.context.scene.collection.objects.link(obj)
    assert obj.type == kind
    select_only(bpy, add_source(bpy))
    expected = "has nothing to search" if kind != 'FONT' else None
    if expected:
        assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Thing"), f"'Thing' is {words}, which {expected}")
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Source", source="Thing"), f"'Thing' is {words}, not a")


def test_a_selected_curve_is_named_rather_than_nothing_selected(bpy, scene):
    add_target(bpy)
    bpy.ops.curve.primitive_bezier_curve_add()
    bpy.context.object.name = "Path"
    select_only(bpy, bpy.data.objects["Path"])
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"),
                     "'Path' is a curve, whose shape the tools cannot move or measure")


def test_a_selected_member_of_the_target_collection_is_a_source_not_a_target(bpy, scene):
    group = bpy.data.collections.new("Targets")
    bpy.context.scene.collection.children.link(group)
    target, source = add_target(bpy), add_source(bpy)
    for obj in (target, source):
        for owner in obj.users_collection:
            owner.objects.unlink(obj)
        group.objects.link(obj)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    assert bpy.ops.closest_surface.snap(target_collection="Targets") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_bad_input_leaves_everything_as_it_was(bpy, scene):
    """One sweep of scene_state over refusals that reach different stages of a tool."""
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    before = scene_state(bpy)
    for call in (lambda: bpy.ops.closest_surface.snap(target="Target", influence=NAN),
                 lambda: bpy.ops.closest_surface.measure(target="Target", use_max_distance=True, max_distance=NAN),
                 lambda: bpy.ops.closest_surface.measure(target="Target", use_select_beyond=True, tolerance=NAN)):
        with pytest.raises(RuntimeError):
            call()
    assert scene_state(bpy) == before


def _undo_state(bpy):
    import sys

    import blender_env

    return sys.modules[blender_env.MODULE].addon.state.undo_state


def test_memory_stays_bounded_over_repeated_measurements(bpy, scene, monkeypatch):
    """Numpy reports its buffers to tracemalloc: after the history is full, more calls
    hold no more memory (here with a 4 MB budget and a 20k-vertex source)."""
    import tracemalloc

    monkeypatch.setattr(_undo_state(bpy), "MAX_BYTES", 4 * 2**20)
    add_target(bpy)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=140, y_subdivisions=140, size=3.0)
    grid = bpy.context.object
    assert len(grid.data.vertices) >= 19600
    tracemalloc.start()
    try:
        held = []
        for call in range(24):
            assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", source=grid.name,
                                                   use_heatmap=True) == {'FINISHED'}
            if call in (5, 23):
                held.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    # One state of 20k vertices holds about 1.5 MB: 18 more calls would hold 27 MB more unbounded.
    assert held[1] - held[0] < 3 * 2**20, held


def test_undo_states_do_not_keep_old_target_structures_alive(bpy, scene):
    import gc
    import sys
    import weakref

    import blender_env

    surface = sys.modules[blender_env.MODULE].addon.scene.surface
    target = add_target(bpy)
    select_only(bpy, add_source(bpy))
    assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
    old = weakref.ref(surface.cached_surface(target.name_full).structure)
    target.modifiers["Subdivision"].levels = 2  # other triangles: a new structure
    bpy.context.view_layer.update()
    assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
    gc.collect()
    assert old() is None


def _tilted_plane(bpy):
    """A large flat target through (0, 0, -1) with the unit normal returned."""
    bpy.ops.mesh.primitive_plane_add(size=40.0, location=(0.0, 0.0, -1.0), rotation=(0.3, -0.2, 0.0))
    plane = bpy.context.object
    plane.name = "Plane"
    bpy.context.view_layer.update()
    normal = np.array(plane.matrix_world.to_3x3().col[2])
    return plane, normal / np.linalg.norm(normal), np.array(plane.matrix_world.translation)


def _empty(bpy, name, parent=None, **transform):
    obj = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(obj)
    obj.parent = parent
    for key, value in transform.items():
        setattr(obj, key, value)
    return obj


@pytest.mark.parametrize("parent_scale", [(2.0, 1.0, 0.5), (-1.5, 0.7, 1.2), (1.0, 1.0, 1.0)])
def test_origins_land_and_align_under_any_chain_of_parents(bpy, scene, parent_scale):
    plane, normal, anchor = _tilted_plane(bpy)
    top = _empty(bpy, "Top", location=(0.5, 0.4, 1.0), rotation_euler=(0.4, 0.2, 0.9), scale=parent_scale)
    # A turned child under a non-uniform scale is sheared in world space.
    middle = _empty(bpy, "Middle", top, location=(0.3, -0.6, 0.8), rotation_euler=(0.7, -0.3, 0.2), scale=(1.0, 0.6, 1.4))
    bottom = _empty(bpy, "Bottom", middle, location=(0.2, 0.5, -0.4), rotation_euler=(-0.5, 0.6, 0.1))
    bpy.context.view_layer.update()
    chain = (top, middle, bottom)
    starts = [np.array(o.matrix_world.translation) for o in chain]
    select_only(bpy, *chain)
    assert bpy.ops.closest_surface.snap_origins(target="Plane", use_align_normal=True, offset=0.25) == {'FINISHED'}
    bpy.context.view_layer.update()
    for obj, start in zip(chain, starts):
        expected = start - np.dot(start - anchor, normal) * normal + 0.25 * normal  # analytic: the plane's foot
        world = np.array(obj.matrix_world)
        np.testing.assert_allclose(world[:3, 3], expected, atol=2e-5, err_msg=obj.name)
        z = world[:3, 2] / np.linalg.norm(world[:3, 2])
        assert np.dot(z, normal) > 1 - 1e-9, (obj.name, np.degrees(np.arccos(min(1.0, np.dot(z, normal)))))


def test_facing_only_moves_vertices_of_faces_without_area_to_the_nearest_face(bpy, scene):
    plane, normal, anchor = _tilted_plane(bpy)
    points = anchor + np.array([[0.0, 0.0, 2.0], [0.5, 0.0, 2.0], [1.0, 0.0, 2.0],  # collinear: no area
                                [0.0, 1.0, 3.0], [1.0, 1.0, 3.0], [0.0, 2.0, 3.0]])
    mesh = bpy.data.meshes.new("Flat")
    mesh.from_pydata(points.tolist(), [], [(0, 1, 2), (3, 4, 5)])
    obj = bpy.data.objects.new("Flat", mesh)
    bpy.context.scene.collection.objects.link(obj)
    select_only(bpy, obj)
    assert bpy.ops.closest_surface.snap(target="Plane", use_facing=True) == {'FINISHED'}
    report = bpy.context.scene.closest_surface.last_report
    expected = points - ((points - anchor) @ normal)[:, None] * normal
    moved = world_positions(obj)
    np.testing.assert_allclose(moved[:3], expected[:3], atol=1e-5)
    assert report.startswith("Snapped ")


def test_a_snap_with_facing_and_max_distance_says_either_may_have_left_a_vertex(bpy, scene):
    plane, normal, anchor = _tilted_plane(bpy)
    select_only(bpy, add_source(bpy, location=tuple(anchor + 5 * normal)))
    assert bpy.ops.closest_surface.snap(target="Plane", use_facing=True, use_max_distance=True,
                                        max_distance=4.0) == {'FINISHED'}
    assert "farther than 4 m or facing none of the target's faces within it left in place" in \
        bpy.context.scene.closest_surface.last_report


@pytest.mark.parametrize("system, length_unit, scale, expected", [
    ('METRIC', 'MILLIMETERS', 0.001, "mm"), ('METRIC', 'ADAPTIVE', 1.0, None), ('IMPERIAL', 'INCHES', 1.0, '"'),
    ('NONE', None, 1.0, ""),
])
def test_legend_labels_and_reports_use_one_unit_of_the_scene(bpy, scene, system, length_unit, scale, expected):
    import re
    import sys

    import blender_env

    settings = bpy.context.scene.unit_settings
    settings.system = system
    if length_unit:
        settings.length_unit = length_unit
    settings.scale_length = scale
    target = add_target(bpy)
    select_only(bpy, add_source(bpy))
    _, distances = expected_snap(bpy, world_positions(bpy.data.objects["Source"]), [target])
    assert bpy.ops.closest_surface.measure(target="Target", use_heatmap=True) == {'FINISHED'}
    labels = sys.modules[blender_env.MODULE].addon.ui.legend.current().labels
    numbers = r"-?[\d.]+(?:e[-+]?\d+)?"
    suffixes = {re.sub(numbers, "", label).strip() for label in labels}
    assert len(suffixes) == 1, labels
    suffix = suffixes.pop()
    if expected is not None:
        assert suffix == expected
    # The top label is the largest distance in that unit (Blender's own conversion).
    factor = 1.0 if system == 'NONE' else bpy.utils.units.to_value(system, 'LENGTH', "1" + suffix) / scale
    assert float(re.match(numbers, labels[-1]).group()) * factor == pytest.approx(distances.max(), rel=1e-3)
    report = bpy.context.scene.closest_surface.last_report
    found = re.search(f"max ({numbers})(.*)$", report)
    assert found.group(2).strip() == suffix, report
    assert float(found.group(1)) * factor == pytest.approx(distances.max(), rel=1e-5)


def test_measure_reads_the_shape_key_mix_the_viewport_shows(bpy, scene):
    target, source = add_target(bpy), add_source(bpy)
    source.shape_key_add(name="Basis")
    key = source.shape_key_add(name="Lift")
    for point in key.data:
        point.co = (point.co[0], point.co[1], point.co[2] + 0.4)
    key.value = 0.5
    source.active_shape_key_index = 1
    bpy.context.view_layer.update()
    m = np.array(source.matrix_world)
    base = np.array([v.co[:] for v in source.data.vertices])
    shown = (base + [0.0, 0.0, 0.2]) @ m[:3, :3].T + m[:3, 3]  # the mix at 0.5, worked out by hand
    _, distances = expected_snap(bpy, shown, [target])
    select_only(bpy, source)
    assert bpy.ops.closest_surface.measure(target="Target") == {'FINISHED'}
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, distances, rtol=1e-5, atol=1e-6)
    # Base Mesh measures the active key's own positions.
    lifted = (base + [0.0, 0.0, 0.4]) @ m[:3, :3].T + m[:3, 3]
    assert bpy.ops.closest_surface.measure(target="Target", use_base_mesh=True) == {'FINISHED'}
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, expected_snap(bpy, lifted, [target])[1], rtol=1e-5, atol=1e-6)


def test_measure_says_when_modifiers_add_vertices_it_cannot_store_on(bpy, scene, capfd):
    add_target(bpy)
    source = add_source(bpy)
    source.modifiers.new("Subdivision", 'SUBSURF')
    select_only(bpy, source)
    assert bpy.ops.closest_surface.measure(target="Target") == {'FINISHED'}
    assert "Modifiers of 'Source' add or remove vertices: the base vertices were measured" in capfd.readouterr().out


def test_export_measurement_resolves_blend_relative_paths_and_refuses_them_unsaved(bpy, scene, tmp_path):
    import os

    add_target(bpy)
    select_only(bpy, add_source(bpy))
    assert bpy.ops.closest_surface.measure(target="Target") == {'FINISHED'}
    with pytest.raises(RuntimeError, match="relative to the .blend file, which is not saved yet"):
        bpy.ops.closest_surface.export_measurement(filepath="//rel.csv")
    assert not os.path.exists("/rel.csv")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    assert bpy.ops.closest_surface.measure(target="Target") == {'FINISHED'}
    assert bpy.ops.closest_surface.export_measurement(filepath="//rel.csv") == {'FINISHED'}
    assert (tmp_path / "rel.csv").is_file() and (tmp_path / "rel.json").is_file()


def test_in_bezier_edit_mode_the_poll_message_says_why_not(bpy, scene):
    add_target(bpy)
    bpy.ops.curve.primitive_bezier_curve_add()
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.context.mode == 'EDIT_CURVE'
    for operator in (bpy.ops.closest_surface.snap, bpy.ops.closest_surface.measure):
        assert not operator.poll()
        with pytest.raises(RuntimeError, match=r"Not in Edit Mode of Bezier and NURBS curves .*convert the object"):
            operator(target="Target")


def test_a_script_without_undo_steps_keeps_no_earlier_states(bpy, scene):
    """Measuring from a script (no undo step recorded) 20 times holds no more than once:
    traced with tracemalloc, which numpy reports its buffers to."""
    import tracemalloc

    add_target(bpy)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=140, y_subdivisions=140, size=3.0)
    grid = bpy.context.object
    tracemalloc.start()
    try:
        held = []
        for call in range(20):
            assert bpy.ops.closest_surface.measure(target="Target", source=grid.name) == {'FINISHED'}
            if call in (2, 19):
                held.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    assert held[1] - held[0] < 1 * 2**20, held  # one state is about 1.5 MB


def test_undo_still_shows_the_measurement_of_each_step(bpy, scene, tmp_path):
    """States of calls that record undo steps survive calls from scripts that do not."""
    add_target(bpy)
    first, second = add_source(bpy, name="First"), add_source(bpy, name="Second", subdivisions=1)
    select_only(bpy, first)
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", source="First") == {'FINISHED'}
    assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", source="Second") == {'FINISHED'}
    for _ in range(3):  # a script's calls: no undo steps
        assert bpy.ops.closest_surface.measure(target="Target", source="Second") == {'FINISHED'}
    bpy.ops.ed.undo()
    assert bpy.ops.closest_surface.export_measurement(filepath=str(tmp_path / "m.csv")) == {'FINISHED'}
    rows = (tmp_path / "m.csv").read_text().splitlines()[1:]
    assert len(rows) == len(first.data.vertices) != len(second.data.vertices)


def test_the_csv_names_each_rows_target_face_and_loop_triangle(bpy, scene, tmp_path):
    import csv

    corners = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    group = bpy.data.collections.new("Boxes")
    bpy.context.scene.collection.children.link(group)
    boxes = []
    for name, shift in (("Left", -2.0), ("Right", 2.0)):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(corners, [], faces)
        box = bpy.data.objects.new(name, mesh)
        box.location = (shift, 0.0, 0.0)
        group.objects.link(box)
        boxes.append(box)
    bpy.context.view_layer.update()
    # One probe point just outside the centre of every face of both boxes.
    points, expected = [], []
    for box in boxes:
        m = np.array(box.matrix_world)
        for number, face in enumerate(faces):
            quad = np.array([corners[i] for i in face])
            centre = quad.mean(axis=0)
            points.append(m[:3, :3] @ (centre * 1.2) + m[:3, 3])
            expected.append((box.name, number))
    mesh = bpy.data.meshes.new("Probe")
    mesh.from_pydata(points, [], [])
    probe = bpy.data.objects.new("Probe", mesh)
    bpy.context.scene.collection.objects.link(probe)
    select_only(bpy, probe)
    assert bpy.ops.closest_surface.measure(target_collection="Boxes") == {'FINISHED'}
    assert bpy.ops.closest_surface.export_measurement(filepath=str(tmp_path / "boxes.csv")) == {'FINISHED'}
    with open(tmp_path / "boxes.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["target"], int(r["face"])) for r in rows] == expected
    for row in rows:  # the loop triangle belongs to the face, by Blender's own numbering
        box = bpy.data.objects[row["target"]]
        box.data.calc_loop_triangles()
        assert box.data.loop_triangles[int(row["loop_triangle"])].polygon_index == int(row["face"])


def _keyed_source(bpy, active):
    """The source sphere with three relative shape keys (one relative to another, one
    with a vertex group), ``active`` the active one."""
    source = add_source(bpy)
    basis = source.shape_key_add(name="Basis")
    rng = np.random.default_rng(8)
    lift = source.shape_key_add(name="Lift")
    push = source.shape_key_add(name="Push")
    side = source.shape_key_add(name="Side")
    for key, scale in ((lift, 0.3), (push, 0.2), (side, 0.25)):
        for point in key.data:
            point.co = tuple(np.array(point.co) + rng.normal(scale=scale, size=3))
    lift.value, push.value, side.value = 0.6, 0.4, 0.7
    push.relative_key = lift
    group = source.vertex_groups.new(name="Half")
    group.add(list(range(0, 42, 2)), 0.5, 'REPLACE')
    side.vertex_group = "Half"
    source.active_shape_key_index = [k.name for k in source.data.shape_keys.key_blocks].index(active)
    del basis
    bpy.context.view_layer.update()
    return source


def _shown(bpy, obj):
    """World positions of the mesh as Blender evaluates it (the shape-key mix)."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    m = np.array(obj.matrix_world)
    return np.array([v.co[:] for v in evaluated.data.vertices]) @ m[:3, :3].T + m[:3, 3]


@pytest.mark.parametrize("active", ["Basis", "Lift", "Push", "Side"])
def test_snap_lands_the_shape_key_mix_the_viewport_shows(bpy, scene, active):
    target = add_target(bpy)
    source = _keyed_source(bpy, active)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, _shown(bpy, source), [target])
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}
    bpy.context.view_layer.update()
    after = _shown(bpy, source)
    # Side moves only the vertices of its group: the others stay, and are reported.
    movable = np.ones(42, dtype=bool) if active != "Side" else np.isin(np.arange(42), np.arange(0, 42, 2))
    np.testing.assert_allclose(after[movable], expected[movable], atol=2e-5)
    report = bpy.context.scene.closest_surface.last_report
    assert report.startswith(f"Snapped {int(movable.sum())} vertices")


def test_point_cloud_messages_speak_of_points(bpy, scene):
    from scenes import add_cloud

    add_target(bpy)
    cloud = add_cloud(bpy)
    select_only(bpy, cloud)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.pointcloud.select_all(action='DESELECT')
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"), "Nothing to do: no points are selected")
    bpy.ops.pointcloud.select_all(action='SELECT')
    assert bpy.ops.closest_surface.measure(target="Target") == {'FINISHED'}
    assert bpy.context.scene.closest_surface.last_report.startswith("162 points: min ")


def _all_finite(bpy):
    """Every object's positions and float attributes are finite and within the core's range."""
    for obj in bpy.data.objects:
        if obj.type == 'MESH':
            co = np.array([v.co[:] for v in obj.data.vertices])
            if co.size and not np.abs(co).max() <= 1e18:
                return False
            for attribute in obj.data.attributes:
                if attribute.data_type == 'FLOAT' and not attribute.name.startswith("."):
                    values = np.array([d.value for d in attribute.data])
                    # A vertex not measured holds NaN by design (no distance): only inf is wrong.
                    if np.isinf(values).any():
                        return False
        if not np.all(np.isfinite(np.array(obj.matrix_world))):
            return False
    return bool(np.all(np.isfinite(np.array(bpy.context.scene.cursor.matrix))))


@pytest.mark.parametrize("value", [1e30, -1e30, 3e38])
def test_every_number_option_at_huge_values_is_refused_or_leaves_the_scene_finite(bpy, scene, value):
    """Walks every number option of every tool with a huge value: either a clean refusal
    with the scene unchanged, or a result with nothing NaN, infinite or beyond +-1e18."""
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    outcomes = set()
    for name, prop in _number_options(bpy):
        switches = {"max_distance": {"use_max_distance": True}, "tolerance": {"use_select_beyond": True},
                    "heatmap_min": {"heatmap_range": 'FIXED', "heatmap_max": 3.4e38},
                    "heatmap_max": {"heatmap_range": 'FIXED'}}.get(prop.identifier, {})
        number = int(max(min(value, 2**31 - 1), -2**31)) if prop.type == 'INT' else value
        before = scene_state(bpy)
        try:
            result = _call_with(bpy, name, prop, number, **switches)
        except RuntimeError as error:
            assert str(error).startswith("Error: ") and scene_state(bpy) == before, (name, prop.identifier, error)
            outcomes.add("refused")
            continue
        assert result == {'FINISHED'} and _all_finite(bpy), (name, prop.identifier)
        outcomes.add("finished")
    assert outcomes == {"refused", "finished"}
