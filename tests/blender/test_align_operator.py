"""The align operator and command in the bpy wheel: known transforms recovered, undo, failure."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scenes import scan_scene, undo_redo_check

ROOT = Path(__file__).resolve().parents[2]


def test_align_recovers_the_transform(bpy, scene):
    target, scan = scan_scene(bpy)
    assert bpy.ops.closest_surface.align('EXEC_DEFAULT', True, target="Model") == {'FINISHED'}
    np.testing.assert_allclose(np.array(scan.matrix_world), np.array(target.matrix_world), atol=1e-5)
    assert "Aligned 'Scan' onto 'Model'" in bpy.context.scene.closest_surface.last_report


def test_align_coarse_start_for_large_rotations(bpy, scene):
    target, scan = scan_scene(bpy, degrees=150.0)
    assert bpy.ops.closest_surface.align('EXEC_DEFAULT', True, target="Model", use_principal_axes=True) == {'FINISHED'}
    np.testing.assert_allclose(np.array(scan.matrix_world), np.array(target.matrix_world), atol=1e-5)


def test_align_undo_and_redo(bpy, scene):
    scan_scene(bpy)
    undo_redo_check(bpy, lambda: bpy.ops.closest_surface.align('EXEC_DEFAULT', True, target="Model"),
                    lambda: [tuple(r) for r in bpy.data.objects["Scan"].matrix_world])


def test_align_that_cannot_converge_is_reported_and_changes_nothing(bpy, scene):
    _, scan = scan_scene(bpy)
    before = [tuple(r) for r in scan.matrix_world]
    with pytest.raises(RuntimeError, match="Alignment of 'Scan' failed: did not converge in 2 iterations"):
        bpy.ops.closest_surface.align(target="Model", method='point_to_point', iterations=2)
    assert [tuple(r) for r in scan.matrix_world] == before


def test_align_bad_input(bpy, scene):
    scan_scene(bpy)
    with pytest.raises(RuntimeError, match="is the target itself"):
        bpy.ops.closest_surface.align(target="Model", source="Model")
    with pytest.raises(RuntimeError, match="Uniform Scale needs Method Point to Point"):
        bpy.ops.closest_surface.align(target="Model", use_scale=True)


def test_align_command_line(bpy, scene, tmp_path):
    target, _ = scan_scene(bpy)
    expected = np.array(target.matrix_world)
    path, out, report = tmp_path / "scan.blend", tmp_path / "aligned.blend", tmp_path / "align.json"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    run = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "blender.py"), "-b", str(path), "-c", "closest_surface", "align",
         "--source", "Scan", "--target", "Model", "--json", str(report), "--save", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(report.read_text())
    assert result["command"] == "align" and result["rms_after"] < 1e-5 < result["rms_before"]
    bpy.ops.wm.open_mainfile(filepath=str(out))
    np.testing.assert_allclose(np.array(bpy.data.objects["Scan"].matrix_world), expected, atol=1e-5)


def test_a_wrong_pose_is_reported_as_a_poor_fit_never_as_aligned(bpy, scene, capfd):
    import blender_env

    scan_scene(bpy, degrees=170.0)
    assert bpy.ops.closest_surface.align('EXEC_DEFAULT', True, target="Model") == {'FINISHED'}
    report = bpy.context.scene.closest_surface.last_report
    assert report.startswith("Poor fit, moved 'Scan' onto 'Model'") and "Aligned" not in report
    assert "Warning: The fit is poor" in capfd.readouterr().out
    assert sys.modules[blender_env.MODULE].addon.state.results.last()["poor"] is True


def test_the_reported_rms_before_is_where_the_source_started(bpy, scene):
    import blender_env
    from scenes import expected_snap, world_positions

    target, scan = scan_scene(bpy, degrees=150.0)
    _, distances = expected_snap(bpy, world_positions(scan), [target])
    assert bpy.ops.closest_surface.align(target="Model", use_principal_axes=True) == {'FINISHED'}
    result = sys.modules[blender_env.MODULE].addon.state.results.last()
    assert result["rms_before"] == pytest.approx(np.sqrt(np.mean(distances ** 2)), rel=1e-5)
    assert result["rms_after"] < 1e-5 and result["poor"] is False
    assert bpy.context.scene.closest_surface.last_report.startswith("Aligned 'Scan' onto 'Model'")
