"""The first vertical slice: snap in real Blender onto a rotated, scaled, parented target
with a modifier, against a brute-force oracle in world space, in one undo step."""

import numpy as np
import pytest

from scenes import (add_cloud, add_curves, add_source, add_target, edit_with_selection, expected_snap, float32_tolerance,
                    local_positions, select_only, source_over_target, undo_redo_check, world_positions)


@pytest.mark.parametrize("make_source", [add_source, add_cloud, add_curves], ids=["mesh", "point cloud", "curves"])
def test_object_mode_snaps_every_vertex_onto_evaluated_world_surface(bpy, scene, make_source):
    target = add_target(bpy)
    source = make_source(bpy)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_several_sources_each_with_its_own_data_are_snapped_in_one_call(bpy, scene):
    target = add_target(bpy)
    sources = [add_source(bpy, name="Source"), add_cloud(bpy, name="Cloud"), add_source(bpy, name="Other")]
    sources[2].location.x += 0.3
    select_only(bpy, *sources)
    expected = [expected_snap(bpy, world_positions(source), [target])[0] for source in sources]
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}
    for source, points in zip(sources, expected):
        np.testing.assert_allclose(world_positions(source), points, atol=float32_tolerance(points))


def test_edit_mode_snaps_only_selected_vertices(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy)
    before = world_positions(source)
    chosen = np.arange(0, len(before), 3)
    expected = before.copy()
    expected[chosen] = expected_snap(bpy, before[chosen], [target])[0]
    edit_with_selection(bpy, source, chosen)
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    after = world_positions(source)
    np.testing.assert_allclose(after, expected, atol=float32_tolerance(expected))
    unchosen = np.setdiff1d(np.arange(len(before)), chosen)
    np.testing.assert_array_equal(after[unchosen], before[unchosen])


@pytest.mark.parametrize("mode", ["OBJECT", "EDIT"])
def test_snap_is_one_undo_step_and_redo_reapplies(bpy, scene, mode):
    source_over_target(bpy, mode)
    # From Python, ('EXEC_DEFAULT', True) asks for the undo step a UI click makes.
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target"),
                    lambda: local_positions(bpy, "Source").tobytes())


def test_selected_objects_onto_surface_moves_each_without_turning_it_until_it_touches(bpy, scene):
    from oracle import closest_on_mesh
    from scenes import evaluated_surface, select_only, world_positions

    bpy.ops.mesh.primitive_plane_add(size=20.0, rotation=(0.3, 0.2, 0.0))
    bpy.context.object.name = "Slope"
    bpy.ops.mesh.primitive_ico_sphere_add(radius=0.5, location=(0.5, 1.0, 3.0), rotation=(0.2, 0.4, 0.0))
    rock = bpy.context.object
    bpy.ops.mesh.primitive_cube_add(size=0.4, location=(-2.0, 0.5, 2.0))
    box = bpy.context.object
    box.parent = rock  # moved with its parent first, then on its own
    bpy.ops.object.empty_add(location=(3.0, -1.0, 1.5))
    marker = bpy.context.object  # no vertices: its origin touches
    bpy.ops.mesh.primitive_cube_add(location=(0.0, 0.0, 80.0))
    far = bpy.context.object
    select_only(bpy, rock, box, marker, far)
    bpy.context.view_layer.update()
    co, tris, _ = evaluated_surface(bpy, bpy.data.objects["Slope"])
    before = {obj.name: np.array(obj.matrix_world) for obj in (rock, box, marker, far)}
    # The rock's own move: from its nearest vertex to that vertex's closest point.
    points = world_positions(rock)
    closest, distances, _ = closest_on_mesh(points, co, tris)
    nearest = int(np.argmin(distances))
    shift = closest[nearest] - points[nearest]
    assert bpy.ops.closest_surface.snap_objects(target="Slope", use_max_distance=True, max_distance=10.0) == {'FINISHED'}
    bpy.context.view_layer.update()
    after = {obj.name: np.array(obj.matrix_world) for obj in (rock, box, marker, far)}
    np.testing.assert_allclose(after[rock.name][:3, 3] - before[rock.name][:3, 3], shift, atol=1e-5)
    for obj in (rock, box, marker):
        np.testing.assert_allclose(after[obj.name][:3, :3], before[obj.name][:3, :3], atol=1e-6)  # not turned
        touching = world_positions(obj) if obj.type == 'MESH' else after[obj.name][None, :3, 3]
        assert closest_on_mesh(touching, co, tris)[1].min() < 1e-5, obj.name
    np.testing.assert_array_equal(after[far.name], before[far.name])  # beyond Max Distance: left
    assert "Moved 3 of 4 objects" in bpy.context.scene.closest_surface.last_report
