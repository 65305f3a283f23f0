"""The space users live in, walked systematically: every tool, as an operator and as a
command, against targets and with sources of every object type Blender 5.0 has, in
Object and Edit Mode, hidden, disabled, outside the scene, shared, under non-uniform,
negative and sheared parents.

Every cell either matches the brute-force oracle in world space, or ends in a clear
report and CANCELLED (status 2 on the command line) with the scene bit for bit as before
(every object's evaluated vertices, transforms, attributes and mode, and the cursor),
and never raises anything else. Which cells succeed is part of the specification below,
so a tool that refused everything would fail here too.
"""

import numpy as np
import pytest

from oracle import closest_on_mesh
from scenes import addon, add_cloud, add_curves, add_source, select_only, world_positions

# Every object type of Blender 5.0, plus an empty instancing a collection, and curves
# without a bevel (a wire: edges only).
KINDS = ["MESH", "CURVE", "WIRE", "SURFACE", "FONT", "META", "POINTCLOUD", "CURVES", "GREASEPENCIL", "EMPTY",
         "CAMERA", "LIGHT", "INSTANCER", "ARMATURE", "LATTICE", "SPEAKER", "VOLUME", "LIGHT_PROBE"]
# What each kind offers as a target, by element searched.
TARGET_ELEMENTS = {
    "MESH": {"FACES", "EDGES", "POINTS"}, "CURVE": {"FACES", "EDGES", "POINTS"}, "WIRE": {"EDGES", "POINTS"},
    "SURFACE": {"FACES", "EDGES", "POINTS"}, "FONT": {"FACES", "EDGES", "POINTS"}, "META": {"FACES", "EDGES", "POINTS"},
    "POINTCLOUD": {"POINTS"}, "INSTANCER": {"FACES", "EDGES", "POINTS"},
}
SOURCE_KINDS = {"MESH", "POINTCLOUD", "CURVES"}
ALIGNED_KINDS = {"MESH", "POINTCLOUD"}


def make(bpy, kind, name, location=(0.2, -0.1, 0.1)):
    """An object of ``kind`` called ``name`` with some geometry, turned and non-uniformly scaled."""
    ops, data = bpy.ops, bpy.data
    if kind == "MESH":
        ops.mesh.primitive_monkey_add()
    elif kind in ("CURVE", "WIRE"):
        ops.curve.primitive_bezier_circle_add(radius=1.1)
        if kind == "CURVE":
            bpy.context.object.data.bevel_depth = 0.15
    elif kind == "SURFACE":
        ops.surface.primitive_nurbs_surface_sphere_add()
    elif kind == "FONT":
        ops.object.text_add()
        bpy.context.object.data.extrude = 0.1
    elif kind == "META":
        ops.object.metaball_add()
    elif kind == "POINTCLOUD":
        add_cloud(bpy, name)
    elif kind == "CURVES":
        add_curves(bpy, name)
    elif kind == "INSTANCER":
        part = data.collections.new(f"{name} Parts")
        ops.mesh.primitive_cube_add(size=1.2)
        cube = bpy.context.object
        for owner in cube.users_collection:
            owner.objects.unlink(cube)
        part.objects.link(cube)
        ops.object.collection_instance_add(collection=part.name)
    else:
        maker = {
            "GREASEPENCIL": lambda: data.grease_pencils.new(name), "EMPTY": lambda: None,
            "CAMERA": lambda: data.cameras.new(name), "LIGHT": lambda: data.lights.new(name, 'POINT'),
            "ARMATURE": lambda: data.armatures.new(name), "LATTICE": lambda: data.lattices.new(name),
            "SPEAKER": lambda: data.speakers.new(name), "VOLUME": lambda: data.volumes.new(name),
            "LIGHT_PROBE": lambda: data.lightprobes.new(name, 'SPHERE'),
        }[kind]
        obj = data.objects.new(name, maker())
        bpy.context.scene.collection.objects.link(obj)
        bpy.context.view_layer.objects.active = obj
    obj = bpy.data.objects[name] if kind in ("POINTCLOUD", "CURVES") else bpy.context.object
    obj.name = name
    obj.location = location
    obj.rotation_euler = (0.3, -0.2, 0.4)
    obj.scale = (1.1, 0.8, 1.2)
    bpy.context.view_layer.update()
    return obj


def surface_oracle(bpy, obj, element):
    """``closest(points) -> (points, distances)`` on what ``obj`` shows, in world space,
    read element by element from Blender's evaluated data."""
    if obj.type == 'EMPTY':
        co, tris, edges = _instanced(bpy, obj)
    elif obj.type == 'POINTCLOUD':
        co, tris, edges = world_positions(obj), None, None
    else:
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = evaluated.to_mesh()
        m = np.array(evaluated.matrix_world)
        co = np.array([v.co[:] for v in mesh.vertices]).reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        tris = np.array([t.vertices[:] for t in mesh.loop_triangles], dtype=np.int64).reshape(-1, 3)
        edges = np.array([e.vertices[:] for e in mesh.edges], dtype=np.int64).reshape(-1, 2)
        evaluated.to_mesh_clear()
    if element == "POINTS":
        def closest(points):
            d = np.linalg.norm(points[:, None] - co[None], axis=2)
            return co[d.argmin(axis=1)], d.min(axis=1)
        return closest
    if element == "EDGES":
        tris = edges[:, [0, 1, 1]]
    return lambda points: closest_on_mesh(points, co, tris)[:2]


def _instanced(bpy, obj):
    """World vertices, triangles and edges of the meshes an instancer draws."""
    parts = []
    for instance in bpy.context.evaluated_depsgraph_get().object_instances:
        if instance.is_instance and instance.parent is not None and instance.parent.original == obj:
            mesh, m = instance.object.data, np.array(instance.matrix_world)
            co = np.array([v.co[:] for v in mesh.vertices]).reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
            parts.append((co, np.array([f.vertices[:] for f in mesh.loop_triangles]).reshape(-1, 3),
                          np.array([e.vertices[:] for e in mesh.edges]).reshape(-1, 2)))
    starts = np.cumsum([0] + [len(co) for co, _, _ in parts[:-1]])
    return (np.concatenate([co for co, _, _ in parts]),
            np.concatenate([tris + s for (_, tris, _), s in zip(parts, starts)]),
            np.concatenate([edges + s for (_, _, edges), s in zip(parts, starts)]))


def snapshot(bpy):
    """Everything a tool could change, read back from Blender: per object its evaluated
    vertices (or points), transform, mode and attributes, and the cursor."""
    import bmesh

    depsgraph = bpy.context.evaluated_depsgraph_get()
    state = {"cursor": tuple(map(tuple, bpy.context.scene.cursor.matrix))}
    for obj in bpy.data.objects:
        entry = [tuple(map(tuple, obj.matrix_world)), obj.mode]
        if obj.type == 'MESH' and obj.mode == 'EDIT':
            bm = bmesh.from_edit_mesh(obj.data)
            entry.append(tuple(tuple(v.co) + (v.select,) for v in bm.verts))
            entry.append(tuple(sorted(layer.name for kind in (bm.verts.layers.float, bm.verts.layers.float_vector,
                                                             bm.verts.layers.float_color) for layer in kind.values())))
        elif obj.type in {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META'}:
            evaluated = obj.evaluated_get(depsgraph)
            mesh = evaluated.to_mesh()
            entry.append(None if mesh is None else tuple(v.co[:] for v in mesh.vertices))
            evaluated.to_mesh_clear()
        elif obj.type in {'POINTCLOUD', 'CURVES'}:
            entry.append(world_positions(obj).tobytes())
        attributes = getattr(obj.data, "attributes", None)
        if attributes is not None and not (obj.type == 'MESH' and obj.mode == 'EDIT'):
            entry.append(tuple(sorted((a.name, _values(a)) for a in attributes)))
        state[obj.name] = entry
    return state


def _values(attribute):
    field = {'FLOAT': "value", 'INT': "value", 'BOOLEAN': "value", 'FLOAT_VECTOR': "vector",
             'FLOAT_COLOR': "color", 'BYTE_COLOR': "color"}.get(attribute.data_type)
    if field is None or not len(attribute.data):
        return attribute.data_type
    width = {"value": 1, "vector": 3, "color": 4}[field]
    dtype = bool if attribute.data_type == 'BOOLEAN' else np.int32 if attribute.data_type == 'INT' else np.float32
    values = np.empty(len(attribute.data) * width, dtype=dtype)
    attribute.data.foreach_get(field, values)
    return values.tobytes()


def refused(bpy, call):
    """The call ends in an error report (a RuntimeError from the operator, with a
    message) and the scene is exactly as before; returns the message."""
    before = snapshot(bpy)
    with pytest.raises(RuntimeError) as caught:
        call()
    message = str(caught.value)
    assert message.startswith("Error: ") or "poll()" in message, message
    assert len(message.strip()) > 20 and "Traceback" not in message, message
    assert snapshot(bpy) == before
    return message


# --- Targets of every kind ---------------------------------------------------------

TOOLS = ["snap", "measure", "cursor", "origins", "build", "align"]


def _target_scene(bpy, kind, element):
    target = make(bpy, kind, "T")
    source = add_source(bpy, name="S", radius=1.6, location=(0.1, 0.2, 0.0))
    probe = bpy.data.objects.new("E", None)  # an empty whose origin Origins to Surface moves
    probe.location = (1.7, 0.4, 0.5)
    bpy.context.scene.collection.objects.link(probe)
    bpy.context.scene.cursor.location = (2.0, 1.5, -0.5)
    bpy.context.view_layer.update()
    select_only(bpy, probe if element == "origins" else source)
    return target, source, probe


def _run_tool(bpy, tool, element, target_name="T"):
    ops = bpy.ops.closest_surface
    common = dict(target=target_name, target_element=element)
    return {
        "snap": lambda: ops.snap(source="S", **common), "measure": lambda: ops.measure(source="S", **common),
        "cursor": lambda: ops.snap_cursor(**common), "origins": lambda: ops.snap_origins(**common),
        "build": lambda: ops.build_tree(**common),
        "align": lambda: ops.align(source="S", method='point_to_point', **common),
    }[tool]


def _check_snapped_or_measured(tool, source, closest, before):
    """Snap put the source's points (``before``, world) on the oracle's closest points;
    Measure stored the oracle's distances on them."""
    if tool == "snap":
        np.testing.assert_allclose(world_positions(source), closest(before)[0], atol=5e-5)
    else:
        stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
        np.testing.assert_allclose(stored, closest(before)[1], rtol=1e-5, atol=1e-5)


def _check_success(bpy, tool, target, source, probe, element, before):
    closest = surface_oracle(bpy, target, element)
    if tool in ("snap", "measure"):
        _check_snapped_or_measured(tool, source, closest, before["S"])
    elif tool == "cursor":
        expected, _ = closest(np.array([[2.0, 1.5, -0.5]]))
        np.testing.assert_allclose(bpy.context.scene.cursor.location, expected[0], atol=1e-5)
    elif tool == "origins":
        expected, _ = closest(before["E"])
        np.testing.assert_allclose(probe.matrix_world.translation, expected[0], atol=1e-5)
    elif tool == "align":  # the fit never ends farther from the surface than it started
        _, start = closest(before["S"])
        _, end = closest(world_positions(source))
        assert np.sqrt(np.mean(end ** 2)) <= np.sqrt(np.mean(start ** 2)) + 1e-9
    else:
        assert addon().state.results.last()["surfaces"][0]["target"] == "T"


def _target_cases():
    for kind in KINDS:
        for tool in TOOLS:
            elements = ["FACES"] if kind not in TARGET_ELEMENTS else sorted(TARGET_ELEMENTS[kind] | {"FACES"})
            for element in elements:
                if tool == "align" and element != "POINTS" and kind in TARGET_ELEMENTS:
                    continue  # point-to-point ICP onto points: one element is enough
                yield kind, tool, element


@pytest.mark.parametrize("kind, tool, element", list(_target_cases()))
def test_every_kind_of_target(bpy, scene, kind, tool, element):
    target, source, probe = _target_scene(bpy, kind, tool)
    before = {"S": world_positions(source), "E": np.array([probe.matrix_world.translation])}
    call = _run_tool(bpy, tool, element)
    if element in TARGET_ELEMENTS.get(kind, ()):
        assert call() == {'FINISHED'}
        _check_success(bpy, tool, target, source, probe, element, before)
    else:
        message = refused(bpy, call)
        assert "'T'" in message


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_of_target_on_the_command_line(bpy, scene, kind, capfd):
    """The command's exit status follows the operator's outcome: 0 where it succeeds, 2
    where it refuses, with the message on stderr and no traceback."""
    make(bpy, kind, "T")
    add_source(bpy, name="S", radius=1.6)
    for command in ("measure", "snap", "build"):
        args = [command, "--target", "T"] + (["--source", "S"] if command != "build" else [])
        before = snapshot(bpy)
        status = addon().ui.command_line.run(args)
        err = capfd.readouterr().err
        assert "Traceback" not in err
        if "FACES" in TARGET_ELEMENTS.get(kind, ()):
            assert status == 0, err
        else:
            assert status == 2 and "'T'" in err, err
            assert snapshot(bpy) == before


# --- Sources of every kind ---------------------------------------------------------


def _source_scene(bpy, kind):
    bpy.ops.mesh.primitive_monkey_add(location=(0.3, -0.2, 0.1), rotation=(0.4, 0.2, 1.1), scale=(1.2, 0.7, 0.9))
    target = bpy.context.object
    target.name = "T"
    source = make(bpy, kind, "S", location=(0.5, 0.4, 0.3))
    select_only(bpy, source)
    return target, source


@pytest.mark.parametrize("tool", ["snap", "measure", "align", "origins"])
@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_of_source(bpy, scene, kind, tool):
    target, source = _source_scene(bpy, kind)
    ops = bpy.ops.closest_surface
    call = {"snap": lambda: ops.snap(target="T", source="S"), "measure": lambda: ops.measure(target="T", source="S"),
            "align": lambda: ops.align(target="T", source="S"), "origins": lambda: ops.snap_origins(target="T")}[tool]
    works = {"snap": SOURCE_KINDS, "measure": SOURCE_KINDS, "align": ALIGNED_KINDS, "origins": set(KINDS)}[tool]
    closest = surface_oracle(bpy, target, "FACES")
    if kind not in works:
        assert "'S'" in refused(bpy, call)
        return
    before = world_positions(source) if kind in SOURCE_KINDS else None
    origin = np.array([source.matrix_world.translation])
    assert call() == {'FINISHED'}
    if tool in ("snap", "measure"):
        _check_snapped_or_measured(tool, source, closest, before)
    elif tool == "origins":
        np.testing.assert_allclose(source.matrix_world.translation, closest(origin)[0][0], atol=1e-5)
    else:
        assert addon().state.results.last()["rms_after"] <= addon().state.results.last()["rms_before"]


# --- Modes ---------------------------------------------------------------------------

EDIT_KINDS = ["MESH", "CURVE", "SURFACE", "FONT", "META", "POINTCLOUD", "CURVES", "GREASEPENCIL", "ARMATURE", "LATTICE"]


@pytest.mark.parametrize("tool", ["snap", "measure"])
@pytest.mark.parametrize("kind", EDIT_KINDS)
def test_every_edit_mode(bpy, scene, kind, tool):
    """In Edit Mode the tools work on the selection of meshes, point clouds and curves
    (all selected here), and say why not in every other Edit Mode."""
    target, source = _source_scene(bpy, kind)
    if kind == "LATTICE":
        source.data.points_u = 2
    before = world_positions(source) if kind in SOURCE_KINDS else None
    bpy.ops.object.mode_set(mode='EDIT')
    if kind == "MESH":
        bpy.ops.mesh.select_all(action='SELECT')
    elif kind == "POINTCLOUD":
        bpy.ops.pointcloud.select_all(action='SELECT')
    elif kind == "CURVES":
        bpy.ops.curves.select_all(action='SELECT')
    ops = bpy.ops.closest_surface
    call = {"snap": lambda: ops.snap(target="T"), "measure": lambda: ops.measure(target="T")}[tool]
    if kind not in SOURCE_KINDS:
        assert "Edit Mode" in refused(bpy, call)
        return
    assert call() == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    _check_snapped_or_measured(tool, source, surface_oracle(bpy, target, "FACES"), before)


@pytest.mark.parametrize("mode", ['SCULPT', 'VERTEX_PAINT', 'WEIGHT_PAINT', 'TEXTURE_PAINT'])
def test_paint_and_sculpt_modes_are_refused_with_the_reason(bpy, scene, mode):
    _source_scene(bpy, "MESH")
    bpy.ops.object.mode_set(mode=mode)
    tools = [bpy.ops.closest_surface.snap, bpy.ops.closest_surface.align, bpy.ops.closest_surface.snap_origins]
    if mode != 'SCULPT':  # measuring moves nothing: it works while sculpting (see test_live)
        tools.append(bpy.ops.closest_surface.measure)
    for operator in tools:
        assert "Works in Object Mode" in refused(bpy, lambda: operator(target="T"))


# --- Situations ----------------------------------------------------------------------

def _situate(bpy, obj, situation):
    """Put ``obj`` in ``situation``; returns whether the tools can still use it."""
    from mathutils import Matrix

    if situation == "hidden":
        obj.hide_set(True)
        return True
    if situation == "disabled":
        obj.hide_viewport = True
        return False
    if situation in ("excluded", "unlinked"):
        group = bpy.data.collections.new("Aside")
        for owner in obj.users_collection:
            owner.objects.unlink(obj)
        group.objects.link(obj)
        if situation == "excluded":
            bpy.context.scene.collection.children.link(group)
            bpy.context.view_layer.layer_collection.children["Aside"].exclude = True
        return False
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.scale = {"non-uniform parent": (2.0, 1.0, 0.5), "negative parent": (-1.0, 1.3, 0.8),
                    "sheared parent": (1.6, 0.6, 1.1)}[situation]
    if situation == "sheared parent":
        parent.rotation_euler = (0.0, 0.0, 0.0)
        obj.rotation_euler = (0.5, 0.3, 0.2)  # turned under a non-uniform scale: sheared in world space
    parent.location = (0.1, -0.2, 0.05)
    obj.parent = parent
    obj.matrix_parent_inverse = Matrix.Identity(4)
    bpy.context.view_layer.update()
    return True


SITUATIONS = ["hidden", "disabled", "excluded", "unlinked", "non-uniform parent", "negative parent", "sheared parent"]


@pytest.mark.parametrize("tool", ["snap", "measure", "cursor"])
@pytest.mark.parametrize("role", ["source", "target"])
@pytest.mark.parametrize("situation", SITUATIONS)
def test_every_situation(bpy, scene, situation, role, tool):
    target, source = _source_scene(bpy, "MESH")
    usable = _situate(bpy, target if role == "target" else source, situation)
    ops = bpy.ops.closest_surface
    call = {"snap": lambda: ops.snap(target="T", source="S"), "measure": lambda: ops.measure(target="T", source="S"),
            "cursor": lambda: ops.snap_cursor(target="T")}[tool]
    if tool == "cursor" and role == "source":
        usable = True  # the source plays no part
    if not usable:
        message = refused(bpy, call)
        assert f"'{'T' if role == 'target' else 'S'}'" in message
        return
    closest = surface_oracle(bpy, target, "FACES")
    before = world_positions(source)
    bpy.context.scene.cursor.location = (2.0, 1.5, -0.5)
    assert call() == {'FINISHED'}
    if tool in ("snap", "measure"):
        _check_snapped_or_measured(tool, source, closest, before)
    else:
        np.testing.assert_allclose(bpy.context.scene.cursor.location, closest(np.array([[2.0, 1.5, -0.5]]))[0][0],
                                   atol=1e-5)


def test_a_linked_duplicate_of_the_target_is_refused_as_a_source(bpy, scene):
    target, _ = _source_scene(bpy, "MESH")
    twin = bpy.data.objects.new("Twin", target.data)
    bpy.context.scene.collection.objects.link(twin)
    for operator in (bpy.ops.closest_surface.snap, bpy.ops.closest_surface.measure):
        assert "share the mesh" in refused(bpy, lambda: operator(target="T", source="Twin"))


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_of_source_on_the_command_line(bpy, scene, kind, capfd):
    _source_scene(bpy, kind)
    for command in ("measure", "snap", "align", "origins"):
        args = [command, "--target", "T"] + (["--source", "S"] if command != "origins" else ["--objects", "S"])
        works = {"snap": SOURCE_KINDS, "measure": SOURCE_KINDS, "align": ALIGNED_KINDS, "origins": set(KINDS)}[command]
        before = snapshot(bpy)
        status = addon().ui.command_line.run(args)
        err = capfd.readouterr().err
        assert "Traceback" not in err
        if kind in works:
            assert status == 0, (command, err)
        else:
            assert status == 2 and "'S'" in err, (command, err)
            assert snapshot(bpy) == before


@pytest.mark.parametrize("situation", SITUATIONS)
def test_every_situation_on_the_command_line(bpy, scene, situation, capfd):
    for role in ("source", "target"):
        bpy.ops.wm.read_homefile(use_empty=True)
        target, source = _source_scene(bpy, "MESH")
        usable = _situate(bpy, target if role == "target" else source, situation)
        before = snapshot(bpy)
        status = addon().ui.command_line.run(["snap", "--target", "T", "--source", "S"])
        err = capfd.readouterr().err
        assert "Traceback" not in err
        assert status == (0 if usable else 2), (role, err)
        if not usable:
            assert snapshot(bpy) == before
