"""The snap operator in real Blender, checked against a brute-force oracle in world space."""

import numpy as np
import pytest

from oracle import closest_on_mesh


def mesh_world(obj):
    co = np.array([v.co[:] for v in obj.data.vertices])
    m = np.array(obj.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def evaluated_triangles(bpy, obj):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    m = np.array(ev.matrix_world)
    co = np.array([v.co[:] for v in mesh.vertices]) @ m[:3, :3].T + m[:3, 3]
    tris = np.array([t.vertices[:] for t in mesh.loop_triangles])
    ev.to_mesh_clear()
    return co, tris


def make_target(bpy):
    bpy.ops.mesh.primitive_monkey_add(location=(0.3, -0.2, 0.1), rotation=(0.4, 0.2, 1.1), scale=(1.2, 0.7, 0.9))
    target = bpy.context.object
    target.name = "Target"
    bpy.ops.object.empty_add(location=(0.5, 0.1, -0.3), rotation=(0.0, 0.3, 0.2), scale=(1.1, 1.1, 1.1))
    parent = bpy.context.object
    target.parent = parent
    subdivision = target.modifiers.new("Subdivision", 'SUBSURF')
    subdivision.levels = 1
    return target


def make_source(bpy, name="Source"):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=1.5, location=(0.4, 0.0, 0.0))
    source = bpy.context.object
    source.name = name
    source.rotation_euler = (0.3, -0.5, 0.2)
    source.scale = (1.0, 1.3, 0.8)
    return source


def select_only(bpy, *objects):
    bpy.ops.object.select_all(action='DESELECT')
    for obj in objects:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]


def test_object_mode_snaps_every_vertex_onto_evaluated_world_surface(bpy, scene):
    target = make_target(bpy)
    source = make_source(bpy)
    select_only(bpy, source)
    bpy.context.view_layer.update()
    before = mesh_world(source)
    vertices, triangles = evaluated_triangles(bpy, target)
    expected = closest_on_mesh(before, vertices, triangles)[0]

    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}

    after = mesh_world(source)
    # Blender stores float32 local coordinates: compare at float32 resolution.
    np.testing.assert_allclose(after, expected, atol=2e-5 * np.abs(expected).max())


def test_edit_mode_snaps_only_selected_vertices(bpy, scene):
    target = make_target(bpy)
    source = make_source(bpy)
    select_only(bpy, source)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='DESELECT')
    bpy.ops.object.mode_set(mode='OBJECT')
    chosen = np.arange(0, len(source.data.vertices), 3)
    for i in chosen:
        source.data.vertices[i].select = True
    bpy.context.view_layer.update()
    before = mesh_world(source)
    vertices, triangles = evaluated_triangles(bpy, target)
    expected = before.copy()
    expected[chosen] = closest_on_mesh(before[chosen], vertices, triangles)[0]
    bpy.ops.object.mode_set(mode='EDIT')

    assert bpy.ops.closest_surface.snap(target="Target") == {'FINISHED'}

    bpy.ops.object.mode_set(mode='OBJECT')
    after = mesh_world(source)
    np.testing.assert_allclose(after, expected, atol=2e-5 * np.abs(expected).max())
    unchosen = np.setdiff1d(np.arange(len(before)), chosen)
    assert np.array_equal(after[unchosen], before[unchosen])


@pytest.mark.parametrize("mode", ["OBJECT", "EDIT"])
def test_snap_is_one_undo_step_and_redo_reapplies(bpy, scene, mode):
    make_target(bpy)
    source = make_source(bpy)
    select_only(bpy, source)
    if mode == "EDIT":
        bpy.ops.object.mode_set(mode='EDIT')
        bpy.ops.mesh.select_all(action='SELECT')
    bpy.ops.ed.undo_push(message="before snap")
    original = positions(bpy, "Source")

    # From Python, ('EXEC_DEFAULT', True) asks for the undo step a UI click makes.
    assert bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target") == {'FINISHED'}
    snapped = positions(bpy, "Source")
    assert not np.array_equal(snapped, original)
    bpy.ops.ed.undo()
    assert np.array_equal(positions(bpy, "Source"), original)
    bpy.ops.ed.redo()
    assert np.array_equal(positions(bpy, "Source"), snapped)


def positions(bpy, name):
    obj = bpy.data.objects[name]
    if obj.mode == 'EDIT':
        obj.update_from_editmode()
    return np.array([v.co[:] for v in obj.data.vertices])
