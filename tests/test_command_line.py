"""The command line through the launcher (the bpy wheel in a fresh process), on saved files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import blender_env
from scenes import (add_cloud, add_curves, add_source, add_target, expected_snap, float32_tolerance, select_only,
                    world_positions)

ROOT = Path(__file__).resolve().parents[1]


def launch(*args, timeout=300):
    return subprocess.run(
        [sys.executable, str(ROOT / "tools" / "blender.py"), *map(str, args)],
        capture_output=True, text=True, timeout=timeout,
    )


@pytest.fixture
def saved_scene(bpy, scene, tmp_path, request):
    """A saved .blend with a target and a source (a mesh, or made by the test's
    parameter), and the oracle's answers for it."""
    target = add_target(bpy)
    source = getattr(request, "param", add_source)(bpy, name="Source")
    points = world_positions(source)
    expected, distances = expected_snap(bpy, points, [target])
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path, expected, distances


def test_measure_json_matches_the_oracle(saved_scene, tmp_path):
    path, _, distances = saved_scene
    out = tmp_path / "measure.json"
    run = launch("-b", path, "-c", "closest_surface", "measure", "--source", "Source", "--target", "Target",
                 "--max-distance", "0.4", "--json", out)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    stats = result["statistics"]
    kept = distances[distances <= 0.4]
    assert result["command"] == "measure" and stats["count"] == len(kept)
    assert stats["beyond"] == int((distances > 0.4).sum())
    assert stats["mean"] == pytest.approx(kept.mean(), rel=1e-5)
    assert stats["max"] == pytest.approx(kept.max(), rel=1e-5)
    assert stats["p95"] == pytest.approx(np.percentile(kept, 95), rel=1e-5)
    assert "vertices: min" in run.stdout


@pytest.mark.parametrize("saved_scene", [add_source, add_cloud, add_curves], ids=["mesh", "point cloud", "curves"],
                         indirect=True)
def test_snap_save_writes_the_snapped_positions(bpy, saved_scene, tmp_path):
    path, expected, _ = saved_scene
    out = tmp_path / "snapped.blend"
    run = launch("-b", path, "-c", "closest_surface", "snap", "--source", "Source", "--target", "Target",
                 "--structure", "SphereOctree", "--save", out)
    assert run.returncode == 0, run.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    np.testing.assert_allclose(world_positions(bpy.data.objects["Source"]), expected, atol=float32_tolerance(expected))


def test_build_reports_the_tree(saved_scene, tmp_path):
    path, _, _ = saved_scene
    out = tmp_path / "build.json"
    run = launch("-b", path, "-c", "closest_surface", "build", "--target", "Target", "--leaf-size", "4", "--json", out)
    assert run.returncode == 0, run.stderr
    surface = json.loads(out.read_text())["surfaces"][0]
    assert surface["structure"] == "CovarianceTree" and surface["triangles"] > 0 and surface["nodes"] > 1


@pytest.mark.parametrize(
    "args, status, message",
    [
        (["teleport"], 2, "invalid choice: 'teleport'"),
        (["snap", "--influence", "2"], 2, "must be between 0 and 1"),
        (["snap", "--max-distance", "-1"], 2, "must be a number >= 0"),
        (["measure", "--structure", "KDTree"], 2, "invalid choice: 'KDTree'"),
        (["snap", "--source", "Source", "--target", "Missing"], 2, "No object named 'Missing' for the target"),
        (["measure", "--source", "Target", "--target", "Target"], 2, "is the target itself"),
    ],
)
def test_bad_arguments_exit_non_zero_with_a_message(saved_scene, args, status, message):
    path, _, _ = saved_scene
    run = launch("-b", path, "-c", "closest_surface", *args)
    assert run.returncode == status
    assert message in run.stderr


def test_launcher_usage_errors(tmp_path):
    assert launch("-b", tmp_path / "missing.blend", "-c", "closest_surface", "build").returncode == 2
    run = launch("-b", "scene.blend")
    assert run.returncode == 2 and "usage" in run.stderr
    run = launch("-c", "other_command")
    assert run.returncode == 2 and "the only command here is closest_surface" in run.stderr


def test_the_registered_command_handler_runs_in_process(bpy, scene):
    """``blender -c closest_surface`` calls the handler registered with register_cli_command."""
    command_line = sys.modules[blender_env.MODULE].addon.command_line
    assert command_line._handle is not None
    add_target(bpy)
    assert command_line.run(["build", "--target", "Target"]) == 0
    assert command_line.run(["build", "--target", "Nope"]) == 2


@pytest.mark.parametrize("command, option", [("snap", "--json"), ("snap", "--save"), ("measure", "--csv"),
                                             ("measure", "--legend")])
def test_an_output_in_a_missing_folder_stops_before_any_work(bpy, scene, tmp_path, capfd, command, option):
    command_line = sys.modules[blender_env.MODULE].addon.command_line
    add_target(bpy)
    source = add_source(bpy)
    before = world_positions(source)
    missing = tmp_path / "missing" / "out.file"
    assert command_line.run([command, "--source", "Source", "--target", "Target", option, str(missing)]) == 2
    assert f"Cannot write {option} {missing}: the folder {missing.parent} does not exist" in capfd.readouterr().err
    np.testing.assert_array_equal(world_positions(source), before)
    assert "surface_distance" not in source.data.attributes


def test_a_legend_that_cannot_be_written_is_refused_before_any_work(bpy, scene, tmp_path, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.command_line
    add_target(bpy)
    source = add_source(bpy)
    taken = tmp_path / "legend.png"
    taken.mkdir()  # a folder where the file should go
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--legend", str(taken)]) == 2
    assert f"Cannot write --legend {taken}: it is a folder" in capfd.readouterr().err
    assert "surface_distance" not in source.data.attributes


def test_outputs_relative_to_the_blend_file(bpy, scene, tmp_path):
    command_line = sys.modules[blender_env.MODULE].addon.command_line
    add_target(bpy)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    assert command_line.run(["build", "--target", "Target", "--json", "//build.json"]) == 0
    assert json.loads((tmp_path / "build.json").read_text())["command"] == "build"


def test_progress_line_on_the_command_line(bpy, scene, capfd):
    progress = sys.modules[blender_env.MODULE].addon.progress
    progress.command_line = True
    try:
        with progress.Progress(bpy.context, "Snapping", delay=0.0) as p:
            p.update(5, 10)
            p.update(10, 10)
    finally:
        progress.command_line = False
    err = capfd.readouterr().err
    assert "Snapping:  50.0% (5/10)" in err and "Snapping: 100.0% (10/10)" in err


def test_a_build_shows_its_progress_on_the_command_line(bpy, scene, capfd, monkeypatch):
    addon = sys.modules[blender_env.MODULE].addon
    monkeypatch.setattr(addon.progress.Progress.__init__, "__defaults__", (0.0,))  # no delay
    add_target(bpy)
    assert addon.command_line.run(["build", "--target", "Target"]) == 0
    lines = capfd.readouterr().err.split("\r")
    built = [line for line in lines if line.startswith("Building the search tree:")]
    # The first stage's line (then one per half second at most), and the end's.
    percents = [float(line.split(":")[1].split("%")[0]) for line in built]
    assert len(percents) >= 2 and 0 < percents[0] < 100 and percents == sorted(percents)
    assert built[-1].startswith("Building the search tree: 100.0% (1000/1000)\n")


def test_origins_align_normal_in_process(bpy, scene):
    command_line = sys.modules[blender_env.MODULE].addon.command_line
    bpy.ops.mesh.primitive_plane_add(size=20.0, rotation=(0.4, 0.2, 0.0))
    bpy.context.object.name = "Slope"
    bpy.ops.mesh.primitive_cone_add(location=(0.5, 1.0, 2.0), rotation=(1.0, 0.0, 0.3))
    cone = bpy.context.object
    select_only(bpy, cone)
    assert command_line.run(["origins", "--target", "Slope", "--align-normal"]) == 0
    bpy.context.view_layer.update()
    normal = np.array(bpy.data.objects["Slope"].matrix_world)[:3, 2]
    np.testing.assert_allclose(np.array(cone.matrix_world)[:3, 2], normal / np.linalg.norm(normal), atol=1e-5)


def test_cursor_align_normal_in_process(bpy, scene):
    command_line = sys.modules[blender_env.MODULE].addon.command_line
    bpy.ops.mesh.primitive_plane_add(size=20.0, rotation=(0.4, 0.2, 0.0))
    bpy.context.object.name = "Slope"
    bpy.context.scene.cursor.location = (0.5, 1.0, 2.0)
    assert command_line.run(["cursor", "--target", "Slope", "--align-normal"]) == 0
    normal = np.array(bpy.data.objects["Slope"].matrix_world)[:3, 2]
    np.testing.assert_allclose(np.array(bpy.context.scene.cursor.matrix)[:3, 2], normal, atol=1e-5)
