"""Tools run from a click: invoke, then a slice of work per timer event, Esc cancels.

The bpy wheel has no event loop, so each tool is driven here by a test subclass whose
``execute`` calls the tool's own ``invoke`` and ``modal`` with the events a user's
session would send (only the timer and the modal handler are left out)."""

import json
import sys

import numpy as np
import pytest

import blender_env
from oracle import closest_on_mesh, hausdorff_samples
from scenes import (add_source, add_target, edit_with_selection, evaluated_surface, expected_snap, float32_tolerance,
                    select_only, world_positions)
from scenes import scan_scene
from scenes import animated_scene, scene_state

RUNNING = ({'RUNNING_MODAL'}, {'PASS_THROUGH'})
# Per driven call: the events sent and what ``invoke`` then ``modal`` returned for each.
log = []


class Event:
    def __init__(self, kind):
        self.type = kind


def _driven(base, name):
    """A copy of the operator class ``base`` (a subclass of a registered operator would
    break the original's registration) whose ``execute`` plays a user's session."""

    def execute(self, context):
        result = self.invoke(context, Event('NONE'))
        log.append(("invoke", result))
        # A user's session sends these around the timer's events.
        for kind in script["events"]:
            if result not in RUNNING:
                break
            if kind == "STOPPED BY BLENDER":  # a file loaded, the window closed
                self.cancel(context)
                log.append(kind)
                return {'CANCELLED'}
            result = self.modal(context, Event(kind))
            log.append((kind, result))
        while result in RUNNING:
            result = self.modal(context, Event('TIMER'))
            log.append(("TIMER", result))
        return result

    namespace = {key: value for key, value in vars(base).items() if key not in ("bl_rna", "__dict__", "__weakref__")}
    namespace.update(
        bl_idname=f"closest_surface_test.{name}", bl_label=f"Driven {base.bl_label}", bl_options={'REGISTER'},
        _start_modal=lambda self, context: None, _stop_modal=lambda self, context: log.append("stopped"),
        execute=execute,
    )
    return type(f"CLOSEST_SURFACE_TEST_OT_{name}", base.__bases__, namespace)


# The events each driven call sends before plain timer events.
script = {"events": []}


@pytest.fixture(scope="module")
def driven(bpy):
    addon = sys.modules[blender_env.MODULE].addon
    classes = [_driven(addon.operators.snap.CLOSEST_SURFACE_OT_snap, "snap"),
               _driven(addon.operators.measure.CLOSEST_SURFACE_OT_measure, "measure"),
               _driven(addon.operators.align.CLOSEST_SURFACE_OT_align, "align"),
               _driven(addon.operators.build.CLOSEST_SURFACE_OT_build_tree, "build_tree")]
    for cls in classes:
        bpy.utils.register_class(cls)
    yield bpy.ops.closest_surface_test
    for cls in classes:
        bpy.utils.unregister_class(cls)


@pytest.fixture
def small_steps(bpy, monkeypatch):
    """Slices of 50 points and of 2 ICP iterations, so that the test scenes take several
    timer events."""
    addon = sys.modules[blender_env.MODULE].addon
    for module in (addon.operators.snap, addon.operators.measure):
        monkeypatch.setattr(module, "STEP_POINTS", 50)
    monkeypatch.setattr(addon.operators.align, "_ITERATIONS_PER_STEP", 2)
    log.clear()
    script["events"] = []


def cached_surface(name):
    return sys.modules[blender_env.MODULE].addon.scene.surface.cached_surface(name)


def _timer_steps():
    return sum(1 for entry in log if entry[0] == "TIMER")


def _built(bpy, target):
    """Build ``target``'s tree first: the driven tool's steps are then its slices only."""
    assert bpy.ops.closest_surface.build_tree(target=target) == {'FINISHED'}
    log.clear()


@pytest.mark.parametrize("threads, slices", [(1, 13), (2, 7)])
def test_snap_in_slices_equals_the_oracle(bpy, scene, driven, small_steps, threads, slices):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=4)
    select_only(bpy, source)
    before = world_positions(source)
    expected, _ = expected_snap(bpy, before, [target])
    # Each thread gets its own points in a slice: two threads, slices twice as large.
    scene.closest_surface.threads = threads
    _built(bpy, "Target")
    assert driven.snap(target="Target") == {'FINISHED'}
    # 642 vertices in 13 slices take 13 timer events: invoke runs the first slice, each
    # event the next, and the last event writes.
    assert len(before) == 642 and _timer_steps() == slices and log[-1] == ("TIMER", {'FINISHED'})
    assert log[-2] == "stopped"
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_edit_mode_snap_in_slices_moves_the_selection_only(bpy, scene, driven, small_steps):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=4)
    before = world_positions(source)
    chosen = np.flatnonzero(np.arange(len(before)) % 4 != 1)
    edit_with_selection(bpy, source, chosen)
    expected = before.copy()
    expected[chosen] = expected_snap(bpy, before[chosen], [target])[0]
    _built(bpy, "Target")
    assert driven.snap(target="Target") == {'FINISHED'}
    assert _timer_steps() == 10  # 481 selected vertices in 10 slices
    bpy.ops.object.mode_set(mode='OBJECT')
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_measure_in_slices_equals_the_oracle(bpy, scene, driven, small_steps):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=4)
    select_only(bpy, source)
    _, expected = expected_snap(bpy, world_positions(source), [target])
    assert driven.measure(target="Target", use_signed=True) == {'FINISHED'}
    stored = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    np.testing.assert_allclose(np.abs(stored), expected, rtol=1e-5, atol=1e-6)


def _measure_scene_with_trees(bpy):
    """Target and source, both trees built (the Hausdorff distance searches both)."""
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=4)
    assert bpy.ops.closest_surface.build_tree(target="Source") == {'FINISHED'}
    select_only(bpy, source)
    _built(bpy, "Target")
    return target, source


def test_hausdorff_in_slices_equals_the_oracle(bpy, scene, driven, small_steps):
    target, source = _measure_scene_with_trees(bpy)
    assert driven.measure(target="Target", use_hausdorff=True) == {'FINISHED'}
    co, tris, _ = evaluated_surface(bpy, source)
    target_co, target_tris, _ = evaluated_surface(bpy, target)
    own, other = hausdorff_samples(co, tris, 1)[0], hausdorff_samples(target_co, target_tris, 1)[0]
    # The measure's 13 slices of 642 vertices, then each way's samples in slices of 50.
    assert _timer_steps() == 13 + -(-len(own) // 50) + -(-len(other) // 50)
    h = json.loads(scene.closest_surface.last_measure)["hausdorff"]["Source"]
    forward = closest_on_mesh(own, target_co, target_tris)[1].max()
    backward = closest_on_mesh(other, co, tris)[1].max()
    assert h["forward"] == pytest.approx(forward, rel=1e-5)
    assert h["backward"] == pytest.approx(backward, rel=1e-5)
    assert h["symmetric"] == max(h["forward"], h["backward"])


def test_esc_during_the_hausdorff_distance_changes_nothing(bpy, scene, driven, small_steps):
    _measure_scene_with_trees(bpy)
    before = scene_state(bpy)
    # Past the measure's 13 slices: in the Hausdorff distance's.
    script["events"] = ['TIMER'] * 20 + ['ESC']
    assert driven.measure(target="Target", use_hausdorff=True) == {'CANCELLED'}
    assert log[-2:] == ["stopped", ("ESC", {'CANCELLED'})] and _timer_steps() == 20
    bpy.context.view_layer.update()
    assert scene_state(bpy) == before


def _scene_for(bpy, tool):
    """A scene for ``tool``; returns the target's name."""
    if tool == "align":
        scan_scene(bpy)
        return "Model"
    add_target(bpy)
    select_only(bpy, add_source(bpy, subdivisions=4))
    return "Target"


@pytest.mark.parametrize("tool", ["snap", "measure", "align"])
def test_esc_cancels_and_changes_nothing(bpy, scene, driven, small_steps, tool):
    target = _scene_for(bpy, tool)
    before = scene_state(bpy)
    # Looking around passes through; clicks and keys wait; Esc stops.
    script["events"] = ['TIMER', 'WHEELUPMOUSE', 'LEFTMOUSE', 'X', 'TIMER', 'ESC']
    assert getattr(driven, tool)(target=target) == {'CANCELLED'}
    assert log[1:] == [("TIMER", {'RUNNING_MODAL'}), ("WHEELUPMOUSE", {'PASS_THROUGH'}), ("LEFTMOUSE", {'RUNNING_MODAL'}),
                       ("X", {'RUNNING_MODAL'}), ("TIMER", {'RUNNING_MODAL'}), "stopped", ("ESC", {'CANCELLED'})]
    bpy.context.view_layer.update()
    assert scene_state(bpy) == before


@pytest.mark.parametrize("tool", ["snap", "align"])
def test_stopped_by_blender_changes_nothing(bpy, scene, driven, small_steps, tool):
    target = _scene_for(bpy, tool)
    before = scene_state(bpy)
    script["events"] = ['TIMER', 'TIMER', "STOPPED BY BLENDER"]
    assert getattr(driven, tool)(target=target) == {'CANCELLED'}
    assert log[-2:] == ["stopped", "STOPPED BY BLENDER"]
    bpy.context.view_layer.update()
    assert scene_state(bpy) == before


def test_align_by_timer_steps_recovers_the_transform(bpy, scene, driven, small_steps):
    target, scan = scan_scene(bpy)
    assert driven.align(target="Model") == {'FINISHED'}
    assert _timer_steps() >= 1
    np.testing.assert_allclose(np.array(scan.matrix_world), np.array(target.matrix_world), atol=1e-5)


def test_bad_input_is_refused_before_any_step(bpy, scene, driven, small_steps):
    select_only(bpy, add_source(bpy))
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match="No object named 'Nope' for the target"):
        driven.snap(target="Nope")
    assert log == [("invoke", {'CANCELLED'})] and scene_state(bpy) == before


def test_an_align_that_fails_on_a_later_step_changes_nothing(bpy, scene, driven, small_steps):
    _, scan = scan_scene(bpy)
    before = [tuple(r) for r in scan.matrix_world]
    _built(bpy, "Model")
    with pytest.raises(RuntimeError, match="Alignment of 'Scan' failed: did not converge in 12 iterations"):
        driven.align(target="Model", method='point_to_point', iterations=12)
    # Six slices of two: the first in invoke, the last with the report on the fifth timer event.
    assert _timer_steps() == 5 and log[-2] == "stopped"
    assert [tuple(r) for r in scan.matrix_world] == before


def test_a_failure_on_a_later_step_removes_the_timer(bpy, scene, driven, small_steps, monkeypatch):
    def failing(*args, **kwargs):
        yield
        raise ArithmeticError("planted failure")

    monkeypatch.setattr(sys.modules[blender_env.MODULE].addon.operators.snap, "closest_in_slices", failing)
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    with pytest.raises(RuntimeError, match="planted failure"):
        driven.snap(target="Target")
    assert log[-1] == "stopped"


def test_a_click_builds_the_tree_in_steps_before_the_slices(bpy, scene, driven, small_steps):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=4)
    select_only(bpy, source)
    before = world_positions(source)
    expected, _ = expected_snap(bpy, before, [target])
    assert driven.snap(target="Target") == {'FINISHED'}
    # A timer event per stage of the build (each level of the tree but its last, then
    # the items and the bounds), then one per slice (13 of 50 vertices).
    tree = cached_surface("Target").structure.tree
    assert _timer_steps() == tree.depth + 2 + 13 and tree.depth >= 5
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


@pytest.mark.parametrize("tool", ["snap", "measure", "align", "build_tree"])
def test_esc_during_the_build_changes_nothing_and_keeps_no_tree(bpy, scene, driven, small_steps, tool):
    target = _scene_for(bpy, tool)
    before = scene_state(bpy)
    script["events"] = ['TIMER', 'MIDDLEMOUSE', 'TIMER', 'ESC']
    assert getattr(driven, tool)(target=target) == {'CANCELLED'}
    assert log[1:] == [("TIMER", {'RUNNING_MODAL'}), ("MIDDLEMOUSE", {'PASS_THROUGH'}), ("TIMER", {'RUNNING_MODAL'}),
                       "stopped", ("ESC", {'CANCELLED'})]
    assert cached_surface(target) is None
    bpy.context.view_layer.update()
    assert scene_state(bpy) == before
    # The next click builds the tree afresh, to its end.
    script["events"] = []
    assert driven.build_tree(target=target) == {'FINISHED'}
    assert cached_surface(target).structure.tree.depth >= 5


def _edit_a_vertex(bpy, target):
    """Move one base vertex: a few vertices of the subdivided surface move, so the
    cached tree is refitted, not built again."""
    target.data.vertices[0].co.z += 0.05
    target.data.update()
    bpy.context.view_layer.update()


def test_a_click_refits_the_tree_in_steps_and_esc_then_keeps_no_tree(bpy, scene, driven, small_steps):
    target = add_target(bpy)
    source = add_source(bpy, subdivisions=4)
    select_only(bpy, source)
    _built(bpy, "Target")
    _edit_a_vertex(bpy, target)
    before = scene_state(bpy)
    script["events"] = ['ESC']
    assert driven.snap(target="Target") == {'CANCELLED'}
    assert log == [("invoke", {'RUNNING_MODAL'}), "stopped", ("ESC", {'CANCELLED'})]
    # Stopped half-way, the refitted tree is neither the old one nor the new: it goes.
    assert cached_surface("Target") is None
    bpy.context.view_layer.update()
    assert scene_state(bpy) == before
    # Run to its end, the same kind of edit refits the tree: a timer event after the
    # refit's first stage, then one per slice.
    _built(bpy, "Target")
    structure = cached_surface("Target").structure
    _edit_a_vertex(bpy, target)
    script["events"] = []
    expected, _ = expected_snap(bpy, world_positions(source), [target])
    assert driven.snap(target="Target") == {'FINISHED'}
    assert cached_surface("Target").structure is structure and cached_surface("Target").refitted
    assert _timer_steps() == 1 + 13
    np.testing.assert_allclose(world_positions(source), expected, atol=float32_tolerance(expected))


def test_a_frame_range_from_a_click_measures_the_scenes_frames_and_esc_puts_everything_back(bpy, scene, driven,
                                                                                           small_steps):
    _, cloth = animated_scene(bpy)
    measure = sys.modules[blender_env.MODULE].addon.operators.measure
    scene.frame_end = 4  # a click takes the scene's range
    assert driven.measure(target="Body", use_frame_range=True, use_keep_frames=True) == {'FINISHED'}
    clicked = measure.last_measurement["series"]
    assert clicked.frames == [1, 2, 3, 4] and _timer_steps() >= 4  # 121 vertices a frame, 50 a slice
    assert bpy.ops.closest_surface.measure(target="Body", use_frame_range=True, use_keep_frames=True) == {'FINISHED'}
    np.testing.assert_array_equal(clicked.distances, measure.last_measurement["series"].distances)
    bpy.data.objects["Cloth"].data.attributes.remove(bpy.data.objects["Cloth"].data.attributes["surface_distance"])
    bpy.context.view_layer.update()
    before = scene_state(bpy)
    log.clear()
    script["events"] = ['TIMER'] * 5 + ['ESC']  # part-way through the frames
    assert driven.measure(target="Body", use_frame_range=True) == {'CANCELLED'}
    assert log[-1] == ("ESC", {'CANCELLED'})
    assert scene.frame_current == 3 and "surface_distance" not in cloth.data.attributes
    bpy.context.view_layer.update()
    assert scene_state(bpy) == before


def test_in_the_ui_progress_is_the_status_bars_text_and_the_windows_progress(bpy):
    """What a click shows (drawn by Blender only with a window: recorded here)."""
    import types

    progress_module = sys.modules[blender_env.MODULE].addon.scene.progress
    shown = []
    window_manager = types.SimpleNamespace(progress_begin=lambda low, high: shown.append(("begin", low, high)),
                                           progress_update=lambda value: shown.append(("update", value)),
                                           progress_end=lambda: shown.append(("end",)))
    workspace = types.SimpleNamespace(status_text_set=lambda text: shown.append(("status", text)))
    context = types.SimpleNamespace(window_manager=window_manager, workspace=workspace)
    with progress_module.Progress(context, "Measuring", delay=0.0, interactive=True) as progress:
        progress.update(1, 4)
        progress.update(4, 4)
    assert shown == [("begin", 0, 1000), ("update", 250), ("status", "Measuring: 25%    Esc to cancel"),
                     ("update", 1000), ("status", "Measuring: 100%    Esc to cancel"), ("end",), ("status", None)]
    shown.clear()
    with progress_module.Progress(context, "Quick", delay=60.0, interactive=True) as progress:
        progress.update(1, 1)  # done before the delay: nothing shown, nothing to take back
    assert shown == []
