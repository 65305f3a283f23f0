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

ROOT = Path(__file__).resolve().parents[2]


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
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    assert command_line._handle is not None
    add_target(bpy)
    assert command_line.run(["build", "--target", "Target"]) == 0
    assert command_line.run(["build", "--target", "Nope"]) == 2


@pytest.mark.parametrize("command, option", [("snap", "--json"), ("snap", "--save"), ("measure", "--csv"),
                                             ("measure", "--legend"), ("measure", "--report")])
def test_an_output_in_a_missing_folder_stops_before_any_work(bpy, scene, tmp_path, capfd, command, option):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    source = add_source(bpy)
    before = world_positions(source)
    missing = tmp_path / "missing" / "out.file"
    assert command_line.run([command, "--source", "Source", "--target", "Target", option, str(missing)]) == 2
    assert f"Cannot write {option} {missing}: the folder {missing.parent} does not exist" in capfd.readouterr().err
    np.testing.assert_array_equal(world_positions(source), before)
    assert "surface_distance" not in source.data.attributes


@pytest.mark.parametrize("option, name", [("--legend", "legend.png"), ("--report", "report.html")])
def test_a_picture_that_cannot_be_written_is_refused_before_any_work(bpy, scene, tmp_path, capfd, option, name):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    source = add_source(bpy)
    taken = tmp_path / name
    taken.mkdir()  # a folder where the file should go
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", option, str(taken)]) == 2
    assert f"Cannot write {option} {taken}: it is a folder" in capfd.readouterr().err
    assert "surface_distance" not in source.data.attributes


def test_outputs_relative_to_the_blend_file(bpy, scene, tmp_path):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    assert command_line.run(["build", "--target", "Target", "--json", "//build.json"]) == 0
    assert json.loads((tmp_path / "build.json").read_text())["command"] == "build"


def test_progress_line_on_the_command_line(bpy, scene, capfd):
    # In background mode (the command line, scripts) Blender shows no progress: a line does.
    progress = sys.modules[blender_env.MODULE].addon.scene.progress
    assert bpy.app.background
    with progress.Progress(bpy.context, "Snapping", delay=0.0) as p:
        p.update(5, 10)
        p.update(10, 10)
    err = capfd.readouterr().err
    assert "Snapping:  50.0% (5/10)" in err and "Snapping: 100.0% (10/10)" in err


def test_a_build_shows_its_progress_on_the_command_line(bpy, scene, capfd, monkeypatch):
    addon = sys.modules[blender_env.MODULE].addon
    monkeypatch.setattr(addon.scene.progress.Progress.__init__, "__defaults__", (0.0, False, None))  # no delay
    add_target(bpy)
    assert addon.ui.command_line.run(["build", "--target", "Target"]) == 0
    lines = capfd.readouterr().err.split("\r")
    built = [line for line in lines if line.startswith("Building the search tree:")]
    # The first stage's line (then one per half second at most), and the end's.
    percents = [float(line.split(":")[1].split("%")[0]) for line in built]
    assert len(percents) >= 2 and 0 < percents[0] < 100 and percents == sorted(percents)
    assert built[-1].startswith("Building the search tree: 100.0% (1000/1000)\n")


def test_origins_align_normal_in_process(bpy, scene):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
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
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    bpy.ops.mesh.primitive_plane_add(size=20.0, rotation=(0.4, 0.2, 0.0))
    bpy.context.object.name = "Slope"
    bpy.context.scene.cursor.location = (0.5, 1.0, 2.0)
    assert command_line.run(["cursor", "--target", "Slope", "--align-normal"]) == 0
    normal = np.array(bpy.data.objects["Slope"].matrix_world)[:3, 2]
    np.testing.assert_allclose(np.array(bpy.context.scene.cursor.matrix)[:3, 2], normal, atol=1e-5)


def _blend_state(bpy):
    """Every object's vertices and transform, and the cursor: what no refused command may change."""
    state = {"cursor": tuple(bpy.context.scene.cursor.location)}
    for obj in bpy.data.objects:
        state[obj.name] = (tuple(map(tuple, obj.matrix_world)),)
        if obj.type == 'MESH':
            state[obj.name] += (tuple(v.co[:] for v in obj.data.vertices), tuple(sorted(obj.data.attributes.keys())))
    return state


# Every number option of every command, with its place in the arguments.
_NUMBER_OPTIONS = [
    ("snap", "--offset"), ("snap", "--max-distance"), ("snap", "--influence"), ("measure", "--max-distance"),
    ("measure", "--tolerance"), ("measure", "--range"), ("measure", "--hausdorff-subdivisions"),
    ("cursor", "--offset"), ("origins", "--offset"), ("origins", "--max-distance"), ("align", "--max-distance"),
    ("align", "--overlap"), ("align", "--iterations"), ("measure", "--fail-above"), ("measure", "--fail-below"),
    ("measure", "--fail-fraction"), ("measure", "--worst"), ("measure", "--worst-radius"), ("snap", "--import-scale"),
    ("measure", "--import-scale"), ("align", "--import-scale"), ("measure", "--frames"),
    ("build", "--leaf-size"), ("build", "--threads"),  # every command's; tried with one
]


def test_every_number_option_of_every_command_is_refused_with_status_2(bpy, scene, tmp_path, capfd):
    """NaN, inf, -inf, negative and huge values: each exits 2 with the option named, the
    scene unchanged and nothing saved, and the --json error record written."""
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    parser = command_line._parser()
    add_target(bpy)
    select_only(bpy, add_source(bpy))
    # The list above is every number option the parser has (so a new one cannot be missed).
    for name, sub in parser._subparsers._group_actions[0].choices.items():
        numbers = {a.option_strings[0] for a in sub._actions if a.type not in (None, str) and a.option_strings}
        assert numbers - {"--leaf-size", "--threads"} == {o for c, o in _NUMBER_OPTIONS if c == name} - {
            "--leaf-size", "--threads"}, name
    before = _blend_state(bpy)
    saved = tmp_path / "out.blend"
    for command, option in _NUMBER_OPTIONS:
        huge = "1e400" if option not in ("--hausdorff-subdivisions", "--iterations", "--leaf-size", "--threads",
                                         "--worst") else None
        for value in ("nan", "inf", "-inf", "-1", huge):
            if value is None:
                continue
            values = [value, value] if option == "--range" else [value]
            if option == "--range" and value == "-1":
                values = ["1", "-1"]  # low above high
            if option in ("--offset", "--fail-below") and value == "-1":
                continue  # a negative offset, or a depth inside, is meaningful
            args = [command, "--target", "Target", option, *values, "--save", str(saved), "--json", str(tmp_path / "r.json")]
            status = command_line.run(args)
            err = capfd.readouterr().err
            assert status == 2, (args, err)
            assert option in err or "must be" in err or "Range Max" in err, (args, err)
            assert _blend_state(bpy) == before and not saved.exists(), args
    # An offset that would leave the world is refused by the tool, also with status 2.
    status = command_line.run(["snap", "--target", "Target", "--offset", "1e30", "--json", str(tmp_path / "r.json")])
    assert status == 2 and "give a smaller Offset" in capfd.readouterr().err
    record = json.loads((tmp_path / "r.json").read_text())
    assert record == {"schema": 1, "command": "snap", "status": "error", "exit_status": 2, "error": record["error"]}
    assert _blend_state(bpy) == before


def test_a_missing_target_names_the_flag(bpy, scene, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    select_only(bpy, add_source(bpy))
    assert command_line.run(["snap"]) == 2
    assert "no target: give --target NAME or --target-collection NAME" in capfd.readouterr().err


def test_a_panel_target_that_is_a_camera_exits_2_without_a_traceback(bpy, scene, tmp_path):
    select_only(bpy, add_source(bpy, name="Source"))
    camera = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(camera)
    bpy.context.scene.closest_surface.target = camera
    path = tmp_path / "camera.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    run = launch("-b", path, "-c", "closest_surface", "measure", "--source", "Source")
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "The target 'Cam' is a camera, which has nothing to search" in run.stderr


@pytest.mark.parametrize("content", [b"", b"not a blend file at all", b"BLENDER17-01v0500" + b"\0" * 40])
def test_a_garbage_blend_exits_2_with_blenders_reason(tmp_path, content):
    path = tmp_path / "garbage.blend"
    path.write_bytes(content)
    run = launch("-b", path, "-c", "closest_surface", "build", "--target", "Target")
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert f"cannot open {path}" in run.stderr


def test_save_refuses_to_overwrite_a_scene_from_a_newer_blender(bpy, scene, tmp_path):
    add_target(bpy)
    path = tmp_path / "newer.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=False)
    data = bytearray(path.read_bytes())
    assert data[:17] == b"BLENDER17-01v0500"
    data[13:17] = b"0600"  # as Blender 6.0 would write it
    path.write_bytes(bytes(data))
    written = path.read_bytes()
    run = launch("-b", path, "-c", "closest_surface", "build", "--target", "Target", "--save", path)
    assert run.returncode == 2 and "comes from Blender 6.0" in run.stderr and "--overwrite-newer" in run.stderr
    assert path.read_bytes() == written
    run = launch("-b", path, "-c", "closest_surface", "build", "--target", "Target", "--save", path, "--overwrite-newer")
    assert run.returncode == 0, run.stderr
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert tuple(bpy.data.version)[:2] == (5, 0)


def test_save_into_a_read_only_mount_is_refused_before_the_work(bpy, scene, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    source = add_source(bpy)
    before = world_positions(source)
    # /proc refuses new files even to root, where os.access says it may write.
    assert command_line.run(["snap", "--source", "Source", "--target", "Target", "--save", "/proc/out.blend"]) == 2
    assert "Cannot write --save /proc/out.blend: the folder /proc is not writable" in capfd.readouterr().err
    np.testing.assert_array_equal(world_positions(source), before)


def test_bare_and_dot_relative_outputs_are_written_in_the_working_folder(bpy, scene, tmp_path, monkeypatch):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    add_target(bpy)
    add_source(bpy)
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--csv", "deviation.csv",
                             "--legend", "legend.png", "--json", "./out/report.json"]) == 0
    for name in ("deviation.csv", "deviation.json", "legend.png", "out/report.json"):
        assert (tmp_path / name).is_file(), name
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_no_output_overwrites_another(bpy, scene, tmp_path, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    add_source(bpy)
    report, table = tmp_path / "report.json", tmp_path / "report.csv"
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--json", str(report),
                             "--csv", str(table)]) == 0
    record = json.loads(report.read_text())
    assert record["schema"] == 1 and record["command"] == "measure" and record["statistics"]["count"] == 42
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--json", str(report),
                             "--legend", str(report)]) == 2
    assert "--json and --legend name the same file" in capfd.readouterr().err


def test_objects_chooses_what_snap_and_origins_move(bpy, scene):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    target = add_target(bpy)
    one, two = add_source(bpy, name="One"), add_source(bpy, name="Two", location=(0.0, 2.0, 0.0))
    select_only(bpy, two)  # the selection the file was saved with
    before_two = world_positions(two)
    expected, _ = expected_snap(bpy, world_positions(one), [target])
    assert command_line.run(["snap", "--target", "Target", "--objects", "One"]) == 0
    np.testing.assert_allclose(world_positions(one), expected, atol=float32_tolerance(expected))
    np.testing.assert_array_equal(world_positions(two), before_two)
    start = np.array(two.matrix_world.translation)
    goal, _ = expected_snap(bpy, start[None], [target])
    assert command_line.run(["origins", "--target", "Target", "--objects", "Two"]) == 0
    np.testing.assert_allclose(np.array(two.matrix_world.translation), goal[0], atol=1e-5)
    assert command_line.run(["origins", "--target", "Target", "--objects", "Nobody"]) == 2


def test_a_failure_of_the_work_exits_1_and_records_it(bpy, scene, tmp_path, capfd):
    from scenes import scan_scene

    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    _, scan = scan_scene(bpy)
    before = tuple(map(tuple, scan.matrix_world))
    out = tmp_path / "align.json"
    assert command_line.run(["align", "--source", "Scan", "--target", "Model", "--method", "point_to_point",
                             "--iterations", "2", "--json", str(out)]) == 1
    assert "did not converge in 2 iterations" in capfd.readouterr().err
    record = json.loads(out.read_text())
    assert record["status"] == "error" and record["exit_status"] == 1
    assert tuple(map(tuple, scan.matrix_world)) == before


def test_outputs_get_the_permissions_a_new_file_gets(bpy, scene, tmp_path):
    import os
    import stat

    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    out = tmp_path / "build.json"
    mask = os.umask(0o027)
    try:
        assert command_line.run(["build", "--target", "Target", "--json", str(out)]) == 0
    finally:
        os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o640
    out.chmod(0o604)  # an existing file keeps its mode
    assert command_line.run(["build", "--target", "Target", "--json", str(out)]) == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o604


def test_a_refused_command_leaves_the_selection_and_threads_as_they_were(bpy, scene, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    add_source(bpy, name="One")
    two = add_source(bpy, name="Two")
    select_only(bpy, two)
    threads = bpy.context.scene.closest_surface.threads
    # Refused by the tool after --objects selected One and --threads was set.
    assert command_line.run(["snap", "--target", "Target", "--objects", "One", "--threads", "3",
                             "--offset", "1e30"]) == 2
    assert "give a smaller Offset" in capfd.readouterr().err
    assert [o.name for o in bpy.context.selected_objects] == ["Two"] and bpy.context.view_layer.objects.active == two
    assert bpy.context.scene.closest_surface.threads == threads


def test_fail_above_and_below_gate_the_exit_status_after_every_report(bpy, scene, tmp_path, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    target = add_target(bpy)
    source = add_source(bpy)
    _, distances = expected_snap(bpy, world_positions(source), [target])
    tolerance = float(np.median(distances))
    report, table = tmp_path / "gate.json", tmp_path / "gate.csv"
    args = ["measure", "--source", "Source", "--target", "Target", "--json", str(report), "--csv", str(table)]
    assert command_line.run(args + ["--fail-above", str(tolerance)]) == 3
    assert "check failed" in capfd.readouterr().err
    record = json.loads(report.read_text())
    assert record["status"] == "failed check" and record["check"]["passed"] is False
    assert record["check"]["above"]["count"] == int((distances > tolerance).sum())
    assert record["statistics"]["count"] == len(distances) and table.is_file()
    # The same share allowed: it passes.
    share = float((distances > tolerance).mean())
    assert command_line.run(args + ["--fail-above", str(tolerance), "--fail-fraction", str(min(1.0, share + 0.01))]) == 0
    assert json.loads(report.read_text())["check"]["passed"] is True
    assert command_line.run(args + ["--fail-above", str(distances.max() + 1e-3)]) == 0
    # Below needs signed distances.
    assert command_line.run(args + ["--fail-below", "-0.01"]) == 2
    assert "--fail-below needs --signed" in capfd.readouterr().err
    assert command_line.run(args + ["--signed", "--fail-below", "-1000000"]) == 0
    status = command_line.run(args + ["--signed", "--fail-below", "0"])
    signed = np.array([d.value for d in source.data.attributes["surface_distance"].data])
    assert status == (3 if (signed < 0).any() else 0)
    assert json.loads(report.read_text())["check"]["below"]["count"] == int((signed < 0).sum())


def test_bands_on_the_command_line(bpy, scene, tmp_path, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    target = add_target(bpy)
    source = add_source(bpy)
    _, distances = expected_snap(bpy, world_positions(source), [target])
    out = tmp_path / "bands.json"
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--bands", "0.2,0.6",
                             "--json", str(out)]) == 0
    bands = json.loads(out.read_text())["statistics"]["bands"]
    assert [b["count"] for b in bands] == [int((distances <= 0.2).sum()), int((distances <= 0.6).sum())]
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--bands", "0.2,far"]) == 2
    assert "Tolerance Bands: 'far' is not a length" in capfd.readouterr().err


def test_worst_spots_and_extremes_on_the_command_line(bpy, scene, tmp_path):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    target = add_target(bpy)
    source = add_source(bpy)
    points = world_positions(source)
    closest, distances = expected_snap(bpy, points, [target])
    out = tmp_path / "worst.json"
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--worst", "4", "--worst-radius",
                             "0.5", "--json", str(out)]) == 0
    statistics = json.loads(out.read_text())["statistics"]
    largest = statistics["largest"]
    assert largest["index"] == int(np.argmax(distances)) and largest["target"] == "Target"
    np.testing.assert_allclose(largest["position"], points[largest["index"]], atol=1e-6)
    np.testing.assert_allclose(largest["closest"], closest[largest["index"]], atol=1e-5)
    # Greedy suppression by hand: each spot the worst point farther than 0.5 from the spots before it.
    expected = []
    for i in np.argsort(-distances, kind="stable"):
        if len(expected) < 4 and all(np.linalg.norm(points[i] - points[j]) > 0.5 for j in expected):
            expected.append(int(i))
    assert [s["index"] for s in statistics["worst"]] == expected
    assert command_line.run(["measure", "--source", "Source", "--target", "Target", "--signed", "--json", str(out)]) == 0
    statistics = json.loads(out.read_text())["statistics"]
    assert statistics["smallest"]["distance"] == pytest.approx(statistics["min"]) and "worst" not in statistics


def _export(bpy, obj, path):
    """``obj`` written to ``path`` by Blender's own exporter for its extension."""
    select_only(bpy, obj)
    exporter = {".ply": bpy.ops.wm.ply_export, ".obj": bpy.ops.wm.obj_export, ".stl": bpy.ops.wm.stl_export}
    if path.suffix in (".gltf", ".glb"):
        bpy.ops.export_scene.gltf(filepath=str(path), use_selection=True,
                                  export_format='GLB' if path.suffix == ".glb" else 'GLTF_SEPARATE')
    elif path.suffix == ".stl":
        exporter[path.suffix](filepath=str(path), export_selected_objects=True)
    else:
        exporter[path.suffix](filepath=str(path), export_selected_objects=True)


@pytest.mark.parametrize("target_format, source_format", [(".stl", ".ply"), (".obj", ".glb"), (".ply", ".obj")])
def test_measure_from_files_with_no_blend(bpy, scene, tmp_path, target_format, source_format):
    """Files written by Blender's exporters, read back by its importers in a fresh process
    with no .blend: the distances are the oracle's on the original objects."""
    import csv

    target = add_target(bpy)
    source = add_source(bpy)
    target_file, source_file = tmp_path / f"part{target_format}", tmp_path / f"scan{source_format}"
    _export(bpy, target, target_file)
    _export(bpy, source, source_file)
    out, table = tmp_path / "report.json", tmp_path / "report.csv"
    run = launch("-b", "-c", "closest_surface", "measure", "--target-file", target_file, "--source-file", source_file,
                 "--json", out, "--csv", table)
    assert run.returncode == 0, run.stderr
    # Every vertex read (formats may split vertices at seams) lies where the source's do,
    # at the oracle's distance from the original target.
    with open(table) as f:
        rows = list(csv.DictReader(f))
    positions = np.array([[float(r[k]) for k in ("x", "y", "z")] for r in rows])
    original = world_positions(source)
    assert np.linalg.norm(positions[:, None] - original[None], axis=2).min(axis=1).max() < 1e-5
    _, distances = expected_snap(bpy, positions, [target])
    np.testing.assert_allclose([float(r["distance"]) for r in rows], distances, rtol=1e-4, atol=1e-5)
    assert json.loads(out.read_text())["statistics"]["count"] == len(rows) >= len(original)


def test_several_source_files_each_get_a_row_and_a_table(bpy, scene, tmp_path):
    """Three scans measured against one target: one summary row and one per-vertex table
    per scan, each scan's figures those of the oracle's distances for it alone."""
    import csv

    target = add_target(bpy)
    scans = []
    for number, (radius, location) in enumerate([(1.2, (0.3, 0, 0)), (1.6, (0, 0.2, 0)), (2.0, (0, 0, -0.1))]):
        scan = add_source(bpy, name=f"Scan{number}", subdivisions=1 + number % 2, radius=radius, location=location)
        _export(bpy, scan, tmp_path / f"scan{number}.ply")
        scans.append(scan)
    _export(bpy, target, tmp_path / "part.stl")
    out, table = tmp_path / "report.json", tmp_path / "report.csv"
    run = launch("-b", "-c", "closest_surface", "measure", "--target-file", tmp_path / "part.stl",
                 "--source-file", str(tmp_path / "scan*.ply"), "--bands", "0.1,0.3", "--json", out, "--csv", table)
    assert run.returncode == 0, run.stderr
    for number in range(3):  # progress per file, on stderr
        assert f"({number + 1}/3)" in run.stderr
    with open(tmp_path / "report_sources.csv") as f:
        summary_rows = list(csv.DictReader(f))
    per_source = json.loads(out.read_text())["statistics"]["per_source"]
    assert [r["source"] for r in summary_rows] == [s["source"] for s in per_source] and len(per_source) == 3
    for row, entry in zip(summary_rows, per_source):
        scan = scans[int(entry["source"].removeprefix("scan")[0])]  # imported from scanN.ply
        with open(tmp_path / f"report_{entry['source']}.csv") as f:
            positions = np.array([[float(r[k]) for k in ("x", "y", "z")] for r in csv.DictReader(f)])
        assert np.linalg.norm(positions[:, None] - world_positions(scan)[None], axis=2).min(axis=1).max() < 1e-5
        _, distances = expected_snap(bpy, positions, [target])
        assert int(row["count"]) == entry["count"] == len(distances)
        for field, value in (("mean", distances.mean()), ("max", distances.max()), ("std", distances.std()),
                             ("rms", np.sqrt(np.mean(distances ** 2)))):
            assert float(row[field]) == pytest.approx(value, rel=1e-4, abs=1e-5) == entry[field]
        for tolerance in (0.1, 0.3):
            assert float(row[f"within_{tolerance:.17g}"]) == pytest.approx(np.mean(distances <= tolerance), abs=1e-9)


def test_bad_input_files_are_refused_before_any_work(bpy, scene, tmp_path, capfd):
    command_line = sys.modules[blender_env.MODULE].addon.ui.command_line
    add_target(bpy)
    source = add_source(bpy)
    empty, garbage, unknown = tmp_path / "empty.stl", tmp_path / "garbage.ply", tmp_path / "scan.xyz"
    empty.write_bytes(b"")
    garbage.write_bytes(b"this is not a ply file\n")
    unknown.write_text("1 2 3\n")
    cloud = tmp_path / "cloud.ply"
    _export(bpy, source, cloud)  # then made a vertex-only PLY: a point cloud
    mesh = bpy.data.meshes.new("Dots")
    mesh.from_pydata(world_positions(source).tolist(), [], [])
    dots = bpy.data.objects.new("Dots", mesh)
    bpy.context.scene.collection.objects.link(dots)
    _export(bpy, dots, cloud)
    before = world_positions(source)
    for args, message in (
        (["--target-file", str(tmp_path / "missing.stl")], "no such file"),
        (["--target-file", str(empty)], "the file is empty"),
        (["--target-file", str(unknown)], "'.xyz' is not a format read here"),
        (["--target-file", str(garbage)], "--target-file"),
        (["--source-file", str(tmp_path / "*.nothing")], "no file matches it"),
        (["--target-file", str(cloud)], "has no faces"),
    ):
        status = command_line.run(["measure", "--source", "Source", *args] if "--target-file" in args else
                                  ["measure", "--target", "Target", *args])
        err = capfd.readouterr().err
        assert status == 2 and message in err and "Traceback" not in err, (args, err)
    np.testing.assert_array_equal(world_positions(source), before)
