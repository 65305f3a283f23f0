"""The main job, headless, on a scene it makes: Suzanne (subdivided) as the target and a
noisy icosphere as the source. Builds the search tree, measures, snaps, measures again,
and writes demo.blend and report.json (plus pictures and the HTML report where drawing is available).

Usage: python tools/demo.py [--output demo_output]
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_env  # noqa: E402


def make_scene(bpy, np):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add(size=2.0)
    target = bpy.context.object
    target.name = "Suzanne"
    target.modifiers.new("Subdivision", 'SUBSURF').levels = 2
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=5, radius=1.25)
    source = bpy.context.object
    source.name = "Noisy Sphere"
    co = np.empty(len(source.data.vertices) * 3, dtype=np.float32)
    source.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    rng = np.random.default_rng(2026)
    co *= (1.0 + 0.08 * rng.standard_normal(len(co)))[:, None].astype(np.float32)
    source.data.vertices.foreach_set("co", co.ravel())
    source.data.update()
    bpy.context.scene.closest_surface.target = target
    return target, source


def run(output):
    blender_env.isolate_profile()
    import bpy
    import numpy as np

    blender_env.enable_from_source()
    output.mkdir(parents=True, exist_ok=True)
    results = sys.modules[blender_env.MODULE].addon.state.results
    target, source = make_scene(bpy, np)
    timings = {}

    def step(name, operator, **options):
        start = time.perf_counter()
        operator(**options)
        timings[name] = time.perf_counter() - start
        return results.last()

    built = step("build_seconds", bpy.ops.closest_surface.build_tree)["surfaces"][0]
    before = step("measure_before_seconds", bpy.ops.closest_surface.measure, source=source.name)["statistics"]
    pictures = draw_pictures(bpy, np, output, source)
    snapped = step("snap_seconds", bpy.ops.closest_surface.snap, source=source.name)
    after = step("measure_after_seconds", bpy.ops.closest_surface.measure, source=source.name)["statistics"]
    bpy.ops.wm.save_as_mainfile(filepath=str(output / "demo.blend"))
    report = {
        "structure": built["structure"],
        "target": target.name,
        "target_triangles": built["triangles"],
        "tree_nodes": built["nodes"],
        "tree_depth": built["depth"],
        "source": source.name,
        "source_points": len(source.data.vertices),
        "snapped": snapped["moved"],
        "timings": {**timings, "structure_build_seconds": built["build_seconds"]},
        "distance_before": _stats(before),
        "distance_after": _stats(after),
        "pictures": pictures,
    }
    (output / "report.json").write_text(json.dumps(report, indent=2))
    print(
        f"Closest Surface demo: {report['source_points']} points of '{source.name}' snapped onto "
        f"'{target.name}' ({report['target_triangles']} triangles, {report['structure']} of "
        f"{report['tree_nodes']} nodes built in {built['build_seconds'] * 1000:.0f} ms).\n"
        f"  distance before: mean {before['mean']:.4g}, max {before['max']:.4g}\n"
        f"  distance after:  mean {after['mean']:.3g}, max {after['max']:.3g}\n"
        f"  wrote {output / 'demo.blend'} and {output / 'report.json'}"
        + (f" and {len(pictures)} pictures and pages" if pictures else " (no pictures: headless drawing unavailable)")
    )
    return report


def draw_pictures(bpy, np, output, source, width=800, height=600):
    """Workbench renders of the scene with the overlay drawn over them (PNG files)."""
    from mathutils import Vector

    scene = bpy.context.scene
    bpy.ops.object.camera_add(location=(2.6, -5.2, 1.9))
    camera = bpy.context.object
    camera.rotation_euler = (Vector((0.0, 0.0, 0.1)) - camera.location).to_track_quat('-Z', 'Y').to_euler()
    camera.data.lens = 45
    scene.camera = camera
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = 'Standard'  # show the heatmap's colours as they are
    settings = scene.closest_surface
    overlay = sys.modules[blender_env.MODULE].addon.ui.overlay
    source.hide_render = True
    written = []
    try:
        background = _render(bpy, np, output / "_render.png")
    except Exception as error:  # no software OpenGL: the rest of the demo still runs
        print(f"  pictures skipped: {error}", file=sys.stderr)
        return written
    settings.show_overlay = True
    settings.overlay_show_matches = False
    settings.overlay_line_width = 1.5
    for depth in (2, 5, 8):
        settings.overlay_depth = depth
        written.append(_composite(np, background, overlay.render_offscreen(scene, camera, width, height),
                                  output / f"tree_depth_{depth}.png"))
    settings.overlay_show_tree = False
    settings.overlay_show_matches = True
    written.append(_composite(np, background, overlay.render_offscreen(scene, camera, width, height), output / "matches.png"))
    settings.overlay_show_tree = True
    settings.show_overlay = False
    source.hide_render = False
    written.append(_heatmap_picture(bpy, np, output, source, width, height))
    addon = sys.modules[blender_env.MODULE].addon
    addon.ui.report.write_report(output / "report.html", addon.operators.measure.measurement_record(),
                                 {"scene": "the demo's: a noisy sphere against Suzanne", "signed": "winding number"})
    written.append(output / "report.html")
    (output / "_render.png").unlink()
    return [p.name for p in written]


def _heatmap_picture(bpy, np, output, source, width, height):
    """The noisy sphere coloured by its signed distance to Suzanne, with the legend."""
    legend = sys.modules[blender_env.MODULE].addon.ui.legend
    bpy.ops.closest_surface.measure(source=source.name, use_signed=True, sign_method='winding_number', worst_count=5,
                                    use_heatmap=True, heatmap_range='FIXED', heatmap_min=-0.6, heatmap_max=0.6)
    scene = bpy.context.scene
    scene.display.shading.color_type = 'VERTEX'
    scene.display.shading.light = 'STUDIO'
    picture = _render(bpy, np, output / "_render.png")
    key = legend.render_offscreen(legend.current(), 320, 330)[::-1, :, :3]
    picture[height - key.shape[0]:, :key.shape[1]] = key
    from PIL import Image

    path = output / "heatmap.png"
    Image.fromarray((np.clip(picture, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path)
    scene.display.shading.color_type = 'MATERIAL'
    return path


def _render(bpy, np, path):
    bpy.ops.render.render(write_still=False)
    bpy.data.images["Render Result"].save_render(filepath=str(path))
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0


def _composite(np, background, overlay_pixels, path):
    """Overlay pixels (premultiplied RGBA, row 0 at the bottom) over an RGB picture."""
    from PIL import Image

    layer = overlay_pixels[::-1]
    rgb = np.clip(layer[:, :, :3] + background * (1.0 - layer[:, :, 3:4]), 0.0, 1.0)
    Image.fromarray((rgb * 255 + 0.5).astype(np.uint8)).save(path)
    return path


def _stats(summary):
    return {k: summary[k] for k in ("count", "min", "max", "mean", "median", "rms", "p95")}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", default="demo_output", type=Path)
    run(parser.parse_args().output)
