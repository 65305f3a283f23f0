"""Live measurement: after Blender's depsgraph tells of an edit (of the source or the
target), a transform, or a new frame, the distances equal brute force on the geometry
as it is then; the tool's own writes, file loads and unregistering stop it cleanly.

The bpy wheel has no event loop, so the live update's timer never fires here: each test
runs what it would run (``run_pending``) once the depsgraph handlers have asked for it."""

import json

import numpy as np
import pytest

from oracle import closest_on_mesh
from scenes import addon, add_source, add_target, evaluated_surface, key_frames, select_only, world_positions
from scenes import constant_keys


def stored(obj):
    values = np.empty(len(obj.data.vertices), dtype=np.float32)
    obj.data.attributes["surface_distance"].data.foreach_get("value", values)
    return values


def expected(bpy, source, target):
    co, tris, _ = evaluated_surface(bpy, target)
    return closest_on_mesh(world_positions(source), co, tris)[1].astype(np.float32)


def changed(bpy):
    """Let Blender evaluate the scene, as it does after each edit, and say whether that
    made the live update wait for its timer."""
    bpy.context.view_layer.update()
    return addon().ui.live.pending()


@pytest.fixture
def live(bpy, scene):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=2)
    select_only(bpy, source)
    bpy.ops.ed.undo_push(message="before measuring")
    bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Target", use_heatmap=True, worst_count=2)
    module = addon().ui.live
    assert not module.pending()
    scene.closest_surface.live_measure = True
    assert module.pending()  # switched on: one update waits
    assert module.run_pending()
    yield module, source, target
    bpy.context.scene.closest_surface.live_measure = False


def test_live_follows_edits_of_the_source_and_of_the_target(bpy, live):
    module, source, target = live
    # A vertex of the source moved (as a script or a tool would):
    source.data.vertices[3].co.x += 0.4
    source.data.update()
    assert changed(bpy) and module.run_pending()
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)
    # The tool's own write made an update, which measures nothing.
    runs = module.updates()[0]
    assert changed(bpy) and not module.run_pending() and module.updates()[0] == runs
    # The source's transform:
    source.location.z += 0.3
    assert changed(bpy) and module.run_pending()
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)
    # A few of the target's vertices (a sculpt stroke): the tree is refitted, not rebuilt.
    for index in range(0, 40, 4):
        target.data.vertices[index].co.y += 0.2
    target.data.update()
    assert changed(bpy) and module.run_pending()
    surface = addon().scene.surface.cached_surface("Target")
    assert surface.update == "refitted"
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)
    # The target's parent moved it: only its transform changed, so the queries move.
    target.parent.location.x += 0.25
    assert changed(bpy) and module.run_pending()
    assert surface.update == "moved"
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)
    # The statistics and the report follow.
    summary = json.loads(bpy.context.scene.closest_surface.last_measure)
    assert summary["max"] == pytest.approx(float(expected(bpy, source, target).max()), abs=2e-6)
    assert len(summary["worst"]) == 2
    assert bpy.context.scene.closest_surface.live_status.startswith("Live: 42 vertices")
    # An unrelated object changes nothing.
    bpy.ops.mesh.primitive_cube_add(location=(5.0, 5.0, 5.0))
    select_only(bpy, source)
    bpy.context.view_layer.update()
    assert not module.pending() or not module.run_pending()


def test_live_updates_add_no_undo_step(bpy, live):
    module, source, _ = live
    for step in range(3):
        source.location.x += 0.1
        assert changed(bpy) and module.run_pending()
    assert "surface_distance" in source.data.attributes
    bpy.ops.ed.undo()  # past the three updates to before the one Measure Distances
    assert "surface_distance" not in bpy.data.objects["Source"].data.attributes


def test_live_follows_edit_mode_and_the_selection(bpy, live):
    import bmesh

    module, source, target = live
    bpy.context.view_layer.objects.active = source
    bpy.ops.object.mode_set(mode='EDIT')
    mesh = bmesh.from_edit_mesh(source.data)
    mesh.verts.ensure_lookup_table()
    for vert in mesh.verts:
        vert.select = vert.index % 2 == 0
    for index in (0, 2, 4):
        mesh.verts[index].co.z += 0.3
    bmesh.update_edit_mesh(source.data)
    assert changed(bpy) and module.run_pending()
    bpy.ops.object.mode_set(mode='OBJECT')
    values = stored(source)
    truth = expected(bpy, source, target)
    chosen = np.arange(len(values)) % 2 == 0
    np.testing.assert_allclose(values[chosen], truth[chosen], atol=2e-6)
    assert np.isnan(values[~chosen]).all()  # only the selection is measured in Edit Mode


def test_live_follows_the_frames_and_is_throttled(bpy, live):
    module, source, target = live
    key_frames(target, "location", [(1, 0.0), (2, 0.5)], index=2)
    constant_keys(target.animation_data.action)
    bpy.context.scene.frame_set(1)
    module.run_pending()
    bpy.context.scene.frame_set(2)
    assert module.pending() and module.run_pending()
    # The next update waits as long as this one took, and at least MIN_INTERVAL.
    wait, (_, seconds) = module._state["next"] - module.time.perf_counter(), module.updates()
    assert 0 < wait <= max(module.MIN_INTERVAL, seconds)
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)


def test_problems_pause_live_without_raising_and_it_resumes(bpy, live):
    module, source, target = live
    bpy.data.objects.remove(source)
    bpy.context.view_layer.update()
    target.location.x += 0.1  # a change Live watches
    assert changed(bpy) and module.run_pending()
    assert bpy.context.scene.closest_surface.live_status.startswith("Live paused: No object named 'Source'")


def test_a_file_load_and_switching_off_leave_nothing_waiting(bpy, live, tmp_path):
    module, source, _ = live
    source.location.x += 0.1
    assert changed(bpy)
    bpy.context.scene.closest_surface.live_measure = False
    assert not module.pending() and not module.bpy.app.timers.is_registered(module._timer)
    bpy.context.scene.closest_surface.live_measure = True
    path = tmp_path / "live.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert not bpy.context.scene.closest_surface.live_measure  # saved on, loaded off
    assert not module.pending() and not module.bpy.app.timers.is_registered(module._timer)
    bpy.data.objects["Source"].location.x += 0.1
    assert not changed(bpy)


def test_live_without_a_measurement_says_so(bpy, scene):
    module = addon().ui.live
    settings = scene.closest_surface
    settings.live_measure = True
    assert module.pending() and not module.run_pending()
    assert settings.live_status == "Measure Distances once: Live repeats it"
    settings.live_measure = False


def test_a_target_the_depsgraph_left_alone_is_not_read_again(bpy, live, monkeypatch):
    module, source, target = live
    surface = addon().scene.surface
    reads = []
    real = surface.read_surface
    monkeypatch.setattr(surface, "read_surface", lambda obj, *args: reads.append(obj.name) or real(obj, *args))
    source.location.x += 0.2  # the source only
    assert changed(bpy) and module.run_pending()
    target.parent.location.z += 0.1  # the target's transform only: moved without reading its mesh
    assert changed(bpy) and module.run_pending()
    assert reads == [] and surface.cached_surface("Target").update == "moved"
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)
    target.data.vertices[0].co.x += 0.1  # its geometry: read
    target.data.update()
    assert changed(bpy) and module.run_pending()
    assert reads == ["Target"]
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)


def test_live_follows_sculpting_the_source(bpy, live):
    module, source, target = live
    bpy.context.view_layer.objects.active = source
    bpy.ops.object.mode_set(mode='SCULPT')
    co = np.empty(len(source.data.vertices) * 3, dtype=np.float32)
    source.data.vertices.foreach_get("co", co)
    co[2::3] += 0.2  # a stroke over the whole mesh, as sculpting writes the positions
    source.data.vertices.foreach_set("co", co)
    source.data.update()
    assert changed(bpy) and module.run_pending()
    assert bpy.context.mode == 'SCULPT'
    np.testing.assert_allclose(stored(source), expected(bpy, source, target), atol=2e-6)
    bpy.ops.object.mode_set(mode='OBJECT')
