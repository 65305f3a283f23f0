"""Targets that make instances (Geometry Nodes here): their instances are part of the surface."""

import numpy as np
import pytest

from oracle import closest_on_mesh
from scenes import add_source, evaluated_with_instances, float32_tolerance, scatter, select_only, world_positions
from scenes import assert_cancelled


def test_snap_onto_the_instances_too(bpy, scene):
    target = scatter(bpy)
    co, tris, matrices = evaluated_with_instances(bpy, target)
    assert len(matrices) == 16 and len(tris) == 18 + 16 * 12
    source = add_source(bpy, subdivisions=2, radius=1.8)
    select_only(bpy, source)
    expected, distances, _ = closest_on_mesh(world_positions(source), co, tris)
    assert bpy.ops.closest_surface.snap(target="Scatter") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))
    assert bpy.ops.closest_surface.build_tree(target="Scatter") == {'FINISHED'}
    assert f"{len(tris)} triangles" in bpy.context.scene.closest_surface.last_report


def test_signs_and_offsets_on_turned_mirrored_instances(bpy, scene):
    # Cubes only (no open grid): inside any cube is inside the surface.
    target = scatter(bpy, keep_base=False)
    co, tris, matrices = evaluated_with_instances(bpy, target)
    rng = np.random.default_rng(5)
    centres = np.array([m[:3, 3] for m in matrices])
    points = np.repeat(centres, 20, axis=0) + rng.normal(scale=0.25, size=(20 * len(centres), 3))
    local = [np.einsum("ij,kj->ki", np.linalg.inv(m[:3, :3]), points - m[:3, 3]) for m in matrices]
    inside = np.any([np.all(np.abs(p) < 0.25, axis=1) for p in local], axis=0)
    clear = np.all([np.abs(np.abs(p).max(axis=1) - 0.25) > 1e-3 for p in local], axis=0)
    assert inside[clear].any() and not inside[clear].all()
    mesh = bpy.data.meshes.new("Probe")
    mesh.from_pydata(points.tolist(), [], [])
    probe = bpy.data.objects.new("Probe", mesh)
    bpy.context.scene.collection.objects.link(probe)
    select_only(bpy, probe)
    assert bpy.ops.closest_surface.measure(target="Scatter", use_signed=True) == {'FINISHED'}
    stored = np.array([d.value for d in probe.data.attributes["surface_distance"].data])
    np.testing.assert_array_equal((stored < 0)[clear], inside[clear])
    np.testing.assert_allclose(np.abs(stored), closest_on_mesh(points, co, tris)[1], rtol=1e-5, atol=1e-6)
    # An offset follows each instance's own (flat-shaded) face normal, out of its cube.
    outside = clear & ~inside
    assert bpy.ops.closest_surface.snap(target="Scatter", offset=0.05) == {'FINISHED'}
    moved = world_positions(probe)
    distances = closest_on_mesh(moved[outside], co, tris)[1]
    assert np.mean(np.abs(distances - 0.05) < 1e-4) > 0.6 and np.all(distances <= 0.05 + 1e-5)


def test_offsets_from_instances_scaled_up_enormously(bpy, scene):
    # Cubes of 1e-6 scaled by 1e20: their normals' transform has entries of 1e40, beyond
    # float32, but a unit normal is still a unit normal.
    target = scatter(bpy, keep_base=False, scale=(1e20, -1e20, 1e20), size=1e-6)
    co, tris, matrices = evaluated_with_instances(bpy, target)
    centre = matrices[0][:3, 3]
    mesh = bpy.data.meshes.new("Probe")
    mesh.from_pydata((centre + [[3e14, 1e13, 2e13], [-1e13, 4e14, 0.0]]).tolist(), [], [])
    probe = bpy.data.objects.new("Probe", mesh)
    bpy.context.scene.collection.objects.link(probe)
    select_only(bpy, probe)
    assert bpy.ops.closest_surface.snap(target="Scatter", offset=1e12) == {'FINISHED'}
    distances = closest_on_mesh(world_positions(probe), co, tris)[1]
    np.testing.assert_allclose(distances, 1e12, rtol=1e-3)


def test_instances_scaled_to_nothing_have_no_faces_but_have_points(bpy, scene):
    target = scatter(bpy, keep_base=False, scale=(0.0, 0.0, 0.0))
    select_only(bpy, add_source(bpy))
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Scatter"), "'Scatter' has no faces")
    assert bpy.ops.closest_surface.measure(target="Scatter", target_element='POINTS') == {'FINISHED'}
    centres = np.array([m[:3, 3] for m in evaluated_with_instances(bpy, target)[2]])
    source = bpy.data.objects["Source"]
    nearest = np.linalg.norm(world_positions(source)[:, None] - centres[None], axis=2).min(axis=1)
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(stored, nearest, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("show_instancer", [False, True])
@pytest.mark.parametrize("kind", ["vertices", "particles"])
def test_instancing_searches_the_instancer_only_where_it_is_shown(bpy, scene, kind, show_instancer):
    bpy.ops.mesh.primitive_plane_add(size=3.0, rotation=(0.3, 0.1, 0.0))
    plane = bpy.context.object
    plane.name = "Instancer"
    bpy.ops.mesh.primitive_cube_add(size=0.5)
    cube = bpy.context.object
    if kind == "vertices":
        cube.parent = plane
        plane.instance_type = 'VERTS'
    else:  # hair particles shown as the cube
        plane.modifiers.new("Particles", 'PARTICLE_SYSTEM')
        settings = plane.particle_systems[0].settings
        settings.type, settings.count, settings.render_type, settings.instance_object = 'HAIR', 7, 'OBJECT', cube
    plane.show_instancer_for_viewport = show_instancer
    bpy.context.view_layer.update()
    co, tris, matrices = evaluated_with_instances(bpy, plane, own=show_instancer)
    assert len(matrices) == (4 if kind == "vertices" else 7)
    source = add_source(bpy, radius=1.0)
    select_only(bpy, source)
    expected, _, _ = closest_on_mesh(world_positions(source), co, tris)
    assert bpy.ops.closest_surface.snap(target="Instancer") == {'FINISHED'}
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_a_hidden_instancer_without_instances_has_nothing_to_search(bpy, scene):
    bpy.ops.mesh.primitive_plane_add(size=3.0)
    plane = bpy.context.object
    plane.name = "Instancer"
    plane.instance_type = 'VERTS'  # but nothing parented to instance
    plane.show_instancer_for_viewport = False
    select_only(bpy, add_source(bpy))
    for element, what in (('FACES', "faces"), ('EDGES', "edges"), ('POINTS', "vertices")):
        assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Instancer", target_element=element),
                         f"The target 'Instancer' has no {what}")
