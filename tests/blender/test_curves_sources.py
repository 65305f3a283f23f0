"""Curves objects (hair and other new-style curves) as sources: their control points
are snapped and measured like a point cloud's, in Object Mode and in Curves Edit Mode by
point or by whole curves, Bezier handles moving with their points, in one undo step."""

import numpy as np
import pytest

from oracle import closest_on_mesh
from scenes import (CURVE_SIZES, add_curves, add_target, evaluated_surface, expected_snap, float32_tolerance,
                    select_only, undo_redo_check, world_positions)
from scenes import assert_cancelled

def local_points(obj, name="position"):
    """Per-element access, independent of the add-on's bulk reads (the positions through
    the points themselves, the handles through their attributes)."""
    if name == "position":
        return np.array([p.position[:] for p in obj.data.points])
    return np.array([d.vector[:] for d in obj.data.attributes[name].data])


def curve_of_point():
    return np.repeat(np.arange(len(CURVE_SIZES)), CURVE_SIZES)


def edit_with_selection(bpy, obj, domain, chosen):
    """Curves Edit Mode with exactly the points (or curves) ``chosen`` selected."""
    select_only(bpy, obj)
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.context.mode == 'EDIT_CURVES'
    bpy.ops.curves.set_selection_domain(domain=domain)
    bpy.ops.curves.select_all(action='DESELECT')
    selection = obj.data.attributes[".selection"]
    assert selection.domain == domain
    for index, value in enumerate(selection.data):
        value.value = index in set(chosen)


@pytest.mark.parametrize("domain", ["POINT", "CURVE"])
def test_edit_mode_snaps_the_selected_points_or_curves_and_selects_what_stayed(bpy, scene, domain):
    target = add_target(bpy)
    hair = add_curves(bpy)
    chosen = [1, 3] if domain == "CURVE" else list(range(0, sum(CURVE_SIZES), 3))
    edit_with_selection(bpy, hair, domain, chosen)
    points = np.flatnonzero(np.isin(curve_of_point(), chosen)) if domain == "CURVE" else np.array(chosen)
    before, local = world_positions(hair), local_points(hair)
    expected, distances = expected_snap(bpy, before[points], [target])
    limit = float(np.median(distances))
    assert bpy.ops.closest_surface.snap(target="Target", use_max_distance=True, max_distance=limit) == {'FINISHED'}
    near = distances <= limit
    np.testing.assert_allclose(world_positions(hair)[points[near]], expected[near], atol=float32_tolerance(expected))
    unmoved = np.setdiff1d(np.arange(sum(CURVE_SIZES)), points[near])
    np.testing.assert_array_equal(local_points(hair)[unmoved], local[unmoved])
    selection = np.array([d.value for d in hair.data.attributes[".selection"].data])
    stayed = points[~near]
    if domain == "CURVE":  # the curves holding a point left in place
        np.testing.assert_array_equal(np.flatnonzero(selection), np.unique(curve_of_point()[stayed]))
    else:
        np.testing.assert_array_equal(np.flatnonzero(selection), stayed)


def test_edit_mode_snap_is_one_undo_step_and_redo_reapplies(bpy, scene):
    add_target(bpy)
    hair = add_curves(bpy)
    edit_with_selection(bpy, hair, "POINT", list(range(0, sum(CURVE_SIZES), 2)))
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target"),
                    lambda: local_points(bpy.data.objects["Hair"]).tobytes())


def test_bezier_handles_move_with_their_points(bpy, scene):
    add_target(bpy)
    hair = add_curves(bpy, bezier=True)
    select_only(bpy, hair)
    offsets = {side: local_points(hair, side) - local_points(hair) for side in ("handle_left", "handle_right")}
    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}
    for side, offset in offsets.items():
        np.testing.assert_allclose(local_points(hair, side) - local_points(hair), offset, atol=1e-6)


def test_measure_stores_point_distances(bpy, scene):
    target = add_target(bpy)
    hair = add_curves(bpy)
    select_only(bpy, hair)
    co, tris, _ = evaluated_surface(bpy, target)
    _, distances, _ = closest_on_mesh(world_positions(hair), co, tris)
    assert bpy.ops.closest_surface.measure(target="Target", use_heatmap=True) == {'FINISHED'}
    stored = np.array([d.value for d in hair.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, distances, rtol=1e-5, atol=1e-6)
    assert len(hair.data.color_attributes["surface_distance_color"].data) == sum(CURVE_SIZES)


def test_curves_are_not_aligned(bpy, scene):
    add_target(bpy)
    select_only(bpy, add_curves(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.align(target="Target", source="Hair"),
                     "The source 'Hair' is a curves object, not a mesh or point cloud: pick a mesh or point cloud")
