"""Point cloud objects as sources: their points are snapped, measured and aligned like a
mesh's vertices, all of them in Object Mode and the selected ones in Point Cloud Edit
Mode, against the brute-force oracle, in one undo step."""

import sys

import numpy as np
import pytest

import blender_env
from oracle import closest_on_mesh
from scenes import (add_cloud, add_curves, add_source, add_target, evaluated_surface, expected_snap, float32_tolerance,
                    local_positions, select_only, undo_redo_check, world_positions)
from scenes import assert_cancelled


def point_values(cloud, name):
    attribute = cloud.data.attributes[name]
    assert attribute.domain == 'POINT'
    return np.array([d.value for d in attribute.data])


def test_snap_by_name_is_one_undo_step_and_redo_reapplies(bpy, scene):
    add_target(bpy)
    add_cloud(bpy)
    select_only(bpy)
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target", source="Cloud"),
                    lambda: local_positions(bpy, "Cloud").tobytes())


def test_snap_beside_a_mesh_source_and_beyond_a_limit(bpy, scene):
    target = add_target(bpy)
    cloud = add_cloud(bpy)
    mesh = add_source(bpy, name="Mesh", location=(0.1, 0.3, -0.2))
    select_only(bpy, cloud, mesh)
    before = {obj.name: (world_positions(obj), local_positions(bpy, obj.name)) for obj in (cloud, mesh)}
    limit = 0.3
    assert bpy.ops.closest_surface.snap(target="Target", use_max_distance=True, max_distance=limit) == {'FINISHED'}
    for obj in (cloud, mesh):
        world, local = before[obj.name]
        expected, distances = expected_snap(bpy, world, [target])
        near = distances <= limit
        assert 0 < near.sum() < len(near)
        np.testing.assert_allclose(world_positions(obj)[near], expected[near], atol=float32_tolerance(expected))
        # The points beyond the limit keep their stored coordinates bit for bit.
        np.testing.assert_array_equal(local_positions(bpy, obj.name)[~near], local[~near])


def test_facing_only_takes_the_nearest_face_for_points_and_says_so(bpy, scene):
    target = add_target(bpy)
    cloud = add_cloud(bpy)
    select_only(bpy, cloud)
    expected, _ = expected_snap(bpy, world_positions(cloud), [target])
    assert bpy.ops.closest_surface.snap(target="Target", use_facing=True) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(cloud), expected, atol=float32_tolerance(expected))
    assert sys.modules[blender_env.MODULE].addon.state.results.last()["facing_unfiltered"] == len(expected)


def test_measure_stores_distances_closest_points_colours_and_the_points_beyond(bpy, scene, capfd):
    target = add_target(bpy)
    cloud = add_cloud(bpy)
    select_only(bpy, cloud)
    points = world_positions(cloud)
    co, tris, _ = evaluated_surface(bpy, target)
    closest, distances, _ = closest_on_mesh(points, co, tris)
    tolerance = float(np.median(distances))
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.measure(
        'EXEC_DEFAULT', True, target="Target", use_store_closest=True, use_heatmap=True, use_select_beyond=True,
        tolerance=tolerance), lambda: sorted(a.name for a in bpy.data.objects["Cloud"].data.attributes))
    cloud = bpy.data.objects["Cloud"]  # undo and redo made new objects
    # Solid shading leaves a point cloud grey whatever its colours: the warning says where they are.
    assert ("Heatmap: Solid shading shows attribute colours on meshes only; the points of 'Cloud' hold theirs in the "
            "attribute 'surface_distance_color'") in capfd.readouterr().out
    np.testing.assert_allclose(point_values(cloud, "surface_distance"), distances, rtol=1e-5, atol=1e-6)
    stored = np.array([d.vector[:] for d in cloud.data.attributes["surface_closest"].data])
    m = np.array(cloud.matrix_world)
    np.testing.assert_allclose(stored @ m[:3, :3].T + m[:3, 3], closest, atol=float32_tolerance(closest))
    np.testing.assert_array_equal(point_values(cloud, ".selection"), distances > tolerance)
    # The colours are the ones a mesh with these vertices gets (the mesh path's own tests check those).
    twin = add_source(bpy, name="Twin", subdivisions=3)
    select_only(bpy, twin)
    np.testing.assert_array_equal(world_positions(twin), points)
    assert bpy.ops.closest_surface.measure(target="Target", use_heatmap=True) == {'FINISHED'}
    assert "Heatmap: Solid shading" not in capfd.readouterr().out  # a mesh shows its colours
    colours = [np.array([d.color[:] for d in obj.data.color_attributes["surface_distance_color"].data])
               for obj in (cloud, twin)]
    assert colours[0].shape == (len(points), 4) and np.ptp(colours[0], axis=0).max() > 0.5
    np.testing.assert_array_equal(*colours)


@pytest.mark.parametrize("make_source, kind", [(add_cloud, "point cloud"), (add_curves, "curves object")],
                         ids=["point cloud", "curves"])
def test_points_have_no_vertex_groups(bpy, scene, make_source, kind):
    add_target(bpy)
    source = make_source(bpy)
    select_only(bpy, source)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target", vertex_group="Group"),
                     f"'{source.name}' is a {kind}, which has no vertex groups: clear Vertex Group")


def test_point_cloud_sources_refuse_what_they_lack(bpy, scene):
    add_target(bpy)
    cloud = add_cloud(bpy)
    twin = bpy.data.objects.new("Twin", cloud.data)
    bpy.context.scene.collection.objects.link(twin)
    select_only(bpy, cloud, twin)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target"),
                     "'Cloud' and 'Twin' share the data 'Cloud', which holds one set of vertices for both")
    select_only(bpy, cloud)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Target", use_hausdorff=True),
                     "The source 'Cloud' has no faces")
    bpy.ops.object.camera_add()
    bpy.context.object.name = "Camera"
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Target", source="Camera"),
                     "The source 'Camera' is a camera, not a mesh, point cloud or curves object: "
                     "pick a mesh, point cloud or curves object")


def test_align_moves_a_point_cloud_scan_onto_its_model(bpy, scene):
    from scenes import scan_scene

    target, scan = scan_scene(bpy)
    moved = np.array(scan.matrix_world)
    bpy.ops.object.convert(target='POINTCLOUD')
    scan = bpy.data.objects["Scan"]
    assert scan.type == 'POINTCLOUD'
    np.testing.assert_array_equal(np.array(scan.matrix_world), moved)
    assert bpy.ops.closest_surface.align('EXEC_DEFAULT', True, target="Model") == {'FINISHED'}
    np.testing.assert_allclose(np.array(scan.matrix_world), np.array(target.matrix_world), atol=1e-5)


def cloud_in_edit_mode(bpy, chosen):
    """The cloud in Point Cloud Edit Mode with exactly the points ``chosen`` selected."""
    cloud = add_cloud(bpy)
    select_only(bpy, cloud)
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.context.mode == 'EDIT_POINTCLOUD'
    bpy.ops.pointcloud.select_all(action='DESELECT')
    flags = np.zeros(len(cloud.data.points), dtype=bool)
    flags[chosen] = True
    for value, flag in zip(cloud.data.attributes[".selection"].data, flags):
        value.value = bool(flag)
    return cloud


def test_edit_mode_snaps_only_the_selected_points_and_selects_those_beyond_the_limit(bpy, scene):
    target = add_target(bpy)
    chosen = np.arange(0, 162, 3)
    cloud = cloud_in_edit_mode(bpy, chosen)
    before, local = world_positions(cloud), local_positions(bpy, "Cloud")
    expected, distances = expected_snap(bpy, before[chosen], [target])
    limit = float(np.median(distances))
    assert bpy.ops.closest_surface.snap(target="Target", use_max_distance=True, max_distance=limit) == {'FINISHED'}
    near = distances <= limit
    after = world_positions(cloud)
    np.testing.assert_allclose(after[chosen[near]], expected[near], atol=float32_tolerance(expected))
    unmoved = np.setdiff1d(np.arange(162), chosen[near])
    np.testing.assert_array_equal(local_positions(bpy, "Cloud")[unmoved], local[unmoved])
    # The chosen points left in place become the selection.
    selection = point_values(cloud, ".selection")
    np.testing.assert_array_equal(np.flatnonzero(selection), chosen[~near])


def test_edit_mode_snap_is_one_undo_step_and_redo_reapplies(bpy, scene):
    add_target(bpy)
    cloud_in_edit_mode(bpy, np.arange(0, 162, 2))
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target"),
                    lambda: local_positions(bpy, "Cloud").tobytes())


def test_edit_mode_measures_the_selected_points(bpy, scene):
    target = add_target(bpy)
    chosen = np.arange(1, 162, 4)
    cloud = cloud_in_edit_mode(bpy, chosen)
    co, tris, _ = evaluated_surface(bpy, target)
    _, distances, _ = closest_on_mesh(world_positions(cloud)[chosen], co, tris)
    assert bpy.ops.closest_surface.measure(target="Target") == {'FINISHED'}
    stored = point_values(cloud, "surface_distance")
    np.testing.assert_allclose(stored[chosen], distances, rtol=1e-5, atol=1e-6)
    assert np.isnan(np.delete(stored, chosen)).all()
