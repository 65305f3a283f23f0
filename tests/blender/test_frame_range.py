"""Measuring over a frame range: an animated target (transform, shape key, armature, and
a frame whose topology changes), each frame checked against brute force on that
frame's evaluated geometry."""

import csv
import json
import sys

import numpy as np
import pytest

import blender_env
from oracle import closest_on_mesh
from scenes import addon, animated_scene, assert_cancelled, evaluated_surface, key_frames, world_positions
from scenes import constant_keys

# What changes at each frame (keys are constant between frames), and how the target's
# structure must follow it.
STORY = {
    1: "built",
    2: "moved",      # the target's location only (its rig is its child)
    3: "kept",       # nothing changes (the queries move as at frame 2)
    4: "refitted",   # the shape key's value
    5: "refitted",   # the armature's bone turns
    6: "built",      # a subdivision level: other triangles
    7: "built",      # the level back
    8: "moved",      # the target turns about its own axis: its queries move (exactly, see TransformedStructure)
    9: "kept",       # nothing changes
}


def oracle_frames(bpy, body, cloth, frames, signed=False):
    """Brute force at each frame: (frames, n) distances and (frames, n) signs' geometry."""
    scene, rows = bpy.context.scene, []
    back = scene.frame_current
    for frame in frames:
        scene.frame_set(frame)
        co, tris, _ = evaluated_surface(bpy, body)
        points = world_positions(cloth)
        rows.append((points, *closest_on_mesh(points, co, tris), co, tris))
    scene.frame_set(back)
    return rows


@pytest.mark.parametrize("structure", ["CovarianceTree", "SphereOctree"])
def test_each_frame_equals_brute_force_on_that_frames_geometry(bpy, scene, structure):
    body, cloth = animated_scene(bpy)
    measure = sys.modules[blender_env.MODULE].addon.operators.measure
    before = np.array([v.co[:] for v in cloth.data.vertices])
    bpy.ops.ed.undo_push(message="animated scene")
    bpy.ops.closest_surface.measure('EXEC_DEFAULT', True, target="Body", structure=structure, use_frame_range=True,
                                    use_keep_frames=True, worst_count=3)
    assert scene.frame_current == 3  # back where it was
    series = measure.last_measurement["series"]
    frames = list(range(1, 10))
    assert series.frames == frames
    expected = oracle_frames(bpy, body, cloth, frames)
    for k, (points, _, distances, _, co, _) in enumerate(expected):
        size = np.abs(co).max()
        np.testing.assert_allclose(series.distances[k], distances, rtol=0, atol=1e-12 * size, err_msg=f"frame {k + 1}")
    updates = [s["target_update"] for s in series.summaries]
    assert updates == [STORY[f] for f in frames]
    # Stored on the cloth: each vertex's largest distance over the frames (float32).
    stacked = np.array([distances for _, _, distances, _, _, _ in expected])
    worst = np.empty(len(cloth.data.vertices), dtype=np.float32)
    cloth.data.attributes["surface_distance"].data.foreach_get("value", worst)
    np.testing.assert_array_equal(worst, stacked.max(axis=0).astype(np.float32))
    summary = measure.last_measurement["summary"]
    magnitude = stacked.max(axis=1)
    assert summary["frame_range"]["worst_frame"] == frames[int(np.argmax(magnitude))]
    assert summary["frame_range"]["worst_distance"] == pytest.approx(magnitude.max(), abs=1e-12)
    assert summary["max"] == pytest.approx(stacked.max(), abs=1e-12)
    for spot in summary["worst"]:  # each spot at its vertex's worst frame, with where it was then
        frame = spot["frame"]
        points = expected[frame - 1][0]
        assert spot["distance"] == pytest.approx(stacked[frame - 1, spot["index"]], abs=1e-12)
        np.testing.assert_allclose(spot["position"], points[spot["index"]], atol=1e-12)
    # The cloth's mesh is as it was, and undo takes the attribute away again.
    np.testing.assert_array_equal(np.array([v.co[:] for v in cloth.data.vertices]), before)
    bpy.ops.ed.undo()
    assert "surface_distance" not in bpy.data.objects["Cloth"].data.attributes
    assert bpy.context.scene.frame_current == 3


def test_signed_frames_find_the_frames_inside_and_the_deepest(bpy, scene):
    body, cloth = animated_scene(bpy)
    measure = sys.modules[blender_env.MODULE].addon.operators.measure
    bpy.ops.closest_surface.measure(target="Body", use_frame_range=True, use_signed=True, use_select_beyond=True,
                                    tolerance=0.05, frame_start=2, frame_end=8, frame_step=3, use_keep_frames=True)
    frames = [2, 5, 8]
    series = measure.last_measurement["series"]
    assert series.frames == frames
    inside = []
    for k, (points, closest, distances, _, co, tris) in enumerate(oracle_frames(bpy, body, cloth, frames)):
        # Inside the closed body: an odd number of crossings along +x (the mesh is closed).
        signs = np.where(_inside(points, co, tris), -1.0, 1.0)
        np.testing.assert_allclose(series.distances[k], signs * distances, rtol=0, atol=1e-12 * np.abs(co).max())
        if (signs * distances).min() < -0.05:
            inside.append(frames[k])
    overview = measure.last_measurement["summary"]["frame_range"]
    assert overview["frames_inside"] == inside and inside  # the cloth goes into the body at frame 5
    assert overview["deepest_frame"] == frames[int(np.argmin(series.distances.min(axis=1)))]
    worst = np.empty(len(cloth.data.vertices), dtype=np.float32)
    cloth.data.attributes["surface_distance"].data.foreach_get("value", worst)
    np.testing.assert_array_equal(worst, series.distances.min(axis=0).astype(np.float32))


def _inside(points, co, tris):
    """Ray parity along +x (Moller-Trumbore), for points off the surface."""
    a, b, c = co[tris[:, 0]], co[tris[:, 1]], co[tris[:, 2]]
    direction = np.array([1.0, 0.0, 0.0])
    e1, e2 = b - a, c - a
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    inside = []
    for p in points:
        s = p - a
        u = np.einsum("ij,ij->i", s, h) / det
        q = np.cross(s, e1)
        v = q @ direction / det
        t = np.einsum("ij,ij->i", e2, q) / det
        hits = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (np.abs(det) > 1e-14)
        inside.append(hits.sum() % 2 == 1)
    return np.array(inside)


def test_frame_range_exports_a_row_per_frame_and_every_frame(bpy, scene, tmp_path):
    animated_scene(bpy)
    measure = sys.modules[blender_env.MODULE].addon.operators.measure
    bpy.ops.closest_surface.measure(target="Body", use_frame_range=True, frame_start=1, frame_end=4,
                                    use_keep_frames=True)
    written = measure.write_measurement(tmp_path / "m.csv")
    assert [p.name for p in written] == ["m.csv", "m_frames.csv", "m.json"]
    series = measure.last_measurement["series"]
    rows = list(csv.DictReader((tmp_path / "m_frames.csv").open()))
    assert [int(r["frame"]) for r in rows] == [1, 2, 3, 4]
    for row, distances in zip(rows, series.distances):
        assert float(row["max"]) == distances.max() and row["target_update"] in STORY.values()
    vertices = list(csv.DictReader((tmp_path / "m.csv").open()))
    for row in vertices:  # each vertex at its worst frame
        frame = int(row["frame"])
        assert float(row["distance"]) == series.distances[frame - 1, int(row["index"])]
        assert float(row["distance"]) == series.distances[:, int(row["index"])].max()
    record = json.loads((tmp_path / "m.json").read_text())
    assert [f["frame"] for f in record["statistics"]["frames"]] == [1, 2, 3, 4]
    measure.write_frame_distances(tmp_path / "f.npz")
    stored = np.load(tmp_path / "f.npz")
    np.testing.assert_array_equal(stored["frames"], [1, 2, 3, 4])
    np.testing.assert_array_equal(stored["distances"], series.distances)
    assert list(stored["sources"]) == ["Cloth"] and (stored["source"] == 0).all()
    np.testing.assert_array_equal(stored["index"], np.arange(len(bpy.data.objects["Cloth"].data.vertices)))


@pytest.mark.parametrize("options, message", [
    ({"frame_start": 5, "frame_end": 2}, r"End \(2\) is before Start \(5\)"),
    ({"frame_step": 0}, "Step is 0"),
    ({"use_hausdorff": True}, "Hausdorff is for one frame"),
    ({"use_store_closest": True}, "Store Closest Points is for one frame"),
    ({"use_store_offset": True}, "Store Offsets is for one frame"),
])
def test_what_a_frame_range_cannot_do_is_refused_and_changes_nothing(bpy, scene, options, message):
    animated_scene(bpy)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Body", use_frame_range=True, **options),
                     message)
    assert scene.frame_current == 3


def test_a_frame_range_in_edit_mode_is_refused(bpy, scene):
    _, cloth = animated_scene(bpy)
    bpy.context.view_layer.objects.active = cloth
    bpy.ops.object.mode_set(mode='EDIT')
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Body", use_frame_range=True),
                     "Frame Range measures in Object Mode")
    bpy.ops.object.mode_set(mode='OBJECT')


def test_a_failure_part_way_puts_the_frame_back_and_writes_nothing(bpy, scene):
    body, cloth = animated_scene(bpy)
    # At frame 6 the body collapses to a point: a zero scale has no surface.
    key_frames(body, "scale", [(1, 1.0), (6, 0.0), (7, 1.0)], index=1)
    key_frames(body, "scale", [(1, 1.0), (6, 0.0), (7, 1.0)], index=0)
    key_frames(body, "scale", [(1, 1.0), (6, 0.0), (7, 1.0)], index=2)
    constant_keys(body.animation_data.action)
    assert_cancelled(bpy, lambda: bpy.ops.closest_surface.measure(target="Body", use_frame_range=True),
                     "zero scale")
    assert scene.frame_current == 3 and "surface_distance" not in cloth.data.attributes


def test_frames_on_the_command_line_gate_over_every_frame(bpy, scene, tmp_path, capfd):
    animated_scene(bpy)
    command_line = addon().ui.command_line
    measure = addon().operators.measure
    out = tmp_path / "r.json"
    status = command_line.run(["measure", "--target", "Body", "--frames", "1:8:2", "--json", str(out),
                               "--store-frames", str(tmp_path / "f.npz"), "--csv", str(tmp_path / "m.csv")])
    assert status == 0, capfd.readouterr().err
    series = measure.last_measurement["series"]
    assert series.frames == [1, 3, 5, 7]
    worst = series.distances.max()
    # A gate just under the worst distance of all frames fails; just above, passes.
    assert command_line.run(["measure", "--target", "Body", "--frames", "1:8:2", "--fail-above", str(worst * 0.999)]) == 3
    assert command_line.run(["measure", "--target", "Body", "--frames", "1:8:2", "--fail-above", str(worst * 1.001)]) == 0
    record = json.loads(out.read_text())
    assert record["statistics"]["frame_range"]["frame_count"] == 4
    assert np.load(tmp_path / "f.npz")["distances"].shape == (4, 121)
    assert (tmp_path / "m_frames.csv").exists()
    capfd.readouterr()
    for bad in ("8:1", "1:8:0", "a:b", "1", "1:2:3:4", "1.5:3"):
        assert command_line.run(["measure", "--target", "Body", "--frames", bad]) == 2
        assert "START:END" in capfd.readouterr().err
    assert command_line.run(["measure", "--target", "Body", "--store-frames", str(tmp_path / "g.npz")]) == 2
    assert "--store-frames needs --frames" in capfd.readouterr().err
    assert scene.frame_current == 3
