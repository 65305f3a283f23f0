"""The overlay drawn offscreen through Mesa from a known camera, checked by pixels."""

import json

import numpy as np
import pytest

import blender_env
from scenes import addon, evaluated_surface, select_only, world_positions

WIDTH, HEIGHT = 160, 120


@pytest.fixture(scope="session")
def gpu_ready(bpy):
    """One tiny Workbench render switches the GPU on for the process (software OpenGL)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x = scene.render.resolution_y = 4
    bpy.ops.object.camera_add()
    scene.camera = bpy.context.object
    try:
        bpy.ops.render.render()
        import gpu

        gpu.types.GPUOffScreen(4, 4).free()
    except Exception as error:  # no Mesa: drawing cannot be tested here
        pytest.skip(f"headless GPU drawing unavailable ({error}); install libegl1 libegl-mesa0 libgl1-mesa-dri")


@pytest.fixture
def slab(bpy, scene, gpu_ready):
    """A 4 x 2 x 1 box as target, its tree built, overlay on at the root, and a top camera."""
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    box = bpy.context.object
    box.name = "Slab"
    box.scale = (4.0, 2.0, 1.0)
    bpy.ops.object.transform_apply(scale=True)
    settings = scene.closest_surface
    settings.target = box
    settings.leaf_size = 2
    assert bpy.ops.closest_surface.build_tree() == {'FINISHED'}
    bpy.ops.object.camera_add(location=(0.0, 0.0, 10.0), rotation=(0.0, 0.0, 0.0))
    camera = bpy.context.object
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = 6.0
    scene.render.resolution_x, scene.render.resolution_y = WIDTH, HEIGHT
    settings.overlay_depth = 0
    settings.overlay_line_width = 2.0
    settings.show_overlay = True
    return box, camera


def project(bpy, camera, points):
    """Pixel (column, row) of world points through the camera, as the GPU does."""
    view = np.array(camera.matrix_world.inverted())
    projection = np.array(camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=WIDTH, y=HEIGHT))
    h = np.c_[points, np.ones(len(points))] @ (projection @ view).T
    ndc = h[:, :2] / h[:, 3:]
    return np.stack([(ndc[:, 0] + 1) / 2 * WIDTH, (ndc[:, 1] + 1) / 2 * HEIGHT], axis=1)


def drawn(pixels, at, radius=2):
    """Whether anything was drawn within ``radius`` pixels of each (column, row)."""
    out = []
    for x, y in np.round(at).astype(int):
        patch = pixels[max(y - radius, 0):y + radius + 1, max(x - radius, 0):x + radius + 1, 3]
        out.append(bool((patch > 0.1).any()))
    return np.array(out)


def render(bpy, camera):
    return addon().ui.overlay.render_offscreen(bpy.context.scene, camera, WIDTH, HEIGHT)


def slab_box():
    """The slab's own box, corners (1, 8, 3) (bit k of a corner's index: high along axis
    k): the root box of its tree, whose principal axes are the slab's (4 x 2 x 1, all
    different) and which holds exactly its corners."""
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    return (np.where(bits, 1.0, -1.0) * [2.0, 1.0, 0.5])[None]


def box_edge_midpoints(corners):
    """Midpoints of the 12 edges of each box (k, 8, 3) -> (12k, 3): an edge joins two
    corners whose indices differ in one bit (bit k chooses the side along axis k)."""
    edges = np.array([(i, i | 1 << k) for i in range(8) for k in range(3) if not i >> k & 1])
    return ((corners[:, edges[:, 0]] + corners[:, edges[:, 1]]) / 2).reshape(-1, 3)


def test_root_box_edges_appear_where_they_project(bpy, slab):
    _, camera = slab
    pixels = render(bpy, camera)
    root = slab_box()
    assert drawn(pixels, project(bpy, camera, box_edge_midpoints(root))).all()
    # The box is hollow from above, and nothing is drawn well outside it.
    outside = np.abs(root[0, :, :2]).max(axis=0) + 0.3
    empty = project(bpy, camera, np.array([[0.0, 0.0, 0.0], [outside[0], outside[1], 0.0], [-outside[0], 0.0, 0.0]]))
    assert not drawn(pixels, empty).any()
    # Lines are blended (alpha, antialiasing): compare hue, not brightness.
    colour = pixels[pixels[:, :, 3] > 0.5][:, :3].mean(axis=0)
    expected = np.array(bpy.context.scene.closest_surface.overlay_box_colour[:3])
    np.testing.assert_allclose(colour / colour.max(), expected / expected.max(), atol=0.08)


@pytest.mark.parametrize("element", ['EDGES', 'POINTS'])
def test_the_tree_of_edges_or_points_is_drawn(bpy, slab, element):
    _, camera = slab
    bpy.context.scene.closest_surface.target_element = element
    assert bpy.ops.closest_surface.build_tree() == {'FINISHED'}
    surface = addon().scene.surface.cached_surface("Slab")
    assert surface.element == element
    # The root box of the slab's edges or corners is the slab's box too.
    assert drawn(render(bpy, camera), project(bpy, camera, box_edge_midpoints(slab_box()))).all()


def test_depth_setting_changes_what_is_drawn(bpy, slab):
    box, camera = slab
    settings = bpy.context.scene.closest_surface
    root = render(bpy, camera)[:, :, 3] > 0.1
    settings.overlay_depth = 2
    deeper = render(bpy, camera)[:, :, 3] > 0.1
    assert deeper.sum() > 0 and (root != deeper).sum() > 50
    # The bucket grid draws its occupied cells: at depth d the cubes of side 4 / 2**d
    # from the slab's low corner that hold a triangle's centroid.
    settings.structure, settings.leaf_size = 'BucketGrid', 1
    assert bpy.ops.closest_surface.build_tree() == {'FINISHED'}
    vertices, triangles, _ = evaluated_surface(bpy, box)
    size = 4.0 / 4
    cells = np.unique(np.minimum(np.floor((vertices[triangles].mean(axis=1) - [-2.0, -1.0, -0.5]) / size), 3), axis=0)
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    corners = [-2.0, -1.0, -0.5] + (cells[:, None, :] + bits[None]) * size
    assert len(corners) >= 2
    assert drawn(render(bpy, camera), project(bpy, camera, box_edge_midpoints(corners))).all()


def test_nothing_is_drawn_when_toggled_off(bpy, slab):
    _, camera = slab
    assert (render(bpy, camera)[:, :, 3] > 0.1).any()
    assert bpy.ops.closest_surface.overlay() == {'FINISHED'}
    assert not bpy.context.scene.closest_surface.show_overlay
    assert not (render(bpy, camera)[:, :, 3] > 0.1).any()
    assert not addon().ui.overlay.is_enabled()
    assert bpy.ops.closest_surface.overlay() == {'FINISHED'}
    assert addon().ui.overlay.is_enabled()


def test_match_lines_end_on_the_closest_points(bpy, slab):
    box, _ = slab
    # Side camera (looking along +y) so that lines from points beside the slab show.
    bpy.ops.object.camera_add(location=(0.0, -10.0, 0.0), rotation=(np.pi / 2, 0.0, 0.0))
    side = bpy.context.object
    side.data.type = 'ORTHO'
    side.data.ortho_scale = 8.0
    bpy.ops.mesh.primitive_plane_add(size=0.1, location=(3.2, 0.0, 1.5))
    probe = bpy.context.object
    settings = bpy.context.scene.closest_surface
    settings.overlay_show_tree = False
    select_only(bpy, probe)
    assert bpy.ops.closest_surface.measure(target="Slab") == {'FINISHED'}
    pixels = render(bpy, side)
    # The probe's corners are nearest to the slab's top-right edge at (2, y, 0.5).
    closest = np.array([[2.0, 0.0, 0.5]])
    start = np.array([[3.2, 0.0, 1.5]])
    assert drawn(pixels, project(bpy, side, closest)).all()
    midway = project(bpy, side, (closest + start) / 2)
    assert drawn(pixels, midway).all()
    assert not drawn(pixels, project(bpy, side, np.array([[-2.5, 0.0, -1.5]]))).any()
    # The dot at the closest point is white.
    x, y = np.round(project(bpy, side, closest)[0]).astype(int)
    assert pixels[y - 1:y + 2, x - 1:x + 2, :3].max() > 0.9


def test_overlay_follows_the_object_transform(bpy, slab):
    box, camera = slab
    root = slab_box()
    box.location.x += 0.3
    bpy.context.view_layer.update()
    pixels = render(bpy, camera)
    assert drawn(pixels, project(bpy, camera, box_edge_midpoints(root) + [0.3, 0.0, 0.0])).all()
    # Where the left end of the box was, nothing is drawn any more.
    left = root[0, :, 0].min()
    assert not drawn(pixels, project(bpy, camera, np.array([[left + 0.1, 0.0, 0.0]])), radius=1).any()


def test_overlay_redraws_a_refitted_tree(bpy, slab):
    box, camera = slab
    render(bpy, camera)
    structure = addon().scene.surface.cached_surface("Slab").structure
    corner = max(box.data.vertices, key=lambda v: v.co.x + v.co.y + v.co.z)
    corner.co.x, corner.co.y = 2.8, 1.6  # one of eight vertices: the tree is refitted
    box.data.update()
    bpy.context.view_layer.update()
    assert bpy.ops.closest_surface.build_tree() == {'FINISHED'}
    assert addon().scene.surface.cached_surface("Slab").structure is structure
    root = structure.node_boxes(0)
    assert root[0, :, 0].max() >= corner.co.x and root[0, :, 1].max() >= corner.co.y
    pixels = render(bpy, camera)
    assert drawn(pixels, project(bpy, camera, box_edge_midpoints(root))).all()


def test_worst_spots_are_marked_and_labelled(bpy, slab):
    _, camera = slab
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=9, y_subdivisions=5, size=3.0, location=(0.0, 0.0, 0.9))
    probe = bpy.context.object
    probe.name = "Probe"
    probe.data.vertices[7].co.z += 0.6  # two vertices stand out
    probe.data.vertices[30].co.z += 0.4
    select_only(bpy, probe)
    assert bpy.ops.closest_surface.measure(target="Slab", worst_count=2, worst_radius=0.5) == {'FINISHED'}
    summary = json.loads(bpy.context.scene.closest_surface.last_measure)
    worst = [s["position"] for s in summary["worst"]]
    np.testing.assert_allclose(worst, world_positions(probe)[[7, 30]], atol=1e-6)
    settings = bpy.context.scene.closest_surface
    settings.overlay_show_tree = settings.overlay_show_matches = False
    pixels = render(bpy, camera)
    at = project(bpy, camera, np.array(worst))
    assert drawn(pixels, at).all()  # the crosses
    colour = pixels[pixels[:, :, 3] > 0.5][:, :3].mean(axis=0)
    assert colour[0] > colour[1] and colour[2] > colour[1]  # in the spots' pink
    for x, y in at:  # each label to the right of its cross
        label = pixels[int(y) + 2:int(y) + 22, int(x) + 10:int(x) + 60, 3]
        assert (label > 0.1).sum() > 20
    settings.overlay_show_spots = False
    assert not (render(bpy, camera)[:, :, 3] > 0.1).any()


def test_handlers_and_batches_are_gone_after_unregister(bpy, slab):
    import addon_utils

    _, camera = slab
    render(bpy, camera)
    overlay = addon().ui.overlay
    assert overlay.is_enabled() and overlay._state["batches"]
    addon_utils.disable(blender_env.MODULE, default_set=True)
    try:
        assert overlay._state["handle"] is None and overlay._state["batches"] is None
        assert not addon().state.shown.matches()
        handler_modules = {getattr(h, "__module__", "") for name in ("load_pre", "load_post", "undo_pre", "undo_post", "redo_post")
                           for h in getattr(bpy.app.handlers, name)}
        assert not any("closest_surface" in m for m in handler_modules)
    finally:
        addon_utils.enable(blender_env.MODULE, default_set=True)


def test_loading_a_file_removes_the_handler_and_toggling_meanwhile_is_safe(bpy, slab, tmp_path):
    path = tmp_path / "off.blend"
    settings = bpy.context.scene.closest_surface
    settings.show_overlay = False
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    settings.show_overlay = True
    assert addon().ui.overlay.is_enabled()
    errors = []

    @bpy.app.handlers.persistent
    def toggle_during_load(*_args):
        try:
            bpy.ops.closest_surface.overlay()
            bpy.context.scene.closest_surface.show_overlay = False
        except Exception as error:  # noqa: BLE001 - the test reports it
            errors.append(error)

    bpy.app.handlers.load_post.append(toggle_during_load)
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path))
    finally:
        bpy.app.handlers.load_post.remove(toggle_during_load)
    assert not errors
    assert not addon().ui.overlay.is_enabled()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert not addon().ui.overlay.is_enabled()
