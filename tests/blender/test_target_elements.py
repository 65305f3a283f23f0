"""Searching a target's edges or vertices instead of its faces, against brute force."""

import csv
import sys

import numpy as np
import pytest

import blender_env
from oracle import closest_on_triangles
from scenes import (add_source, add_target, evaluated_edges, expected_snap, float32_tolerance, select_only,
                    world_positions)
from scenes import assert_cancelled, expected_on


def point_cloud(bpy, name="Cloud", count=400, seed=3):
    """A mesh of vertices only (a scan's points), transformed."""
    rng = np.random.default_rng(seed)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(rng.normal(size=(count, 3)).tolist(), [], [])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler, obj.scale = (0.2, -0.1, 0.3), (0.3, 0.1, -0.4), (1.2, 0.8, 1.0)
    bpy.context.view_layer.update()
    return obj


@pytest.mark.parametrize("element", ['EDGES', 'POINTS'])
@pytest.mark.parametrize("how", ["operator", "panel"])
def test_snap_onto_edges_or_points(bpy, scene, element, how):
    target = add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    expected, _ = expected_on(bpy, element, world_positions(source), target)
    if how == "panel":
        bpy.context.scene.closest_surface.target_element = element
        options = {}
    else:
        options = {"target_element": element}
    assert bpy.ops.closest_surface.snap(target="Target", **options) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    assert bpy.ops.closest_surface.build_tree(target="Target", **options) == {'FINISHED'}
    co, edges = evaluated_edges(bpy, target)
    count = len(edges) if element == 'EDGES' else len(co)
    assert f"{count} {element.lower()}" in bpy.context.scene.closest_surface.last_report


def test_offset_from_points_keeps_that_distance_towards_where_each_vertex_was(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy, radius=2.0)
    select_only(bpy, source)
    before = world_positions(source)
    nearest, distances = expected_on(bpy, 'POINTS', before, target)
    assert distances.min() > 0.1
    assert bpy.ops.closest_surface.snap(target="Target", target_element='POINTS', offset=0.05) == {'FINISHED'}
    expected = nearest + 0.05 * (before - nearest) / distances[:, None]
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


@pytest.mark.parametrize("element, column", [('EDGES', "edge"), ('POINTS', "vertex")])
def test_exported_rows_name_the_edge_or_vertex_matched(bpy, scene, tmp_path, element, column):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=1)
    select_only(bpy, source)
    assert bpy.ops.closest_surface.measure(target="Target", target_element=element) == {'FINISHED'}
    assert bpy.ops.closest_surface.export_measurement(filepath=str(tmp_path / "rows.csv")) == {'FINISHED'}
    with open(tmp_path / "rows.csv") as f:
        rows = list(csv.DictReader(f))
    matched = np.array([int(r[column]) for r in rows])
    points = world_positions(source)
    _, distances = expected_on(bpy, element, points, target)
    co, edges = evaluated_edges(bpy, target)
    # The edge or vertex of each row lies at the row's distance (any of tied ones will do).
    if element == 'EDGES':
        ends = edges[matched]
        own = np.sqrt(closest_on_triangles(points, co[ends[:, 0]], co[ends[:, 1]], co[ends[:, 1]])[1])
    else:
        own = np.linalg.norm(points - co[matched], axis=1)
    np.testing.assert_allclose(own, distances, rtol=1e-5, atol=1e-6)


def test_measure_a_point_cloud_and_its_errors(bpy, scene):
    cloud = point_cloud(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    for element, message in (('FACES', "'Cloud' has no faces: pick a mesh with faces, or set Target Element to Edges or Points"),
                             ('EDGES', "'Cloud' has no edges: pick a mesh with edges, or set Target Element to Points")):
        assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Cloud", target_element=element), message)
    assert bpy.ops.closest_surface.measure(target="Cloud", target_element='POINTS') == {'FINISHED'}
    _, distances = expected_on(bpy, 'POINTS', world_positions(source), cloud)
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, distances, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("element", ['EDGES', 'POINTS'])
def test_what_needs_faces_is_refused_for_edges_and_points(bpy, scene, element):
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    ops = bpy.ops.closest_surface
    for call, what in (
        (lambda: ops.measure(target="Target", target_element=element, use_signed=True), "A signed distance"),
        (lambda: ops.measure(target="Target", target_element=element, use_hausdorff=True), "The Hausdorff distance"),
        (lambda: ops.snap(target="Target", target_element=element, use_facing=True), "Facing Only"),
        (lambda: ops.align(target="Target", target_element=element), r"Point to Plane \(the default method\)"),
    ):
        assert_cancelled(bpy, call, what + ".* needs the target's faces: set Target Element to Faces")


@pytest.mark.parametrize("element", ['EDGES', 'POINTS'])
def test_an_edit_of_a_few_target_vertices_refits_the_edges_or_points(bpy, scene, element):
    surfaces = sys.modules[blender_env.MODULE].addon.scene.surface
    target = add_target(bpy)
    source = add_source(bpy)
    assert bpy.ops.closest_surface.build_tree(target="Target", target_element=element) == {'FINISHED'}
    structure = surfaces.cached_surface("Target").structure
    for index in range(0, 40, 8):
        target.data.vertices[index].co.z += 0.3
    target.data.update()
    bpy.context.view_layer.update()
    select_only(bpy, source)
    expected, _ = expected_on(bpy, element, world_positions(source), target)
    assert bpy.ops.closest_surface.snap(target="Target", target_element=element) == {'FINISHED'}
    assert surfaces.cached_surface("Target").structure is structure and surfaces.cached_surface("Target").refitted
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_align_a_copy_onto_a_point_cloud_point_to_point(bpy, scene):
    from mathutils import Matrix

    cloud = point_cloud(bpy)
    copy = cloud.copy()
    copy.data = cloud.data.copy()
    copy.name = "Copy"
    bpy.context.scene.collection.objects.link(copy)
    copy.matrix_world = Matrix.Translation((0.05, -0.03, 0.02)) @ Matrix.Rotation(0.05, 4, (0.3, 0.8, 0.5)) @ cloud.matrix_world
    bpy.context.view_layer.update()
    assert bpy.ops.closest_surface.align(target="Cloud", source="Copy", target_element='POINTS',
                                         method='point_to_point') == {'FINISHED'}
    np.testing.assert_allclose(np.array(copy.matrix_world), np.array(cloud.matrix_world), atol=1e-5)


def test_command_line_element(bpy, scene):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    cloud = point_cloud(bpy)
    source = add_source(bpy)
    assert command_line.run(["measure", "--source", "Source", "--target", "Cloud", "--element", "points"]) == 0
    _, distances = expected_on(bpy, 'POINTS', world_positions(source), cloud)
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, distances, rtol=1e-6, atol=1e-7)
    assert command_line.run(["measure", "--source", "Source", "--target", "Cloud"]) == 2  # faces: it has none


@pytest.mark.parametrize("structure", ["CovarianceTree", "SphereOctree", "BucketGrid", "SphereSearch", "LinearSearch"])
@pytest.mark.parametrize("element", ['EDGES', 'POINTS'])
def test_every_structure_searches_edges_and_points(bpy, scene, structure, element):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=1)
    select_only(bpy, source)
    expected, _ = expected_on(bpy, element, world_positions(source), target)
    assert bpy.ops.closest_surface.snap(target="Target", target_element=element, structure=structure) == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_hausdorff_from_a_source_without_faces_names_the_source(bpy, scene):
    add_target(bpy)
    point_cloud(bpy)
    select_only(bpy, bpy.data.objects["Cloud"])
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Target", use_hausdorff=True),
                     r"The source 'Cloud' has no faces: pick a mesh with faces$")


def test_collection_members_without_the_element_are_skipped_and_reported(bpy, scene, capfd):
    near = add_target(bpy, "Near")
    group = bpy.data.collections.new("Targets")
    bpy.context.scene.collection.children.link(group)
    group.objects.link(near)
    for name in ("Ring", "Hoop"):  # edges only
        bpy.ops.mesh.primitive_circle_add(radius=0.3, location=(0.4, 0.0, 0.0))
        bpy.context.object.name = name
        group.objects.link(bpy.context.object)
    source = add_source(bpy)
    select_only(bpy, source)
    expected, _ = expected_snap(bpy, world_positions(source), [near])
    capfd.readouterr()
    assert bpy.ops.closest_surface.snap(target_collection="Targets") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    assert "Skipped 'Ring', 'Hoop': no faces" in capfd.readouterr().out
    assert "onto 'Near' in" in bpy.context.scene.closest_surface.last_report
    group.objects.unlink(near)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target_collection="Targets"),
                     "None of the 2 targets has faces: pick others, or set Target Element")
    # Searching edges, the rings are targets again.
    assert bpy.ops.closest_surface.measure(target_collection="Targets", target_element='EDGES') == {'FINISHED'}
