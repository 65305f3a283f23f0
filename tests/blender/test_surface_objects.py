"""Targets that are not meshes (curves, surfaces, texts, metaballs): searched as the mesh
Blender makes of them, as its BVHTree.FromObject does."""

import numpy as np
import pytest

from oracle import closest_on_mesh
from scenes import add_source, evaluated_surface, float32_tolerance, geometry_nodes, select_only, world_positions
from scenes import assert_cancelled
from scenes import expected_on


def _text(bpy):
    bpy.ops.object.text_add(location=(-0.6, -0.2, 0.1), rotation=(0.4, 0.1, 0.3))
    text = bpy.context.object
    text.data.body, text.data.extrude = "Cs", 0.15
    return text


def _bevelled_curve(bpy):
    bpy.ops.curve.primitive_bezier_circle_add(radius=0.8, location=(0.1, 0.2, 0.0), rotation=(0.5, 0.0, 0.2))
    curve = bpy.context.object
    curve.data.bevel_depth = 0.2
    return curve


def _nurbs_sphere(bpy):
    bpy.ops.surface.primitive_nurbs_surface_sphere_add(radius=0.9, location=(0.2, 0.0, 0.1))
    surface = bpy.context.object
    surface.scale = (1.3, 0.7, 1.0)
    return surface


def _metaballs(bpy):
    bpy.ops.object.metaball_add(radius=1.0, location=(0.1, 0.0, 0.0))
    metaball = bpy.context.object
    element = metaball.data.elements.new()
    element.co, element.radius = (0.9, 0.3, 0.0), 0.7
    return metaball


MAKERS = {"text": _text, "bevelled curve": _bevelled_curve, "NURBS surface": _nurbs_sphere, "metaballs": _metaballs}


def _probe(bpy, points):
    mesh = bpy.data.meshes.new("Probe")
    mesh.from_pydata(np.asarray(points).tolist(), [], [])
    probe = bpy.data.objects.new("Probe", mesh)
    bpy.context.scene.collection.objects.link(probe)
    select_only(bpy, probe)
    return probe


def _stored(obj):
    return np.array([d.value for d in obj.data.attributes["surface_distance"].data])


@pytest.mark.parametrize("kind", list(MAKERS))
def test_snap_and_measure_onto_the_mesh_blender_makes(bpy, scene, kind):
    target = MAKERS[kind](bpy)
    target.name = "Shape"
    bpy.context.view_layer.update()
    co, tris, _ = evaluated_surface(bpy, target)
    assert len(tris) > 50
    source = add_source(bpy, subdivisions=2, radius=1.6, location=(0.0, 0.0, 0.0))
    select_only(bpy, source)
    expected, distances, _ = closest_on_mesh(world_positions(source), co, tris)
    assert bpy.ops.closest_surface.build_tree(target="Shape") == {'FINISHED'}
    # Its mesh once: the depsgraph also yields it as an instance of the object's own.
    assert f"{len(tris)} triangles" in bpy.context.scene.closest_surface.last_report
    assert bpy.ops.closest_surface.measure(target="Shape") == {'FINISHED'}
    np.testing.assert_allclose(_stored(source), distances, rtol=1e-5, atol=1e-6)
    assert bpy.ops.closest_surface.snap(target="Shape") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_signed_distances_inside_and_outside_a_closed_surface(bpy, scene):
    target = _nurbs_sphere(bpy)
    target.name = "Shape"
    centre = np.array(target.location)
    points = centre + np.array([[0.0, 0.0, 0.0], [0.3, 0.1, -0.2], [2.0, 0.0, 0.0], [0.0, 0.0, 1.5]])
    probe = _probe(bpy, points)
    assert bpy.ops.closest_surface.measure(target="Shape", use_signed=True) == {'FINISHED'}
    co, tris, _ = evaluated_surface(bpy, target)
    stored = _stored(probe)
    np.testing.assert_array_equal(stored < 0, [True, True, False, False])
    np.testing.assert_allclose(np.abs(stored), closest_on_mesh(points, co, tris)[1], rtol=1e-5, atol=1e-6)


def test_a_curve_without_bevel_is_its_wire(bpy, scene):
    bpy.ops.curve.primitive_bezier_circle_add(radius=1.2, rotation=(0.3, 0.2, 0.0))
    curve = bpy.context.object
    curve.name = "Wire"
    source = add_source(bpy, radius=1.6)
    select_only(bpy, source)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Wire"),
                     "The target 'Wire' has no faces: .*set Target Element to Edges or Points")
    assert bpy.ops.closest_surface.measure(target="Wire", target_element='EDGES') == {'FINISHED'}
    distances = expected_on(bpy, 'EDGES', world_positions(source), curve)[1]
    np.testing.assert_allclose(_stored(source), distances, rtol=1e-5, atol=1e-6)


def test_geometry_nodes_on_a_curve_and_curves_as_instances(bpy, scene):
    curve = _bevelled_curve(bpy)
    curve.name = "Ring"
    co, tris, _ = evaluated_surface(bpy, curve)
    triangles = len(tris)
    links, given, result, join, on_points, cube = geometry_nodes(
        bpy, curve, "Pass", "GeometryNodeJoinGeometry", "GeometryNodeInstanceOnPoints", "GeometryNodeMeshCube")
    links.new(given.outputs[0], result.inputs[0])
    assert bpy.ops.closest_surface.build_tree(target="Ring") == {'FINISHED'}
    assert f"{triangles} triangles" in bpy.context.scene.closest_surface.last_report
    # Geometry Nodes get the bevelled mesh: a cube on each of its vertices.
    cube.inputs["Size"].default_value = (0.1, 0.1, 0.1)
    links.new(given.outputs[0], on_points.inputs["Points"])
    links.new(cube.outputs["Mesh"], on_points.inputs["Instance"])
    links.new(on_points.outputs["Instances"], join.inputs[0])
    links.new(given.outputs[0], join.inputs[0])
    links.new(join.outputs[0], result.inputs[0])
    cubes = len(co)
    assert bpy.ops.closest_surface.build_tree(target="Ring") == {'FINISHED'}
    assert f"{triangles + 12 * cubes} triangles" in bpy.context.scene.closest_surface.last_report
    links.new(given.outputs[0], result.inputs[0])
    # The ring on each of a plane's four corners (the plane itself not shown).
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    plane = bpy.context.object
    plane.name = "Instancer"
    curve.parent, plane.instance_type, plane.show_instancer_for_viewport = plane, 'VERTS', False
    assert bpy.ops.closest_surface.build_tree(target="Instancer") == {'FINISHED'}
    assert f"{4 * triangles} triangles" in bpy.context.scene.closest_surface.last_report


def test_a_collection_of_a_text_and_a_mesh(bpy, scene):
    text = _text(bpy)
    bpy.ops.mesh.primitive_ico_sphere_add(radius=0.5, location=(2.5, 0.0, 0.0))
    ball = bpy.context.object
    group = bpy.data.collections.new("Targets")
    scene.collection.children.link(group)
    for obj in (text, ball):
        group.objects.link(obj)
    points = np.random.default_rng(3).uniform([-2, -2, -2], [4, 2, 2], size=(60, 3))
    probe = _probe(bpy, points)
    assert bpy.ops.closest_surface.measure(target_collection="Targets") == {'FINISHED'}
    surfaces = [evaluated_surface(bpy, obj) for obj in (text, ball)]
    co = np.concatenate([s[0] for s in surfaces])
    tris = np.concatenate([surfaces[0][1], surfaces[1][1] + len(surfaces[0][0])])
    np.testing.assert_allclose(_stored(probe), closest_on_mesh(points, co, tris)[1], rtol=1e-5, atol=1e-6)


def test_objects_without_a_surface_are_refused(bpy, scene):
    bpy.ops.object.camera_add()
    bpy.context.object.name = "Camera"
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.snap(target="Camera"),
                     "The target 'Camera' is a camera, which has nothing to search: "
                     "pick a mesh, curve, surface, text, metaball or point cloud object")


def _point_cloud(bpy):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=0.9, location=(0.2, -0.1, 0.3), rotation=(0.3, 0.5, 0.1))
    cloud = bpy.context.object
    cloud.scale = (1.2, 0.7, 1.0)
    bpy.ops.object.convert(target='POINTCLOUD')
    cloud = bpy.context.object
    cloud.name = "Cloud"
    assert cloud.type == 'POINTCLOUD'
    return cloud


def _nearest(points, candidates):
    return np.linalg.norm(points[:, None] - candidates[None], axis=2).min(axis=1)


def test_a_point_cloud_is_searched_as_points(bpy, scene):
    cloud = _point_cloud(bpy)
    m = np.array(cloud.matrix_world)
    positions = np.array([p.co[:] for p in cloud.data.points]) @ m[:3, :3].T + m[:3, 3]
    source = add_source(bpy, radius=1.4)
    select_only(bpy, source)
    for element in ('FACES', 'EDGES'):
        what = element.lower()
        assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Cloud", target_element=element),
                         f"The target 'Cloud' has no {what}: pick a mesh with {what}, or set Target Element to Points$")
    assert bpy.ops.closest_surface.measure(target="Cloud", target_element='POINTS') == {'FINISHED'}
    np.testing.assert_allclose(_stored(source), _nearest(world_positions(source), positions), rtol=1e-5, atol=1e-6)


def test_points_distributed_by_geometry_nodes(bpy, scene):
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.1, 0.2, 0.0), rotation=(0.2, 0.0, 0.3))
    plane = bpy.context.object
    plane.name = "Field"
    links, given, result, scatter, join = geometry_nodes(
        bpy, plane, "Scatter", "GeometryNodeDistributePointsOnFaces", "GeometryNodeJoinGeometry")
    scatter.inputs["Density"].default_value = 30.0
    links.new(given.outputs[0], scatter.inputs["Mesh"])
    links.new(scatter.outputs["Points"], join.inputs[0])
    links.new(given.outputs[0], join.inputs[0])
    links.new(join.outputs[0], result.inputs[0])
    bpy.context.view_layer.update()
    # The distributed points, read point by point from the depsgraph's point cloud instance.
    dots = []
    for inst in bpy.context.evaluated_depsgraph_get().object_instances:
        if inst.is_instance and inst.object.type == 'POINTCLOUD' and inst.parent.original == plane:
            m = np.array(inst.matrix_world)
            dots.append(np.array([p.co[:] for p in inst.object.data.points]) @ m[:3, :3].T + m[:3, 3])
    dots = np.concatenate(dots)
    assert len(dots) > 50
    corners, tris, _ = evaluated_surface(bpy, plane)
    points = np.random.default_rng(6).uniform(-1.5, 1.5, size=(80, 3))
    probe = _probe(bpy, points)
    assert bpy.ops.closest_surface.measure(target="Field", target_element='POINTS') == {'FINISHED'}
    np.testing.assert_allclose(_stored(probe), _nearest(points, np.concatenate([corners, dots])), rtol=1e-5, atol=1e-6)
    # Faces are the plane's alone.
    assert bpy.ops.closest_surface.measure(target="Field") == {'FINISHED'}
    np.testing.assert_allclose(_stored(probe), closest_on_mesh(points, corners, tris)[1], rtol=1e-5, atol=1e-6)
