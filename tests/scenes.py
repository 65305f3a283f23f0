"""Scene builders and Blender-side oracles shared by the Blender tests.

Geometry is read with plain per-element Python access (not the add-on's bulk paths),
and world space is applied here independently of the add-on.
"""

import sys

import numpy as np
import pytest

import blender_env

from oracle import closest_on_mesh


def addon():
    """The add-on's package, as the tests enabled it from this source tree."""
    return sys.modules[blender_env.MODULE].addon


def world_positions(obj, key=None):
    """World-space positions of a mesh's vertices (or of a shape key's points, or of a
    point cloud's or curves object's points)."""
    if obj.type == 'CURVES':
        co = np.array([p.position[:] for p in obj.data.points], dtype=np.float64)
    else:
        data = key.data if key is not None else obj.data.points if obj.type == 'POINTCLOUD' else obj.data.vertices
        co = np.array([v.co[:] for v in data], dtype=np.float64)
    m = np.array(obj.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def evaluated_surface(bpy, obj):
    """World-space vertices, triangles and corner normals of the evaluated mesh."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    m = np.array(ev.matrix_world)
    co = np.array([v.co[:] for v in mesh.vertices]) @ m[:3, :3].T + m[:3, 3]
    tris = np.array([t.vertices[:] for t in mesh.loop_triangles])
    normal_matrix = np.linalg.inv(m[:3, :3]).T
    split = np.array([[n[:] for n in t.split_normals] for t in mesh.loop_triangles]) @ normal_matrix.T
    split /= np.linalg.norm(split, axis=2, keepdims=True)
    ev.to_mesh_clear()
    return co, tris, split


def evaluated_edges(bpy, obj):
    """World-space vertices and edges (k, 2) of the evaluated mesh."""
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    m = np.array(ev.matrix_world)
    co = np.array([v.co[:] for v in mesh.vertices]).reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    edges = np.array([e.vertices[:] for e in mesh.edges], dtype=np.int64).reshape(-1, 2)
    ev.to_mesh_clear()
    return co, edges


def geometry_nodes(bpy, obj, name, *kinds):
    """A Geometry Nodes modifier on ``obj`` with a new node group (geometry in, geometry
    out, nothing linked); returns the group's links, its input and output nodes and new
    nodes of ``kinds``."""
    tree = bpy.data.node_groups.new(name, 'GeometryNodeTree')
    tree.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    tree.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    obj.modifiers.new(name, 'NODES').node_group = tree
    return (tree.links, *(tree.nodes.new(kind) for kind in ("NodeGroupInput", "NodeGroupOutput", *kinds)))


def scatter(bpy, name="Scatter", keep_base=True, scale=(1.2, -0.8, 1.0), size=0.5):
    """A grid whose Geometry Nodes put a turned, scaled (by default mirrored) cube of
    ``size`` on every vertex, joined with the grid itself unless ``keep_base`` is False."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=3, y_subdivisions=3, size=3.0, location=(0.2, -0.1, 0.3))
    base = bpy.context.object
    base.name = name
    base.rotation_euler = (0.2, 0.1, 0.3)
    links, given, result, instance, cube, join = geometry_nodes(
        bpy, base, name, "GeometryNodeInstanceOnPoints", "GeometryNodeMeshCube", "GeometryNodeJoinGeometry")
    cube.inputs["Size"].default_value = (size, size, size)
    instance.inputs["Rotation"].default_value = (0.3, 0.2, 0.5)
    instance.inputs["Scale"].default_value = scale
    links.new(given.outputs[0], instance.inputs["Points"])
    links.new(cube.outputs["Mesh"], instance.inputs["Instance"])
    if keep_base:
        links.new(instance.outputs["Instances"], join.inputs[0])
        links.new(given.outputs[0], join.inputs[0])
        links.new(join.outputs[0], result.inputs[0])
    else:
        links.new(instance.outputs["Instances"], result.inputs[0])
    bpy.ops.object.select_all(action='DESELECT')
    bpy.context.view_layer.update()
    return base


def evaluated_with_instances(bpy, obj, own=True):
    """World-space vertices, triangles and instance matrices of the object's mesh
    instances and (with ``own``) of its evaluated mesh, read element by element."""
    dg = bpy.context.evaluated_depsgraph_get()
    parts, matrices = [], []
    for inst in dg.object_instances:
        itself = own and not inst.is_instance and inst.object.original == obj
        if itself or (inst.is_instance and inst.parent is not None and inst.parent.original == obj):
            mesh, m = inst.object.data, np.array(inst.matrix_world)
            co = np.array([v.co[:] for v in mesh.vertices]).reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
            tris = np.array([t.vertices[:] for t in mesh.loop_triangles], dtype=np.int64).reshape(-1, 3)
            parts.append((co, tris))
            if inst.is_instance:
                matrices.append(m)
    offsets = np.cumsum([0] + [len(co) for co, _ in parts[:-1]])
    co = np.concatenate([co for co, _ in parts])
    tris = np.concatenate([t + o for (_, t), o in zip(parts, offsets)])
    return co, tris, matrices


def expected_snap(bpy, points, targets, offset=0.0):
    """Closest point over the targets (plus offset along the interpolated normal)."""
    best_d = np.full(len(points), np.inf)
    best_p = np.full((len(points), 3), np.nan)
    for target in targets:
        co, tris, split = evaluated_surface(bpy, target)
        p, d, i = closest_on_mesh(points, co, tris)
        if offset:
            w = barycentric(p, co[tris[i]])
            n = np.einsum("kc,kcj->kj", w, split[i])
            p = p + offset * n / np.linalg.norm(n, axis=1, keepdims=True)
        better = d < best_d
        best_d[better], best_p[better] = d[better], p[better]
    return best_p, best_d


def barycentric(p, corners):
    """Barycentric weights of points p in triangles corners (k, 3, 3), by least squares."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    m = np.stack([b - a, c - a], axis=2)  # (k, 3, 2)
    st = np.array([np.linalg.lstsq(m[k], p[k] - a[k], rcond=None)[0] for k in range(len(p))]).reshape(-1, 2)
    return np.stack([1 - st[:, 0] - st[:, 1], st[:, 0], st[:, 1]], axis=1)


def add_target(bpy, name="Target", scale=(1.2, 0.7, 0.9)):
    """Suzanne, rotated, non-uniformly scaled, parented, with a Subdivision modifier."""
    bpy.ops.mesh.primitive_monkey_add(location=(0.3, -0.2, 0.1), rotation=(0.4, 0.2, 1.1), scale=scale)
    target = bpy.context.object
    target.name = name
    # Smooth shading: the interpolated normal is continuous across edges, so offsets do
    # not depend on which of two equally close triangles a search returns.
    bpy.ops.object.shade_smooth()
    bpy.ops.object.empty_add(location=(0.5, 0.1, -0.3), rotation=(0.0, 0.3, 0.2), scale=(1.1, 1.1, 1.1))
    target.parent = bpy.context.object
    target.modifiers.new("Subdivision", 'SUBSURF').levels = 1
    bpy.ops.object.select_all(action='DESELECT')
    return target


def add_source(bpy, name="Source", subdivisions=2, radius=1.5, location=(0.4, 0.0, 0.0)):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=subdivisions, radius=radius, location=location)
    source = bpy.context.object
    source.name = name
    source.rotation_euler = (0.3, -0.5, 0.2)
    source.scale = (1.0, 1.3, 0.8)
    bpy.context.view_layer.update()
    return source


def add_cloud(bpy, name="Cloud"):
    """The source sphere of :func:`add_source` (162 vertices) converted to a point cloud."""
    add_source(bpy, name=name, subdivisions=3)
    bpy.ops.object.convert(target='POINTCLOUD')
    cloud = bpy.context.object
    assert cloud.type == 'POINTCLOUD' and len(cloud.data.points) == 162
    return cloud


# Points per curve of :func:`add_curves`.
CURVE_SIZES = [5, 3, 7, 4, 6]


def add_curves(bpy, name="Hair", bezier=False):
    """Curves (hair data) wandering around the target, under a rotated, scaled transform;
    ``bezier`` makes them Bezier curves with free handles off their points."""
    curves = bpy.data.hair_curves.new(name)
    curves.add_curves(CURVE_SIZES)
    rng = np.random.default_rng(7)
    points = rng.uniform(-1.4, 1.4, (sum(CURVE_SIZES), 3)).astype(np.float32)
    curves.attributes["position"].data.foreach_set("vector", points.ravel())
    if bezier:
        curves.set_types(type='BEZIER')
        for side, shift in (("handle_left", -0.05), ("handle_right", 0.07)):
            curves.attributes.new(side, 'FLOAT_VECTOR', 'POINT').data.foreach_set("vector", (points + shift).ravel())
    obj = bpy.data.objects.new(name, curves)
    bpy.context.scene.collection.objects.link(obj)
    obj.rotation_euler = (0.2, -0.4, 0.3)
    obj.scale = (1.1, 0.9, 1.2)
    bpy.context.view_layer.update()
    return obj


def select_only(bpy, *objects):
    bpy.ops.object.select_all(action='DESELECT')
    for obj in objects:
        obj.select_set(True)
    if objects:
        bpy.context.view_layer.objects.active = objects[0]


def local_positions(bpy, name):
    obj = bpy.data.objects[name]
    if obj.type == 'POINTCLOUD':
        return np.array([p.co[:] for p in obj.data.points])
    if obj.type == 'CURVES':
        return np.array([p.position[:] for p in obj.data.points])
    if obj.mode == 'EDIT':
        obj.update_from_editmode()
    return np.array([v.co[:] for v in obj.data.vertices])


def float32_tolerance(points):
    """Blender stores float32 local coordinates: the resolution to compare at."""
    return 4e-6 * max(1.0, float(np.abs(points).max()))


def edit_with_selection(bpy, obj, indices):
    """Enter Edit Mode on ``obj`` with exactly the vertices ``indices`` selected."""
    select_only(bpy, obj)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='DESELECT')
    bpy.ops.object.mode_set(mode='OBJECT')
    chosen = set(int(i) for i in indices)
    for v in obj.data.vertices:
        v.select = v.index in chosen
    bpy.ops.object.mode_set(mode='EDIT')


def source_over_target(bpy, mode="OBJECT", selected=None):
    """A target (:func:`add_target`) and the source (:func:`add_source`), selected; in
    ``mode`` "EDIT" in Edit Mode with the vertices ``selected`` (default: all) selected."""
    add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    if mode == "EDIT":
        edit_with_selection(bpy, source, range(len(source.data.vertices)) if selected is None else selected)
    return source


def undo_redo_check(bpy, call, read):
    """Run ``call`` as one undo step: undo restores ``read()`` exactly, redo re-applies it."""
    bpy.ops.ed.undo_push(message="before")
    original = read()
    assert call() == {'FINISHED'}
    changed = read()
    assert changed != original
    bpy.ops.ed.undo()
    assert read() == original
    bpy.ops.ed.redo()
    assert read() == changed


def scene_state(bpy):
    """Everything the tools may change: vertex positions, attributes, transforms, cursor."""
    state = {"cursor": tuple(bpy.context.scene.cursor.location)}
    for obj in bpy.data.objects:
        state[obj.name] = (tuple(map(tuple, obj.matrix_world)),)
        if obj.type in {'MESH', 'POINTCLOUD', 'CURVES'}:
            state[obj.name] += (local_positions(bpy, obj.name).tobytes(), tuple(sorted(a.name for a in obj.data.attributes)))
    return state


def assert_cancelled(bpy, call, message):
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match=message):
        call()
    assert scene_state(bpy) == before


def scan_scene(bpy, degrees=20.0):
    """Target: subdivided Suzanne, moved and rotated; source: a copy of its surface displaced."""
    from mathutils import Matrix

    bpy.ops.mesh.primitive_monkey_add(location=(0.5, 0.2, -0.1), rotation=(0.2, 0.1, 0.4))
    target = bpy.context.object
    target.name = "Model"
    target.modifiers.new("Subdivision", 'SUBSURF').levels = 2
    bpy.context.view_layer.update()
    mesh = bpy.data.meshes.new_from_object(target.evaluated_get(bpy.context.evaluated_depsgraph_get()))
    scan = bpy.data.objects.new("Scan", mesh)
    bpy.context.scene.collection.objects.link(scan)
    offset = Matrix.Translation((0.3, -0.2, 0.25)) @ Matrix.Rotation(np.radians(degrees), 4, (0.3, 0.8, 0.5))
    scan.matrix_world = offset @ target.matrix_world
    bpy.context.view_layer.update()
    select_only(bpy, scan)
    return target, scan


def expected_on(bpy, element, points, target):
    """Closest points on the target's evaluated edges (as segments) or vertices, and distances."""
    co, edges = evaluated_edges(bpy, target)
    if element == 'EDGES':
        closest, distances, _ = closest_on_mesh(points, co, edges[:, [0, 1, 1]])
        return closest, distances
    gaps = np.linalg.norm(points[:, None, :] - co[None, :, :], axis=2)
    nearest = np.argmin(gaps, axis=1)
    return co[nearest], gaps[np.arange(len(points)), nearest]


def key_frames(owner, path, frames_values, index=-1):
    """Keyframe ``owner.path`` (element ``index`` of it, if >= 0) to each (frame, value)."""
    for frame, value in frames_values:
        if index >= 0:
            getattr(owner, path)[index] = value
        else:
            setattr(owner, path, value)
        owner.keyframe_insert(path, index=index, frame=frame)


def animated_scene(bpy):
    """A body (sphere) deformed by a shape key, an armature and a subdivision level, moved
    by its transform, and a cloth (grid) over it whose own location is animated."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=24, ring_count=12)
    body = bpy.context.object
    body.name = "Body"
    body.shape_key_add(name="Basis")
    bulge = body.shape_key_add(name="Bulge")
    for k, point in enumerate(bulge.data):
        point.co = point.co * (1.0 + 0.3 * max(point.co.z, 0.0)) + type(point.co)((0.05 * (k % 3), 0.0, 0.0))
    group = body.vertex_groups.new(name="Bone")
    group.add(list(range(len(body.data.vertices))), 1.0, 'REPLACE')
    armature = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.collection.objects.link(armature)
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode='EDIT')
    bone = armature.data.edit_bones.new("Bone")
    bone.head, bone.tail = (0.0, 0.0, -1.0), (0.0, 0.0, 0.0)
    bpy.ops.object.mode_set(mode='OBJECT')
    armature.parent = body  # so that moving the body alone leaves its deformed shape as it was
    rig = body.modifiers.new("Rig", 'ARMATURE')
    rig.object = armature
    subdivision = body.modifiers.new("Subdivision", 'SUBSURF')
    subdivision.levels = 0
    pose = armature.pose.bones["Bone"]
    pose.rotation_mode = 'XYZ'
    key_frames(body, "location", [(1, 0.0), (2, 0.3)], index=0)
    key_frames(body, "rotation_euler", [(1, 0.0), (8, 0.7)], index=2)
    key_frames(body.data.shape_keys.key_blocks["Bulge"], "value", [(1, 0.0), (4, 1.0)])
    key_frames(pose, "rotation_euler", [(1, 0.0), (5, 0.4)], index=0)
    key_frames(subdivision, "levels", [(1, 0), (6, 1), (7, 0)])
    constant_keys(body.animation_data.action)
    constant_keys(body.data.shape_keys.animation_data.action)
    constant_keys(armature.animation_data.action)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=10, size=2.4, location=(0.0, 0.0, 0.6))
    cloth = bpy.context.object
    cloth.name = "Cloth"
    key_frames(cloth, "location", [(1, 0.6), (3, 0.9), (5, 0.2)], index=2)
    constant_keys(cloth.animation_data.action)
    select_only(bpy, cloth)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 9
    bpy.context.scene.frame_set(3)
    return body, cloth


def constant_keys(action):
    """Every key of ``action`` held until the next (Blender 5's layered actions keep the
    curves in channel bags)."""
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for curve in bag.fcurves:
                    for point in curve.keyframe_points:
                        point.interpolation = 'CONSTANT'
