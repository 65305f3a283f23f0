"""Deviation maps in Blender: signed measure, Hausdorff, heatmap colours, legend pixels,
selection beyond a tolerance, CSV and JSON export, and the command line."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oracle import closest_on_mesh, closest_on_triangles, hausdorff_samples
from scenes import (addon, edit_with_selection, evaluated_surface, float32_tolerance, geometry_nodes, select_only,
                    world_positions)
from scenes import assert_cancelled

ROOT = Path(__file__).resolve().parents[2]


def ball_and_probe(bpy, ball_scale=(1.0, 1.0, 1.0)):
    """Target: a UV sphere of radius 1; source: a cube of points straddling its surface."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=48, ring_count=24)
    bpy.context.object.name = "Ball"
    bpy.context.object.scale = ball_scale
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=12, y_subdivisions=12, size=2.6, location=(0.0, 0.0, 0.3))
    probe = bpy.context.object
    probe.name = "Probe"
    select_only(bpy, probe)
    return bpy.data.objects["Ball"], probe


def oracle(bpy, probe, target):
    co, tris, _ = evaluated_surface(bpy, target)
    points = world_positions(probe)
    closest, distances, indices = closest_on_mesh(points, co, tris)
    return points, closest, distances, indices, co, tris


# A mirrored ball is the same ball, but its triangles wind the other way in world space.
@pytest.mark.parametrize("ball_scale", [(1.0, 1.0, 1.0), (-1.0, 1.0, 1.0)], ids=["plain", "mirrored"])
def test_signed_measure_and_hausdorff(bpy, scene, ball_scale):
    ball, probe = ball_and_probe(bpy, ball_scale)
    points, _, distances, _, co, tris = oracle(bpy, probe, ball)
    inner = 0.995 * np.cos(np.pi / 48)  # the faceted sphere lies between this and 1
    radius = np.linalg.norm(points, axis=1)
    decided = (radius < inner * 0.99) | (radius > 1.0)
    for method in ("pseudonormal", "winding_number"):
        assert bpy.ops.closest_surface.measure(target="Ball", use_signed=True, sign_method=method,
                                               use_hausdorff=True) == {'FINISHED'}
        stored = np.array([d.value for d in probe.data.attributes["surface_distance"].data])
        np.testing.assert_array_equal((stored < 0)[decided], (radius < 1.0)[decided])
        np.testing.assert_allclose(np.abs(stored), distances, rtol=1e-5, atol=1e-6)
    summary = json.loads(bpy.context.scene.closest_surface.last_measure)
    assert summary["signed"] and summary["sign_method"] == "winding_number"
    pco, ptris, _ = evaluated_surface(bpy, probe)
    samples_probe = np.vstack([pco, pco[ptris].mean(axis=1)])
    samples_ball = np.vstack([co, co[tris].mean(axis=1)])
    forward = closest_on_mesh(samples_probe, co, tris)[1].max()
    backward = closest_on_mesh(samples_ball, pco, ptris)[1].max()
    h = summary["hausdorff"]["Probe"]
    assert h["forward"] == pytest.approx(forward, rel=1e-5)
    assert h["backward"] == pytest.approx(backward, rel=1e-5)
    assert h["symmetric"] == pytest.approx(max(forward, backward), rel=1e-5)
    assert "Hausdorff 'Probe'" in bpy.context.scene.closest_surface.last_report


def test_hausdorff_subdivisions_narrow_the_range(bpy, scene):
    ball, probe = ball_and_probe(bpy)
    co, tris, _ = evaluated_surface(bpy, ball)
    pco, ptris, _ = evaluated_surface(bpy, probe)
    previous = None
    for n in (1, 4):
        assert bpy.ops.closest_surface.measure(target="Ball", use_hausdorff=True, hausdorff_subdivisions=n) == {'FINISHED'}
        h = json.loads(scene.closest_surface.last_measure)["hausdorff"]["Probe"]
        samples_probe, covering_probe = hausdorff_samples(pco, ptris, n)
        samples_ball, covering_ball = hausdorff_samples(co, tris, n)
        forward = closest_on_mesh(samples_probe, co, tris)[1].max()
        backward = closest_on_mesh(samples_ball, pco, ptris)[1].max()
        assert h["subdivisions"] == n
        assert h["forward"] == pytest.approx(forward, rel=1e-5) and h["backward"] == pytest.approx(backward, rel=1e-5)
        assert h["forward_bound"] == pytest.approx(forward + covering_probe, rel=1e-5)
        assert h["backward_bound"] == pytest.approx(backward + covering_ball, rel=1e-5)
        assert h["symmetric_bound"] == max(h["forward_bound"], h["backward_bound"])
        nearest = (closest_on_mesh(samples_probe, co, tris)[1].min(), closest_on_mesh(samples_ball, pco, ptris)[1].min())
        assert h["closest_approach"] == pytest.approx(min(nearest), rel=1e-5, abs=1e-6)
        assert h["closest_approach_bound"] == pytest.approx(
            max(0.0, nearest[0] - covering_probe, nearest[1] - covering_ball), rel=1e-5, abs=1e-6)
        if previous is not None:  # the denser samples' range lies within the sparser one's
            assert previous["symmetric"] <= h["symmetric"] <= h["symmetric_bound"] < previous["symmetric_bound"]
        previous = h
    report = scene.closest_surface.last_report
    assert f"between the surfaces themselves at most {h['symmetric_bound']:.6g} m" in report
    assert f"closest approach {h['closest_approach']:.6g} m (at least {h['closest_approach_bound']:.6g} m)" in report


@pytest.mark.parametrize("signed", [False, True])
def test_heatmap_colours_follow_the_ramp(bpy, scene, signed):
    ball, probe = ball_and_probe(bpy)
    assert bpy.ops.closest_surface.measure(target="Ball", use_heatmap=True, use_signed=signed) == {'FINISHED'}
    stored = np.array([d.value for d in probe.data.attributes["surface_distance"].data])
    attribute = probe.data.color_attributes["surface_distance_color"]
    assert attribute.domain == 'POINT' and attribute.data_type == 'FLOAT_COLOR'
    assert probe.data.color_attributes.active_color.name == "surface_distance_color"
    colours = np.array([d.color[:] for d in attribute.data])
    texture = addon().scene.heatmap.ramp_texture(signed)
    # The brute-force distances, signed as measured (the signs are checked above).
    _, _, distances, _, _, _ = oracle(bpy, probe, ball)
    np.testing.assert_allclose(np.abs(stored), distances, rtol=1e-6, atol=1e-6)
    if signed:
        distances = np.where(stored < 0, -distances, distances)
    reach = np.abs(distances).max()
    low, high = (-reach, reach) if signed else (0.0, distances.max())
    expected = np.array([texture.color_ramp.evaluate(float((d - low) / (high - low)))[:] for d in distances])
    np.testing.assert_allclose(colours, expected, atol=2e-3)
    summary = json.loads(bpy.context.scene.closest_surface.last_measure)
    counts, edges = np.histogram(distances, bins=20, range=(low, high))
    assert summary["histogram"]["counts"] == counts.tolist()


def test_fixed_range_and_clamp(bpy, scene):
    ball, probe = ball_and_probe(bpy)
    bpy.ops.closest_surface.measure(target="Ball", use_heatmap=True, heatmap_range='FIXED',
                                    heatmap_min=0.0, heatmap_max=0.2, heatmap_clamp=False)
    stored = np.array([d.value for d in probe.data.attributes["surface_distance"].data])
    colours = np.array([d.color[:] for d in probe.data.color_attributes["surface_distance_color"].data])
    np.testing.assert_allclose(colours[stored > 0.2], [[0.5, 0.5, 0.5, 1.0]] * int((stored > 0.2).sum()), atol=1e-6)
    for use_heatmap in (True, False):  # the range also spans the histogram
        with pytest.raises(RuntimeError, match="Range Max must be above Range Min"):
            bpy.ops.closest_surface.measure(target="Ball", use_heatmap=use_heatmap, heatmap_range='FIXED',
                                            heatmap_min=0.5, heatmap_max=0.5)


def test_select_beyond_tolerance(bpy, scene):
    ball, probe = ball_and_probe(bpy)
    _, _, distances, _, _, _ = oracle(bpy, probe, ball)
    bpy.ops.closest_surface.measure(target="Ball", use_select_beyond=True, tolerance=0.3)
    selected = np.array([v.select for v in probe.data.vertices])
    np.testing.assert_array_equal(selected, distances > 0.3)
    assert json.loads(bpy.context.scene.closest_surface.last_measure)["selected_beyond_tolerance"] == int((distances > 0.3).sum())


@pytest.mark.parametrize("mode", ['OBJECT', 'EDIT'])
def test_closest_points_stored_in_the_objects_own_space(bpy, scene, mode):
    ball, probe = ball_and_probe(bpy)
    probe.rotation_euler, probe.scale = (0.3, -0.2, 0.5), (1.2, 0.8, -1.0)  # mirrored too
    bpy.context.view_layer.update()
    points, closest, distances, _, _, _ = oracle(bpy, probe, ball)
    chosen = np.arange(len(points)) % 3 != 0 if mode == 'EDIT' else np.ones(len(points), dtype=bool)
    if mode == 'EDIT':
        edit_with_selection(bpy, probe, np.flatnonzero(chosen))
    assert bpy.ops.closest_surface.measure(target="Ball", use_store_closest=True) == {'FINISHED'}
    if mode == 'EDIT':
        bpy.ops.object.mode_set(mode='OBJECT')
    stored = np.array([d.vector[:] for d in probe.data.attributes["surface_closest"].data])
    matrix = np.array(probe.matrix_world)
    world = stored @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(world[chosen], closest[chosen], atol=float32_tolerance(closest))
    # Not measured: their own positions, so that moving there leaves them in place.
    own = np.array([v.co[:] for v in probe.data.vertices])
    np.testing.assert_array_equal(stored[~chosen], own[~chosen])


@pytest.mark.parametrize("how", ["operator", "edit mode", "command line"])
def test_offsets_stored_in_world_axes(bpy, scene, how):
    ball, probe = ball_and_probe(bpy)
    probe.rotation_euler, probe.scale = (0.3, -0.2, 0.5), (1.2, 0.8, -1.0)  # turned and mirrored
    ball.location = (0.1, 0.0, 0.2)
    bpy.context.view_layer.update()
    points, closest, _, _, _, _ = oracle(bpy, probe, ball)
    chosen = np.arange(len(points)) % 4 != 1 if how == "edit mode" else np.ones(len(points), dtype=bool)
    if how == "edit mode":
        edit_with_selection(bpy, probe, np.flatnonzero(chosen))
    if how == "command line":
        assert addon().ui.command_line.run(["measure", "--source", "Probe", "--target", "Ball", "--store-offset"]) == 0
    else:
        assert bpy.ops.closest_surface.measure(target="Ball", use_store_offset=True) == {'FINISHED'}
        if how == "edit mode":
            bpy.ops.object.mode_set(mode='OBJECT')
    stored = np.array([d.vector[:] for d in probe.data.attributes["surface_offset"].data])
    np.testing.assert_allclose(stored[chosen], (points - closest)[chosen], atol=float32_tolerance(closest))
    assert np.isnan(stored[~chosen]).all()


def test_geometry_nodes_snap_by_the_stored_closest_points(bpy, scene):
    ball, probe = ball_and_probe(bpy)
    probe.rotation_euler = (0.3, -0.2, 0.5)
    bpy.context.view_layer.update()
    _, closest, _, _, _, _ = oracle(bpy, probe, ball)
    assert bpy.ops.closest_surface.measure(target="Ball", use_store_closest=True) == {'FINISHED'}
    links, given, result, place, named = geometry_nodes(
        bpy, probe, "Snap", "GeometryNodeSetPosition", "GeometryNodeInputNamedAttribute")
    named.data_type, named.inputs["Name"].default_value = 'FLOAT_VECTOR', "surface_closest"
    links.new(given.outputs[0], place.inputs["Geometry"])
    links.new(named.outputs["Attribute"], place.inputs["Position"])
    links.new(place.outputs["Geometry"], result.inputs[0])
    snapped, _, _ = evaluated_surface(bpy, probe)
    np.testing.assert_allclose(snapped, closest, atol=float32_tolerance(closest))


def test_closest_points_need_a_scale(bpy, scene):
    _, probe = ball_and_probe(bpy)
    probe.scale = (1.0, 0.0, 1.0)
    bpy.context.view_layer.update()
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Ball", use_store_closest=True),
                     "'Probe' has a zero scale: its own space cannot hold the closest points")
    assert bpy.ops.closest_surface.measure(target="Ball") == {'FINISHED'}


def test_legend_and_histogram_drawn_offscreen(bpy, scene):
    ball, probe = ball_and_probe(bpy)
    bpy.ops.closest_surface.measure(target="Ball", use_heatmap=True)
    legend = addon().ui.legend
    data = legend.current()
    assert data is not None and legend._state["handle"] is not None
    addon().ui.offscreen.enable_gpu(bpy.context.scene)
    pixels = legend.render_offscreen(data, 400, 360)
    (bx0, by0, bx1, by1), (hx0, hy0, hx1, hy1) = legend.layout(400, 360)
    middle = (bx0 + bx1) // 2
    np.testing.assert_allclose(pixels[by0 + 1, middle, :3], data.lut[0, :3], atol=0.03)
    np.testing.assert_allclose(pixels[by1 - 2, middle, :3], data.lut[-1, :3], atol=0.03)
    background = pixels[5, 399, :3]
    # The tallest histogram bin reaches the top of the histogram area; empty bins draw nothing.
    width = (hx1 - hx0) / len(data.counts)
    tallest = int(np.argmax(data.counts))
    column = int(hx0 + (tallest + 0.5) * width)
    assert np.abs(pixels[hy1 - 3, column, :3] - background).max() > 0.1
    for i in np.flatnonzero(data.counts == 0):
        assert np.abs(pixels[hy0 + 2, int(hx0 + (i + 0.5) * width), :3] - background).max() < 0.02
    # Labels (text) are drawn to the right of the bar.
    assert np.abs(pixels[by0:by1, bx1 + 6:bx1 + 60, :3] - background).max() > 0.3


def test_export_csv_and_json_match_the_oracle(bpy, scene, tmp_path):
    ball, probe = ball_and_probe(bpy)
    points, closest, distances, _, co, tris = oracle(bpy, probe, ball)
    bpy.ops.closest_surface.measure(target="Ball")
    assert bpy.ops.closest_surface.export_measurement(filepath=str(tmp_path / "probe.csv")) == {'FINISHED'}
    check_csv(tmp_path / "probe.csv", points, closest, distances, co, tris)
    record = json.loads((tmp_path / "probe.json").read_text())
    assert record["schema"] == 1 and record["operator"] == "closest_surface.measure"
    summary = record["statistics"]
    assert summary["count"] == len(distances) and summary["max"] == pytest.approx(distances.max(), rel=1e-6)


def check_csv(path, points, closest, distances, co, tris):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(points)
    got = np.array([[float(r[k]) for k in ("x", "y", "z", "closest_x", "closest_y", "closest_z", "distance")] for r in rows])
    assert [int(r["index"]) for r in rows] == list(range(len(points)))
    np.testing.assert_allclose(got[:, :3], points, atol=1e-6)
    np.testing.assert_allclose(got[:, 3:6], closest, atol=1e-5)
    np.testing.assert_allclose(got[:, 6], distances, rtol=1e-5, atol=1e-6)
    # Each row's triangle lies at its distance (at ties any of the tied triangles will do).
    tri = np.array([int(r["triangle"]) for r in rows])
    corners = co[tris[tri]]
    _, own_sq = closest_on_triangles(points, corners[:, 0], corners[:, 1], corners[:, 2])
    np.testing.assert_allclose(np.sqrt(own_sq), distances, rtol=1e-5, atol=1e-6)


def test_command_line_writes_csv_json_and_legend(bpy, scene, tmp_path):
    ball, probe = ball_and_probe(bpy)
    points, closest, distances, indices, _, _ = oracle(bpy, probe, ball)
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    out = tmp_path / "deviation.csv"
    run = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "blender.py"), "-b", str(path), "-c", "closest_surface", "measure",
         "--source", "Probe", "--target", "Ball", "--signed", "--heatmap", "--csv", str(out),
         "--legend", str(tmp_path / "legend.png"), "--json", str(tmp_path / "result.json"), "--store-closest",
         "--hausdorff", "--hausdorff-subdivisions", "2", "--save", str(tmp_path / "measured.blend")],
        capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stderr
    with open(out) as f:
        rows = list(csv.DictReader(f))
    np.testing.assert_allclose(np.abs([float(r["distance"]) for r in rows]), distances, rtol=1e-5, atol=1e-6)
    # The summary beside the CSV and --json's are one schema: the record with its statistics.
    beside, result = (json.loads((tmp_path / name).read_text()) for name in ("deviation.json", "result.json"))
    assert beside["schema"] == result["schema"] == 1 and result["command"] == "measure" and result["status"] == "ok"
    assert beside["statistics"] == result["statistics"] and beside["statistics"]["signed"] is True
    statistics = result["statistics"]
    assert statistics["count"] == len(distances)
    h = statistics["hausdorff"]["Probe"]
    assert h["subdivisions"] == 2 and h["symmetric"] < h["symmetric_bound"]
    image = bpy.data.images.load(str(tmp_path / "legend.png"))
    assert tuple(image.size) == (400, 360)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "measured.blend"))
    stored = np.array([d.vector[:] for d in bpy.data.objects["Probe"].data.attributes["surface_closest"].data])
    matrix = np.array(bpy.data.objects["Probe"].matrix_world)
    np.testing.assert_allclose(stored @ matrix[:3, :3].T + matrix[:3, 3], closest, atol=float32_tolerance(closest))


def test_tolerance_bands_in_scene_units_and_offset_components(bpy, scene, tmp_path):
    ball, probe = ball_and_probe(bpy)
    points, closest, distances, _, _, _ = oracle(bpy, probe, ball)
    scene.unit_settings.system = 'METRIC'
    scene.unit_settings.scale_length = 1.0
    assert bpy.ops.closest_surface.measure(target="Ball", bands="0.05, 250 mm, 1") == {'FINISHED'}
    summary = json.loads(scene.closest_surface.last_measure)
    for band, tolerance in zip(summary["bands"], (0.05, 0.25, 1.0)):
        assert band["tolerance"] == pytest.approx(tolerance, rel=1e-6)
        assert band["count"] == int((np.abs(distances) <= tolerance).sum())
    assert bpy.ops.closest_surface.export_measurement(filepath=str(tmp_path / "probe.csv")) == {'FINISHED'}
    with open(tmp_path / "probe.csv") as f:
        rows = list(csv.DictReader(f))
    offsets = np.array([[float(r[k]) for k in ("dx", "dy", "dz")] for r in rows])
    np.testing.assert_allclose(offsets, points - closest, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), distances, rtol=1e-5, atol=1e-6)
    with pytest.raises(RuntimeError, match="Tolerance Bands: 'wide' is not a length"):
        bpy.ops.closest_surface.measure(target="Ball", bands="0.1, wide")
    with pytest.raises(RuntimeError, match="Tolerance Bands: '-1' is not a finite length >= 0"):
        bpy.ops.closest_surface.measure(target="Ball", bands="0.1, -1")
