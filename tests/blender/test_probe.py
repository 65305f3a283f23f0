"""Surface Probe: the toolbar tool and its operator, the picking under the mouse for
known cameras, the closest point against brute force, the drawing in pixels, and what a
click does."""

import sys

import numpy as np
import pytest

import blender_env
from oracle import closest_on_mesh
from scenes import evaluated_surface, select_only, world_positions
from test_overlay import drawn, gpu_ready  # noqa: F401 - the fixture

WIDTH, HEIGHT = 320, 240


def probe_module():
    return sys.modules[blender_env.MODULE].addon.ui.probe


def matrices(bpy, camera):
    view = np.array(camera.matrix_world.inverted())
    projection = np.array(camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=WIDTH, y=HEIGHT))
    return view, projection


def pixel_of(view, projection, point):
    h = projection @ view @ np.append(point, 1.0)
    return (h[0] / h[3] + 1) / 2 * WIDTH, (h[1] / h[3] + 1) / 2 * HEIGHT


@pytest.fixture
def probe_scene(bpy, scene):
    """A ball (the target) behind a tilted board (what is probed), a camera on them."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, location=(0.0, 0.0, -2.0))
    ball = bpy.context.object
    ball.name = "Ball"
    bpy.ops.mesh.primitive_plane_add(size=3.0, location=(0.3, 0.0, 0.0), rotation=(0.3, 0.0, 0.0))
    board = bpy.context.object
    board.name = "Board"
    bpy.ops.object.camera_add(location=(0.5, 0.4, 8.0), rotation=(0.05, -0.04, 0.0))
    camera = bpy.context.object
    scene.render.resolution_x, scene.render.resolution_y = WIDTH, HEIGHT
    scene.cursor.location = (0.0, 0.0, 0.0)
    select_only(bpy, board)
    bpy.context.view_layer.update()
    return ball, board, camera


@pytest.mark.parametrize("kind", ['PERSP', 'ORTHO'])
def test_the_ray_under_a_pixel_passes_through_what_projects_there(bpy, probe_scene, kind):
    _, _, camera = probe_scene
    camera.data.type = kind
    view, projection = matrices(bpy, camera)
    geometry = sys.modules[blender_env.MODULE].addon.drawing.geometry
    rng = np.random.default_rng(3)
    for point in rng.uniform(-2.0, 2.0, (20, 3)):
        origin, direction = geometry.mouse_ray(view, projection, (WIDTH, HEIGHT), pixel_of(view, projection, point))
        assert abs(np.linalg.norm(direction) - 1.0) < 1e-12
        off = (point - origin) - np.dot(point - origin, direction) * direction
        assert np.linalg.norm(off) < 1e-6 and np.dot(point - origin, direction) > 0


def _probe(bpy, ball, camera, mouse):
    addon = sys.modules[blender_env.MODULE].addon
    steps = addon.scene.surface.target_surface_steps(bpy.context, [ball], "CovarianceTree", {"leaf_size": 8}, "FACES")
    surfaces = addon.common.run_through(steps)
    view, projection = matrices(bpy, camera)
    return probe_module().probe(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), surfaces, [ball], view,
                                projection, (WIDTH, HEIGHT), mouse)


def test_the_probe_finds_the_surface_under_the_mouse_and_its_closest_point(bpy, probe_scene):
    ball, board, camera = probe_scene
    view, projection = matrices(bpy, camera)
    co, tris, _ = evaluated_surface(bpy, ball)
    corners = world_positions(board)
    for weights in ([0.5, 0.5, 0.0, 0.0], [0.2, 0.3, 0.4, 0.1], [0.1, 0.1, 0.1, 0.7]):
        on_board = np.asarray(weights) @ corners[[0, 1, 3, 2]]
        result = _probe(bpy, ball, camera, pixel_of(view, projection, on_board))
        assert result.on_surface
        np.testing.assert_allclose(result.point, on_board, atol=1e-4)  # the ray meets the board there
        closest, distance, _ = closest_on_mesh(result.point[None], co, tris)
        np.testing.assert_allclose(result.closest, closest[0], atol=1e-9)
        assert result.distance == pytest.approx(distance[0], abs=1e-9)


def test_off_every_surface_the_probe_uses_the_view_plane_through_the_cursor(bpy, probe_scene):
    ball, _, camera = probe_scene
    view, projection = matrices(bpy, camera)
    bpy.context.scene.cursor.location = (0.0, 0.0, 1.0)
    result = _probe(bpy, ball, camera, (3.0, HEIGHT - 3.0))  # a corner of the view: nothing there
    assert not result.on_surface
    forward = -np.linalg.inv(view)[:3, 2]
    assert abs(np.dot(result.point - np.array([0.0, 0.0, 1.0]), forward)) < 1e-9  # on that plane
    co, tris, _ = evaluated_surface(bpy, ball)
    assert result.distance == pytest.approx(closest_on_mesh(result.point[None], co, tris)[1][0], abs=1e-9)


def test_the_probe_looks_through_the_target_itself(bpy, probe_scene):
    ball, board, camera = probe_scene
    ball.location = (0.3, 0.0, 3.0)  # in front of the board now
    bpy.context.view_layer.update()
    view, projection = matrices(bpy, camera)
    behind = world_positions(board).mean(axis=0)
    result = _probe(bpy, ball, camera, pixel_of(view, projection, behind))
    assert result.on_surface
    np.testing.assert_allclose(result.point, behind, atol=1e-3)  # the board behind the ball


def test_the_probe_is_drawn_where_it_projects(bpy, probe_scene, gpu_ready):  # noqa: F811
    ball, board, camera = probe_scene
    view, projection = matrices(bpy, camera)
    result = _probe(bpy, ball, camera, pixel_of(view, projection, world_positions(board).mean(axis=0)))
    from mathutils import Matrix

    offscreen = sys.modules[blender_env.MODULE].addon.ui.offscreen
    pixels = offscreen.draw_pixels(WIDTH, HEIGHT, Matrix(view.tolist()), Matrix(projection.tolist()),
                                   lambda: probe_module().draw_probe(result, (WIDTH, HEIGHT)))
    ends = np.array([pixel_of(view, projection, p) for p in (result.point, result.closest,
                                                            (result.point + result.closest) / 2)])
    assert drawn(pixels, ends).all()
    assert not drawn(pixels, np.array([[5.0, 5.0], [WIDTH - 5.0, 5.0]])).any()


class Probing:
    """The probe operator's ``self`` for a click: its result, options and methods."""

    def __init__(self, bpy, result, target):
        cls = probe_module().CLOSEST_SURFACE_OT_probe
        self._cls, self.result, self.target, self.target_collection = cls, result, target, ""
        self.reports = []

    def report(self, kind, message):
        self.reports.append((kind, message))

    def __getattr__(self, name):
        found = getattr(self._cls, name)
        return found.__get__(self) if callable(found) else found


def test_a_click_places_the_cursor_and_ctrl_click_snaps_the_selection(bpy, probe_scene):
    ball, board, camera = probe_scene
    view, projection = matrices(bpy, camera)
    result = _probe(bpy, ball, camera, pixel_of(view, projection, world_positions(board)[0]))
    bpy.ops.ed.undo_push(message="before the probe")
    cursor = bpy.context.scene.cursor
    Probing(bpy, result, "Ball").click(bpy.context)
    np.testing.assert_allclose(np.array(cursor.location), result.closest, atol=1e-6)
    Probing(bpy, result, "Ball").click(bpy.context, shift=True)  # turned: its Z along the normal
    np.testing.assert_allclose(np.array(cursor.matrix)[:3, 2], result.normal, atol=1e-5)
    bpy.ops.ed.undo()
    bpy.ops.ed.undo()
    assert np.allclose(np.array(bpy.context.scene.cursor.location), 0.0)  # both moves undone
    # Ctrl+Click snaps the selected board with the panel's Snap Options.
    bpy.context.scene.closest_surface.offset = 0.1
    board = bpy.data.objects["Board"]
    Probing(bpy, result, "Ball").click(bpy.context, ctrl=True)
    co, tris, _ = evaluated_surface(bpy, bpy.data.objects["Ball"])
    distances = closest_on_mesh(world_positions(board), co, tris)[1]
    np.testing.assert_allclose(distances, 0.1, atol=1e-4)
    nothing = Probing(bpy, None, "Ball")
    nothing.click(bpy.context)
    assert nothing.reports == [({'WARNING'}, "Nothing of the target within reach under the mouse")]


def test_the_tool_is_in_the_toolbar_of_object_and_edit_mode_until_unregistered(bpy, scene):
    import addon_utils
    from bl_ui.space_toolsystem_toolbar import VIEW3D_PT_tools_active

    def ids(mode):
        found = []

        def walk(items):
            for item in items:
                if item is None or callable(item):
                    continue
                if isinstance(item, tuple) and not hasattr(item, "idname"):
                    walk(item)
                else:
                    found.append(item.idname)

        walk(VIEW3D_PT_tools_active._tools[mode])
        return found

    assert "closest_surface.probe" in ids('OBJECT') and "closest_surface.probe" in ids('EDIT_MESH')
    with pytest.raises(RuntimeError, match="Works in a 3D viewport"):
        bpy.ops.closest_surface.probe('INVOKE_DEFAULT', target="Nothing")
    addon_utils.disable(blender_env.MODULE, default_set=True)
    try:
        assert "closest_surface.probe" not in ids('OBJECT') + ids('EDIT_MESH')
        assert not hasattr(bpy.ops.closest_surface, "probe") or "probe" not in dir(bpy.ops.closest_surface)
    finally:
        addon_utils.enable(blender_env.MODULE, default_set=True)


def test_the_distance_label_is_written_beside_the_line(bpy, probe_scene, gpu_ready):  # noqa: F811
    ball, board, camera = probe_scene
    view, projection = matrices(bpy, camera)
    result = _probe(bpy, ball, camera, pixel_of(view, projection, world_positions(board).mean(axis=0)))
    label = probe_module().distance_label(bpy.context.scene, result)
    assert label.endswith(" m") and float(label.split()[0]) == pytest.approx(result.distance, rel=1e-4)
    from mathutils import Matrix

    offscreen = sys.modules[blender_env.MODULE].addon.ui.offscreen
    middle = pixel_of(view, projection, (result.point + result.closest) / 2)
    pixels = offscreen.draw_pixels(WIDTH, HEIGHT, Matrix(view.tolist()), Matrix(projection.tolist()),
                                   lambda: probe_module().draw_probe_label(result, label, lambda p: middle,
                                                                           (WIDTH, HEIGHT)))
    text = pixels[int(middle[1]) + 4:int(middle[1]) + 22, int(middle[0]) + 10:int(middle[0]) + 80, 3]
    assert (text > 0.1).any() and not (pixels[:, :int(middle[0]), 3] > 0.1).any()  # right of the line's middle


def test_the_modal_loop_follows_the_mouse_clicks_and_leaves(bpy, probe_scene, monkeypatch):
    import types

    ball, board, camera = probe_scene
    view, projection = matrices(bpy, camera)
    operator = Probing(bpy, None, "Ball")
    addon = sys.modules[blender_env.MODULE].addon
    operator._targets = [ball]
    operator._probe_surfaces = addon.common.run_through(addon.scene.surface.target_surface_steps(
        bpy.context, [ball], "CovarianceTree", {"leaf_size": 8}, "FACES"))
    operator._handles = ()
    status, redrawn, clicks = [], [], []
    context = types.SimpleNamespace(
        scene=bpy.context.scene, evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get,
        region=types.SimpleNamespace(width=WIDTH, height=HEIGHT),
        region_data=types.SimpleNamespace(view_matrix=view, window_matrix=projection),
        area=types.SimpleNamespace(tag_redraw=lambda: redrawn.append(True)),
        workspace=types.SimpleNamespace(status_text_set=status.append), screen=None)
    monkeypatch.setattr(operator, "click", lambda context, ctrl=False, shift=False: clicks.append((ctrl, shift)),
                        raising=False)

    def event(kind, value='PRESS', at=(0.0, 0.0), ctrl=False, shift=False):
        return types.SimpleNamespace(type=kind, value=value, mouse_region_x=at[0], mouse_region_y=at[1], ctrl=ctrl,
                                     shift=shift)

    at = pixel_of(view, projection, world_positions(board).mean(axis=0))
    assert operator.modal(context, event('MOUSEMOVE', 'NOTHING', at)) == {'RUNNING_MODAL'}
    assert operator.result.on_surface and redrawn
    assert operator.modal(context, event('LEFTMOUSE', at=at, shift=True)) == {'RUNNING_MODAL'}
    assert operator.modal(context, event('LEFTMOUSE', at=at, ctrl=True)) == {'RUNNING_MODAL'}
    assert clicks == [(False, True), (True, False)]
    assert operator.modal(context, event('WHEELUPMOUSE')) == {'PASS_THROUGH'}  # looking around
    assert operator.modal(context, event('RIGHTMOUSE')) == {'FINISHED'}
    assert status == [None]  # Blender's own status bar back
    assert probe_module().STATUS.startswith("Surface Probe:") and "Esc" in probe_module().STATUS
