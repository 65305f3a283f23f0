"""The command line's ``--report``: one self-contained HTML page of a measurement.

The page holds the heatmap rendered by Workbench from three fixed views (front, side,
top) with the worst spots marked and numbered, the legend and histogram, the statistics,
the worst spots, the inputs and the pass/fail result. Pictures are embedded as PNG data
(no network, no other file); the scene is left as it was (cameras, render and shading
settings, overlay settings).
"""

import base64
import datetime
import html
import os
import tempfile

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ... import core
from ..scene import output_files, units
from . import legend, overlay
from .offscreen import enable_gpu

# Each view: the direction the camera looks from, and the camera's up.
VIEWS = {"front": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)), "side": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
         "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0))}
WIDTH, HEIGHT = 640, 480


def write_report(path, record, inputs):
    """Write the page for the last measurement (with the heatmap shown) to ``path``:
    ``record`` is the command's summary record, ``inputs`` ``{name: value}`` of what was
    measured and how."""
    from ..operators.measure import last_measurement

    scene = bpy.context.scene
    enable_gpu(scene)
    rows = last_measurement["rows"]
    world = np.concatenate([row.world for row in rows])
    pictures = {name: _png(picture) for name, picture in _view_pictures(scene, world).items()}
    key = _png(legend.render_offscreen(legend.current()))
    page = _page(scene, record, inputs, pictures, key)

    def save(temporary):
        with open(temporary, "w", encoding="utf-8") as f:
            f.write(page)

    output_files.write_whole(path, save)
    print(f"wrote {path}")


def _view_pictures(scene, world):
    """The heatmap from each of ``VIEWS``, the worst spots marked over it: RGB arrays
    (height, width, 3), row 0 at the top."""
    low, high = world.min(axis=0), world.max(axis=0)
    centre, size = (low + high) / 2, float(np.linalg.norm(high - low)) or 1.0
    render, shading, settings = scene.render, scene.display.shading, scene.closest_surface
    saved = (scene.camera, render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             shading.color_type, shading.light, scene.view_settings.view_transform, settings.show_overlay,
             settings.overlay_show_tree, settings.overlay_show_matches, settings.overlay_show_spots)
    camera = bpy.data.objects.new("closest_surface_report", bpy.data.cameras.new("closest_surface_report"))
    scene.collection.objects.link(camera)
    pictures = {}
    try:
        render.engine, render.resolution_x, render.resolution_y = 'BLENDER_WORKBENCH', WIDTH, HEIGHT
        render.resolution_percentage = 100
        shading.color_type, shading.light = 'VERTEX', 'STUDIO'
        scene.view_settings.view_transform = 'Standard'  # the ramp's colours as they are
        settings.show_overlay, settings.overlay_show_tree, settings.overlay_show_matches = True, False, False
        settings.overlay_show_spots = True
        camera.data.type, camera.data.ortho_scale = 'ORTHO', 1.15 * size
        camera.data.clip_start, camera.data.clip_end = 0.01 * size, 10.0 * size
        scene.camera = camera
        for name, (direction, up) in VIEWS.items():
            camera.matrix_world = _looking(Vector(centre) + 2.0 * size * Vector(direction), Vector(direction), Vector(up))
            bpy.context.view_layer.update()
            pictures[name] = _composite(_render(), overlay.render_offscreen(scene, camera, WIDTH, HEIGHT))
    finally:
        (scene.camera, render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         shading.color_type, shading.light, scene.view_settings.view_transform, settings.show_overlay,
         settings.overlay_show_tree, settings.overlay_show_matches, settings.overlay_show_spots) = saved
        data = camera.data
        bpy.data.objects.remove(camera)
        bpy.data.cameras.remove(data)
    return pictures


def _looking(location, direction, up):
    """A camera's world matrix at ``location`` looking along ``-direction``, ``up`` up."""
    back = direction.normalized()
    right = up.cross(back).normalized()
    matrix = Matrix((right, back.cross(right), back)).transposed().to_4x4()
    matrix.translation = location
    return matrix


def _render():
    """The scene rendered: (height, width, 3) float RGB, row 0 at the bottom."""
    bpy.ops.render.render()
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "render.png")
        bpy.data.images["Render Result"].save_render(filepath=path)
        image = bpy.data.images.load(path)
        try:
            pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
            image.pixels.foreach_get(pixels)
        finally:
            bpy.data.images.remove(image)
    return pixels.reshape(HEIGHT, WIDTH, 4)[:, :, :3]


def _composite(background, layer):
    """Premultiplied RGBA ``layer`` over RGB ``background`` (both row 0 at the bottom)."""
    return np.clip(layer[:, :, :3] + background * (1.0 - layer[:, :, 3:4]), 0.0, 1.0)


def _png(pixels):
    """PNG bytes of float RGB or RGBA ``pixels`` (row 0 at the bottom), by Blender's own writer."""
    height, width = pixels.shape[:2]
    rgba = np.ones((height, width, 4), dtype=np.float32)
    rgba[:, :, :pixels.shape[2]] = pixels
    image = bpy.data.images.new("closest_surface_report", width, height, alpha=True)
    try:
        image.pixels.foreach_set(rgba.ravel())
        with tempfile.TemporaryDirectory() as folder:
            image.filepath_raw = os.path.join(folder, "picture.png")
            image.file_format = 'PNG'
            image.save()
            with open(image.filepath_raw, "rb") as f:
                return f.read()
    finally:
        bpy.data.images.remove(image)


def _page(scene, record, inputs, pictures, key):
    """The HTML text."""
    statistics = record.get("statistics", {})
    check = record.get("check")
    length = units.length_format(scene, [statistics.get("max") or 0.0], digits=6)

    def image(data, alt):
        return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'

    def value(key, v):
        return "-" if v is None else str(v) if key in ("count", "beyond") else length(v)

    verdict = "" if check is None else (f'<p class="{"pass" if check["passed"] else "fail"}">'
                                        f'{"PASSED" if check["passed"] else "FAILED"}: {html.escape(check["message"])}</p>')
    stats = "".join(f"<tr><th>{k}</th><td>{value(k, statistics.get(k))}</td></tr>"
                    for k in ("count", "beyond", "min", "max", "mean", "median", "rms", "std", "p95") if k in statistics)
    stats += "".join(f"<tr><th>within {length(b['tolerance'])}</th><td>{b['fraction']:.2%} ({b['count']})</td></tr>"
                     for b in statistics.get("bands", []))
    spots = "".join(
        f"<tr><td>{n}</td><td>{html.escape(s['source'])}</td><td>{s['index']}</td><td>{length(s['distance'])}</td>"
        f"<td>{', '.join(f'{c:.6g}' for c in s['position'])}</td><td>{html.escape(s['target'])}</td>"
        f"<td>{s.get('face', '-')}</td></tr>"
        for n, s in enumerate(statistics.get("worst", []), 1))
    given = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in inputs.items())
    views = "".join(f"<figure>{image(data, name)}<figcaption>{name}</figcaption></figure>"
                    for name, data in pictures.items())
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Closest Surface measurement</title>
<style>
body {{ font-family: sans-serif; margin: 2em; color: #222; }}
figure {{ display: inline-block; margin: 0 1em 1em 0; }} img {{ border: 1px solid #ccc; }}
table {{ border-collapse: collapse; margin-bottom: 1.5em; }} th, td {{ border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: left; }}
.pass {{ color: #1a7f37; font-weight: bold; }} .fail {{ color: #c0392b; font-weight: bold; }}
</style></head><body>
<h1>Measurement: {html.escape(", ".join(statistics.get("sources", [])))} against {html.escape(", ".join(statistics.get("targets", [])))}</h1>
{verdict}
<p>{html.escape(record.get("message", ""))}</p>
<section id="views">{views}<figure>{image(key, "legend")}<figcaption>legend and histogram</figcaption></figure></section>
<h2>Statistics{" (signed)" if statistics.get("signed") else ""}</h2><table id="statistics">{stats}</table>
<h2>Worst spots</h2><table id="spots"><tr><th>#</th><th>source</th><th>vertex</th><th>distance</th><th>position</th><th>target</th><th>face</th></tr>{spots}</table>
<h2>Inputs</h2><table id="inputs">{given}
<tr><th>Blender</th><td>{html.escape(bpy.app.version_string)}</td></tr>
<tr><th>Closest Surface</th><td>{html.escape(core.__version__)}</td></tr>
<tr><th>date</th><td>{datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}</td></tr></table>
</body></html>
"""
