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
