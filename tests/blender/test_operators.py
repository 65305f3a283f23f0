"""Every operator and option in the bpy wheel, against brute-force oracles in world space."""

import json
import sys

import numpy as np
import pytest

import blender_env
from oracle import closest_on_mesh
from scenes import (add_source, add_target, evaluated_surface, expected_snap, float32_tolerance,
                    edit_with_selection, local_positions, select_only, world_positions)
from scenes import assert_cancelled


def snap(bpy, **options):
    return bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, **options)


@pytest.mark.parametrize("structure, option", [("CovarianceTree", "leaf_size"), ("SphereOctree", "min_count"),
                                               ("BucketGrid", "bucket_size"), ("LinearSearch", None)])
def test_the_leaf_size_reaches_the_structure_built(bpy, scene, structure, option):
    add_target(bpy)
    surface = sys.modules[blender_env.MODULE].addon.scene.surface
    for leaf_size in (3, 0):  # this call's, then the panel's
        bpy.context.scene.closest_surface.leaf_size = 5
        assert bpy.ops.closest_surface.build_tree(target="Target", structure=structure, leaf_size=leaf_size) == {'FINISHED'}
        built = surface.cached_surface("Target").structure
        assert type(built).__name__ == structure
        if option:
            assert built.options[option] == (leaf_size or 5)


def test_the_scene_threads_build_the_same_tree(bpy, scene, monkeypatch):
    add_target(bpy)
    surface = sys.modules[blender_env.MODULE].addon.scene.surface
    core = sys.modules[blender_env.MODULE].core
    asked = []
    build_in_steps = core.CovarianceTree.build_in_steps.__func__

    def recording(cls, vertices, triangles=None, **options):
        asked.append(options.get("workers"))
        return build_in_steps(cls, vertices, triangles, **options)

    monkeypatch.setattr(core.CovarianceTree, "build_in_steps", classmethod(recording))
    bpy.context.scene.closest_surface.threads = 2
    assert bpy.ops.closest_surface.build_tree(target="Target") == {'FINISHED'}
    assert asked == [2]
    built = surface.cached_surface("Target").structure
    one = core.CovarianceTree(built.vertices, built.triangles)  # the same input, one thread
    for field in ("first_child", "child_count", "item_start", "item_count"):
        np.testing.assert_array_equal(getattr(built.tree, field), getattr(one.tree, field))
    points = np.random.default_rng(3).normal(size=(500, 3))
    np.testing.assert_array_equal(built.closest_points(points).distances, one.closest_points(points).distances)


def test_turning_a_matrix_to_a_normal_keeps_it_where_either_direction_is_undefined(bpy):
    from mathutils import Matrix, Vector

    turned = sys.modules[blender_env.MODULE].addon.operators.properties.AlignNormalProperties._turned
    matrix = Matrix.Rotation(0.3, 4, 'X') @ Matrix.Rotation(-1.1, 4, 'Z') @ Matrix.Diagonal((1.0, 2.0, 3.0, 1.0))
    normal = Vector((0.2, -0.5, 0.8)).normalized()
    result = turned(None, matrix, normal)
    # The Z axis along the normal, its length kept, by a rotation (the columns keep their lengths and angles).
    assert (result.col[2].normalized() - normal).length < 1e-6 and abs(result.col[2].length - 3.0) < 1e-5
    gram = lambda m: np.array(m.transposed() @ m)  # noqa: E731
    np.testing.assert_allclose(gram(result), gram(matrix.to_3x3()), atol=1e-5)
    assert turned(None, matrix, (0.0, 0.0, 0.0)) == matrix.to_3x3()  # a normal blended to nothing
    flat = matrix @ Matrix.Diagonal((1.0, 1.0, 0.0, 1.0))  # a flat Z scale: no Z axis to turn
    assert turned(None, flat, normal) == flat.to_3x3()


@pytest.mark.parametrize("scale", [(1.2, 0.7, 0.9), (-1.2, 0.7, 0.9)], ids=["nonuniform", "mirrored"])
def test_snap_with_offset_follows_interpolated_normals(bpy, scene, scale):
    target = add_target(bpy, scale=scale)
    source = add_source(bpy)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, world_positions(source), [target], offset=0.05)
    assert snap(bpy, target="Target", offset=0.05) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    # Offset points lie 0.05 from their own closest point, so at most 0.05 from the
    # surface, and exactly that except in concave places.
    co, tris, _ = evaluated_surface(bpy, target)
    distances = closest_on_mesh(world_positions(source), co, tris)[1]
    assert np.all(distances <= 0.05 + 1e-5)
    assert np.mean(np.abs(distances - 0.05) < 1e-4) > 0.6


def test_snap_max_distance_leaves_far_vertices_and_selects_them(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy, radius=2.0)
    before = world_positions(source)
    expected, distance = expected_snap(bpy, before, [target])
    near = distance <= 0.6
    assert near.any() and not near.all()
    select_only(bpy, source)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    assert snap(bpy, target="Target", use_max_distance=True, max_distance=0.6) == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    after = world_positions(source)
    np.testing.assert_allclose(after[near], expected[near], atol=float32_tolerance(expected))
    np.testing.assert_array_equal(after[~near], before[~near])
    selected = np.array([v.select for v in source.data.vertices])
    np.testing.assert_array_equal(selected, ~near)
    assert "left in place" in bpy.context.scene.closest_surface.last_report


def test_snap_influence_times_vertex_group_weight(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy)
    group = source.vertex_groups.new(name="Cuff")
    members = np.arange(0, len(source.data.vertices), 2)
    weights = np.linspace(0.1, 1.0, len(members))
    for index, weight in zip(members, weights):
        group.add([int(index)], float(weight), 'REPLACE')
    select_only(bpy, source)
    before = world_positions(source)
    closest, _ = expected_snap(bpy, before, [target])
    assert snap(bpy, target="Target", vertex_group="Cuff", influence=0.5) == {'FINISHED'}
    expected = before.copy()
    expected[members] += (0.5 * weights)[:, None] * (closest[members] - before[members])
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


@pytest.mark.parametrize("mirror", [1.0, -1.0], ids=["plain", "mirrored"])
def test_snap_facing_skips_the_back_of_a_thin_shell(bpy, scene, mirror):
    # A thin slab (solidified plane): top faces +z, bottom faces -z. A grid just below the
    # bottom with upward normals must go to the top, not the nearer bottom. Mirroring the
    # slab leaves its shape and the way its faces point in world space as they were.
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    shell = bpy.context.object
    shell.name = "Shell"
    shell.scale = (mirror, 1.0, 1.0)
    solidify = shell.modifiers.new("Solidify", 'SOLIDIFY')
    solidify.thickness = 0.1
    solidify.offset = 1.0  # grows upwards: bottom at z=0, top at z=0.1
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=5, y_subdivisions=5, size=1.0, location=(0, 0, -0.02))
    grid = bpy.context.object
    name = grid.name
    select_only(bpy, grid)
    bpy.ops.ed.undo_push(message="before snap")
    assert snap(bpy, target="Shell", use_facing=True) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(grid)[:, 2], 0.1, atol=1e-6)
    bpy.ops.ed.undo()
    grid = bpy.data.objects[name]
    select_only(bpy, grid)
    assert snap(bpy, target="Shell") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(grid)[:, 2], 0.0, atol=1e-6)


@pytest.mark.parametrize("mode", ['OBJECT', 'EDIT'])
def test_snap_facing_leaves_vertices_in_no_face_unfiltered(bpy, scene, mode):
    # Blender gives a vertex in no face a normal along its position, so the facing test
    # would be arbitrary there: such vertices take the nearest face whichever way it faces.
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.0, 1.0))
    shell = bpy.context.object
    shell.name = "Shell"
    solidify = shell.modifiers.new("Solidify", 'SOLIDIFY')
    solidify.thickness, solidify.offset = 0.1, 1.0  # bottom (facing down) at z=1, top at z=1.1
    # An upward triangle, a loose vertex and a wire edge, all just below the bottom; the
    # loose ones' made-up normals point up too, away from the bottom.
    points = [(0.0, 0.0, 0.98), (0.3, 0.0, 0.98), (0.0, 0.3, 0.98), (0.3, 0.2, 0.95), (-0.4, -0.3, 0.97),
              (-0.2, -0.5, 0.96)]
    mesh = bpy.data.meshes.new("Mixed")
    mesh.from_pydata(points, [(4, 5)], [(0, 1, 2)])
    mixed = bpy.data.objects.new("Mixed", mesh)
    scene.collection.objects.link(mixed)
    select_only(bpy, mixed)
    if mode == 'EDIT':
        bpy.ops.object.mode_set(mode='EDIT')
        bpy.ops.mesh.select_all(action='SELECT')
    assert snap(bpy, target="Shell", use_facing=True) == {'FINISHED'}
    if mode == 'EDIT':
        bpy.ops.object.mode_set(mode='OBJECT')
    expected = np.array(points)
    expected[:, 2] = [1.1, 1.1, 1.1, 1.0, 1.0, 1.0]
    np.testing.assert_allclose(world_positions(mixed), expected, atol=1e-6)
    # Reported, with the count in the result (the command line's --json).
    assert sys.modules[blender_env.MODULE].addon.state.results.last()["facing_unfiltered"] == 3


def test_snap_onto_a_collection_takes_the_closest_over_all(bpy, scene):
    first = add_target(bpy, "Near")
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7, location=(1.8, 0.4, 0.2))
    second = bpy.context.object
    second.name = "Ball"
    group = bpy.data.collections.new("Targets")
    bpy.context.scene.collection.children.link(group)
    group.objects.link(first)
    group.objects.link(second)
    # Disabled in the viewport, Blender does not evaluate it: it is not part of the surface.
    bpy.ops.mesh.primitive_cube_add(size=4.0)
    group.objects.link(bpy.context.object)
    bpy.context.object.hide_viewport = True
    source = add_source(bpy, radius=2.2)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, world_positions(source), [first, second])
    bpy.ops.ed.undo_push(message="before snap")
    assert snap(bpy, target_collection="Targets") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    # The panel's collection setting does the same.
    bpy.ops.ed.undo()
    bpy.context.scene.closest_surface.target_collection = bpy.data.collections["Targets"]
    select_only(bpy, bpy.data.objects["Source"])
    assert snap(bpy) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(bpy.data.objects["Source"]), expected, atol=float32_tolerance(expected))


def test_snap_moves_the_active_shape_key_only(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy)
    basis = source.shape_key_add(name="Basis")
    key = source.shape_key_add(name="Fitted", from_mix=False)
    source.active_shape_key_index = 1
    select_only(bpy, source)
    basis_before = world_positions(source, basis)
    expected, _ = expected_snap(bpy, world_positions(source, key), [target])
    assert snap(bpy, target="Target") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source, key), expected, atol=float32_tolerance(expected))
    np.testing.assert_array_equal(world_positions(source, basis), basis_before)


def test_snap_reports_modifiers_on_the_source(bpy, scene, capfd):
    add_target(bpy)
    source = add_source(bpy)
    source.modifiers.new("Smooth", 'SMOOTH')
    select_only(bpy, source)
    assert snap(bpy, target="Target") == {'FINISHED'}
    # Reports of operators run from Python are printed: the warning names the object.
    assert "Modifiers of Source were not applied; their base vertices moved" in capfd.readouterr().out
    assert "Snapped" in bpy.context.scene.closest_surface.last_report


def test_snap_cursor_lands_on_the_surface(bpy, scene):
    target = add_target(bpy)
    bpy.context.scene.cursor.location = (2.0, 1.5, -0.5)
    expected, _ = expected_snap(bpy, np.array([[2.0, 1.5, -0.5]]), [target], offset=0.1)
    assert bpy.ops.closest_surface.snap_cursor('EXEC_DEFAULT', True, target="Target", offset=0.1) == {'FINISHED'}
    np.testing.assert_allclose(bpy.context.scene.cursor.location[:], expected[0], atol=1e-5)


@pytest.mark.parametrize("mode", ['XYZ', 'QUATERNION', 'AXIS_ANGLE'])
def test_snap_cursor_turned_to_the_normal_in_its_rotation_mode(bpy, scene, mode):
    bpy.ops.mesh.primitive_plane_add(size=20.0, rotation=(0.5, -0.3, 0.2))
    bpy.context.object.name = "Slope"
    normal = np.array(bpy.context.object.matrix_world)[:3, 2]
    cursor = bpy.context.scene.cursor
    cursor.rotation_mode = mode
    cursor.location, cursor.rotation_euler, cursor.rotation_quaternion = (1.0, 2.0, 3.0), (1.0, 0.2, 0.4), (0.8, 0.2, 0.5, 0.1)
    cursor.rotation_axis_angle = (0.7, 0.3, 0.9, 0.1)
    old = np.array(cursor.matrix)[:3, :3]
    assert bpy.ops.closest_surface.snap_cursor(target="Slope", use_align_normal=True) == {'FINISHED'}
    new = np.array(cursor.matrix)[:3, :3]
    np.testing.assert_allclose(new[:, 2], normal, atol=1e-5)
    # The smallest turn: about the axis square to the old Z and the normal.
    axis = np.cross(old[:, 2], normal)
    np.testing.assert_allclose(new @ old.T @ axis, axis, atol=1e-5)
    np.testing.assert_allclose(np.dot(np.array(cursor.location) - np.array(bpy.context.object.location), normal), 0.0,
                               atol=1e-5)


def test_snap_origins_moves_objects_not_meshes(bpy, scene):
    # An empty and its child mesh, both selected: each origin goes to its own closest
    # point, the child's wherever its parent went.
    target = add_target(bpy)
    bpy.ops.object.empty_add(location=(1.0, 2.0, 0.5))
    pivot = bpy.context.object
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(2.5, -1.0, 1.0))
    cube = bpy.context.object
    cube.parent = pivot
    bpy.ops.mesh.primitive_cone_add(radius1=0.1, depth=0.2, location=(-2.0, 0.5, 2.0))
    cone = bpy.context.object
    bpy.context.view_layer.update()
    objects = (pivot, cube, cone)
    origins = np.array([o.matrix_world.translation[:] for o in objects])
    local_before = local_positions(bpy, cube.name)
    expected, _ = expected_snap(bpy, origins, [target])
    select_only(bpy, *objects)
    assert bpy.ops.closest_surface.snap_origins('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
    bpy.context.view_layer.update()
    moved = np.array([o.matrix_world.translation[:] for o in objects])
    np.testing.assert_allclose(moved, expected, atol=1e-5)
    np.testing.assert_array_equal(local_positions(bpy, cube.name), local_before)


def test_snap_origins_aligned_to_the_normal_by_the_smallest_turn(bpy, scene):
    bpy.ops.mesh.primitive_plane_add(size=20.0, location=(0.2, 0.1, -0.3), rotation=(0.5, -0.3, 0.0))
    plane = bpy.context.object
    plane.name = "Slope"
    bpy.context.view_layer.update()
    normal = np.array(plane.matrix_world)[:3, 2]
    normal /= np.linalg.norm(normal)
    objects = []
    for location, rotation in (((1.0, 2.0, 1.5), (0.3, 0.2, 1.0)), ((-2.0, 0.5, 2.0), (2.5, 0.1, -0.4))):
        bpy.ops.mesh.primitive_cone_add(radius1=0.1, depth=0.2, location=location, rotation=rotation)
        bpy.context.object.scale = (1.0, 2.0, 0.5)
        objects.append(bpy.context.object)
    bpy.context.view_layer.update()
    before = [np.array(o.matrix_world) for o in objects]
    select_only(bpy, *objects)
    assert bpy.ops.closest_surface.snap_origins(target="Slope", use_align_normal=True, offset=0.05) == {'FINISHED'}
    bpy.context.view_layer.update()
    for obj, old in zip(objects, before):
        new = np.array(obj.matrix_world)
        np.testing.assert_allclose(np.dot(new[:3, 3] - np.array(plane.location), normal), 0.05, atol=1e-5)
        np.testing.assert_allclose(new[:3, 2] / np.linalg.norm(new[:3, 2]), normal, atol=1e-5)
        # A pure turn of the old axes, about the axis square to the old Z and the normal.
        turn = new[:3, :3] @ np.linalg.inv(old[:3, :3])
        np.testing.assert_allclose(turn @ turn.T, np.eye(3), atol=1e-5)
        axis = np.cross(old[:3, 2], normal)
        np.testing.assert_allclose(turn @ axis, axis, atol=1e-5)
    select_only(bpy, objects[0])
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap_origins(target="Slope", use_align_normal=True,
                                                                       target_element='EDGES'),
                     "Align to Normal needs the target's faces")


def test_measure_statistics_and_attribute_match_the_oracle(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    _, distances = expected_snap(bpy, world_positions(source), [target])
    assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", use_max_distance=True, max_distance=0.5) == {'FINISHED'}
    summary = json.loads(bpy.context.scene.closest_surface.last_measure)
    kept = distances[distances <= 0.5]
    assert summary["count"] == len(kept) and summary["beyond"] == int((distances > 0.5).sum())
    for key, value in (("min", kept.min()), ("max", kept.max()), ("mean", kept.mean()), ("median", np.median(kept)),
                       ("rms", np.sqrt(np.mean(kept ** 2))), ("p95", np.percentile(kept, 95)),
                       ("std", np.sqrt(np.mean((kept - kept.mean()) ** 2)))):
        assert summary[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key
    attribute = source.data.attributes["surface_distance"]
    assert attribute.domain == 'POINT' and attribute.data_type == 'FLOAT'
    stored = np.array([d.value for d in attribute.data])
    np.testing.assert_allclose(stored, distances, rtol=1e-5, atol=1e-6)


def test_measure_in_edit_mode_measures_the_selection(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy)
    chosen = np.arange(0, len(source.data.vertices), 4)
    _, distances = expected_snap(bpy, world_positions(source)[chosen], [target])
    edit_with_selection(bpy, source, chosen)
    assert bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    summary = json.loads(bpy.context.scene.closest_surface.last_measure)
    assert summary["count"] == len(chosen)
    assert summary["max"] == pytest.approx(distances.max(), rel=1e-5)
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored[chosen], distances, rtol=1e-5, atol=1e-6)
    assert np.all(np.isnan(np.delete(stored, chosen)))


def test_build_tree_reports_and_reuses_the_cache(bpy, scene):
    add_target(bpy)
    bpy.context.scene.closest_surface.target = bpy.data.objects["Target"]
    assert bpy.ops.closest_surface.build_tree() == {'FINISHED'}
    report = bpy.context.scene.closest_surface.last_report
    assert "CovarianceTree" in report and "nodes" in report and "built in" in report
    assert bpy.ops.closest_surface.build_tree() == {'FINISHED'}
    assert "up to date" in bpy.context.scene.closest_surface.last_report
    assert bpy.ops.closest_surface.build_tree(structure="BucketGrid") == {'FINISHED'}
    assert "BucketGrid" in bpy.context.scene.closest_surface.last_report


@pytest.mark.parametrize("change", ["mesh", "modifier", "transform"])
def test_cache_follows_changes_to_the_target(bpy, scene, change):
    target = add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    assert bpy.ops.closest_surface.build_tree(target="Target") == {'FINISHED'}
    if change == "mesh":
        for v in target.data.vertices:
            v.co.z += 0.3
        target.data.update()
    elif change == "modifier":
        target.modifiers["Subdivision"].levels = 2
    else:
        target.location.x += 0.4
    bpy.context.view_layer.update()
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    assert snap(bpy, target="Target") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_an_edit_of_a_few_target_vertices_refits_the_cached_tree_and_moving_all_rebuilds(bpy, scene):
    surfaces = sys.modules[blender_env.MODULE].addon.scene.surface
    target = add_target(bpy)
    settings = bpy.context.scene.closest_surface
    assert bpy.ops.closest_surface.build_tree(target="Target") == {'FINISHED'}
    structure = surfaces.cached_surface("Target").structure
    before, before_tris, _ = evaluated_surface(bpy, target)
    for index in range(0, 40, 8):  # five base vertices: the subdivided surface moves near them
        target.data.vertices[index].co.z += 0.3
    target.data.update()
    bpy.context.view_layer.update()
    assert bpy.ops.closest_surface.build_tree(target="Target") == {'FINISHED'}
    assert "refitted in" in settings.last_report
    assert surfaces.cached_surface("Target").structure is structure
    co, tris, _ = evaluated_surface(bpy, target)
    moved = np.any(co != before, axis=1)
    assert 0 < moved.sum() <= surfaces.REFIT_SHARE * len(co)
    assert np.any(tris != before_tris)  # some quads split along their other diagonal now
    # Points around the moved vertices and around the rest, and on the new triangles:
    # the refitted tree answers for the surface as it is now.
    rng = np.random.default_rng(4)
    around = np.concatenate([co[moved], co[~moved][::5]])
    on_new = co[tris[np.any(tris != before_tris, axis=1)]].mean(axis=1)
    points = np.concatenate([around + rng.normal(scale=0.05, size=around.shape), on_new])
    expected_points, expected_distances, _ = closest_on_mesh(points, co, tris)
    found = structure.closest_points(points)
    np.testing.assert_allclose(found.distances, expected_distances, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(found.points, expected_points, atol=1e-9)
    assert bpy.ops.closest_surface.build_tree(target="Target") == {'FINISHED'}
    assert "up to date" in settings.last_report
    for v in target.data.vertices:
        v.co.x += 0.01
    target.data.update()
    bpy.context.view_layer.update()
    assert bpy.ops.closest_surface.build_tree(target="Target") == {'FINISHED'}
    assert "built in" in settings.last_report
    assert surfaces.cached_surface("Target").structure is not structure


def test_trees_of_deleted_and_renamed_targets_are_dropped_at_the_next_build(bpy, scene):
    surfaces = sys.modules[blender_env.MODULE].addon.scene.surface
    for name in ("Gone", "Renamed", "Kept", "Next"):
        add_target(bpy, name)
        assert bpy.ops.closest_surface.build_tree(target=name) == {'FINISHED'}
    bpy.data.objects.remove(bpy.data.objects["Gone"])
    bpy.data.objects["Renamed"].name = "New Name"
    assert bpy.ops.closest_surface.build_tree(target="Kept") == {'FINISHED'}
    assert "up to date" in bpy.context.scene.closest_surface.last_report  # no build: nothing dropped yet
    assert surfaces.cached_surface("Gone") is not None
    next_target = bpy.data.objects["Next"]
    next_target.location.x += 1.0
    bpy.context.view_layer.update()
    assert bpy.ops.closest_surface.build_tree(target="Next") == {'FINISHED'}
    assert "built in" in bpy.context.scene.closest_surface.last_report
    assert surfaces.cached_surface("Gone") is None and surfaces.cached_surface("Renamed") is None
    assert surfaces.cached_surface("Kept") is not None and surfaces.cached_surface("Next") is not None


@pytest.mark.parametrize("structure", ["CovarianceTree", "SphereOctree", "BucketGrid", "SphereSearch", "LinearSearch"])
def test_every_structure_snaps_the_same(bpy, scene, structure):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=1)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    assert snap(bpy, target="Target", structure=structure) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
