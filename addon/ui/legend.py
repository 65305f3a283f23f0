"""Colour bar with values and a histogram, drawn in the viewport corner (POST_PIXEL)
while a heatmap is shown, and offscreen for the command line's --legend PNG."""

import bpy
import numpy as np

from ..state import undo_state
from .offscreen import draw_pixels, pixel_projection

_state = {"handle": None, "data": None}


def layout(width, height):
    """Pixel rectangles (x0, y0, x1, y1) of the colour bar and the histogram, bottom left."""
    bar = (20, 40, 44, min(height - 40, 300))
    histogram = (bar[2] + 70, bar[1], bar[2] + 70 + min(220, width - bar[2] - 90), bar[3])
    return bar, histogram


def draw(data, viewport_size):
    """Draw the legend for ``data`` in pixel space (call with an identity view)."""
    import blf
    import gpu
    from gpu_extras.batch import batch_for_shader

    width, height = viewport_size
    bar, hist = layout(width, height)
    gpu.state.blend_set('ALPHA')
    smooth = gpu.shader.from_builtin('SMOOTH_COLOR')
    steps = len(data.lut)
    ys = np.linspace(bar[1], bar[3], steps)
    positions, colours = [], []
    for i in range(steps - 1):
        y0, y1 = ys[i], ys[i + 1]
        quad = [(bar[0], y0), (bar[2], y0), (bar[2], y1), (bar[0], y0), (bar[2], y1), (bar[0], y1)]
        positions += quad
        colours += [data.lut[i], data.lut[i], data.lut[i + 1], data.lut[i], data.lut[i + 1], data.lut[i + 1]]
    batch_for_shader(smooth, 'TRIS', {"pos": positions, "color": colours}).draw(smooth)
    # Histogram bars: one per bin, left to right from low to high, coloured like the bar.
    uniform = gpu.shader.from_builtin('UNIFORM_COLOR')
    counts = data.counts
    top = max(int(counts.max()) if counts.size else 0, 1)
    bin_width = (hist[2] - hist[0]) / max(len(counts), 1)
    for i, count in enumerate(counts.tolist()):
        if count == 0:
            continue
        x0 = hist[0] + i * bin_width
        y1 = hist[1] + (hist[3] - hist[1]) * count / top
        colour = data.lut[int(round((i + 0.5) / len(counts) * (steps - 1)))]
        uniform.bind()
        uniform.uniform_float("color", tuple(colour[:3]) + (1.0,))
        left, right = x0 + 1, x0 + bin_width - 1
        rect = [(left, hist[1]), (right, hist[1]), (right, y1), (left, hist[1]), (right, y1), (left, y1)]
        batch_for_shader(uniform, 'TRIS', {"pos": rect}).draw(uniform)
    # Labels: range at the ends and middle of the bar, the title above.
    font = 0
    blf.size(font, 12)
    blf.color(font, 1.0, 1.0, 1.0, 1.0)
    for text, y in zip(data.labels, (bar[1], (bar[1] + bar[3]) / 2, bar[3])):
        blf.position(font, bar[2] + 6, y - 4, 0)
        blf.draw(font, text)
    blf.position(font, bar[0], bar[3] + 10, 0)
    blf.draw(font, data.title)
    gpu.state.blend_set('NONE')


def _callback():
    region = bpy.context.region
    if _state["data"] is not None and region is not None:
        draw(_state["data"], (region.width, region.height))


def show(data):
    """Show ``data`` in every 3D viewport's corner (replacing what was shown)."""
    _state["data"] = data
    if _state["handle"] is None:
        _state["handle"] = bpy.types.SpaceView3D.draw_handler_add(_callback, (), 'WINDOW', 'POST_PIXEL')


def hide():
    if _state["handle"] is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_state["handle"], 'WINDOW')
    _state.update(handle=None, data=None)


def current():
    return _state["data"]


undo_state.add_part("legend", lambda data: hide() if data is None else show(data))


def render_offscreen(data, width=400, height=360):
    """The legend on a dark background, (height, width, 4) float RGBA, row 0 at the bottom."""
    from mathutils import Matrix

    return draw_pixels(width, height, Matrix.Identity(4), pixel_projection(width, height),
                       lambda: draw(data, (width, height)), background=(0.12, 0.12, 0.12, 1.0))


def register():
    pass


def unregister():
    hide()
