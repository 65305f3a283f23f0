"""Heatmaps: distances as a colour attribute through a Blender colour ramp the user edits.

The ramps live in two texture data-blocks (sequential for distances, diverging for
signed distances) so the panel can show Blender's own colour-ramp widget; they are
sampled once into a lookup table and applied to every vertex with numpy.
"""

import bpy
import numpy as np

from ..drawing import colours
from ..state import undo_state

COLOR_ATTRIBUTE = "surface_distance_color"
_RAMPS = {
    False: ("Closest Surface Heatmap", [(0.0, (0.05, 0.2, 0.8, 1)), (0.35, (0.1, 0.75, 0.6, 1)),
                                        (0.7, (0.95, 0.85, 0.2, 1)), (1.0, (0.85, 0.1, 0.1, 1))]),
    True: ("Closest Surface Heatmap (Signed)", [(0.0, (0.1, 0.25, 0.85, 1)), (0.5, (0.95, 0.95, 0.95, 1)),
                                                (1.0, (0.85, 0.15, 0.1, 1))]),
}
LUT_SIZE = 256


def ramp_texture(signed, create=True):
    """The texture whose colour ramp colours (signed) distances; made on first use."""
    name, stops = _RAMPS[bool(signed)]
    texture = bpy.data.textures.get(name)
    if texture is None and create:
        texture = bpy.data.textures.new(name, 'BLEND')
        texture.use_color_ramp = True
        texture.use_fake_user = True
        elements = texture.color_ramp.elements
        while len(elements) > 1:
            elements.remove(elements[-1])
        elements[0].position, elements[0].color = stops[0]
        for position, colour in stops[1:]:
            elements.new(position).color = colour
    return texture


def ramp_lut(texture):
    """The ramp sampled at LUT_SIZE even steps, (LUT_SIZE, 4)."""
    ramp = texture.color_ramp
    return np.array([ramp.evaluate(i / (LUT_SIZE - 1)) for i in range(LUT_SIZE)], dtype=np.float64)


def apply(source, distances, signed, low=None, high=None, clamp=True):
    """Colour a source's measured vertices; returns (low, high, lut) for the legend."""
    texture = ramp_texture(signed)
    lut = ramp_lut(texture)
    low, high = colours.colour_range(distances, signed, low, high)
    rgba = colours.colours(distances, lut, low, high, clamp)
    source.store_colour_attribute(COLOR_ATTRIBUTE, rgba)
    return low, high, lut


def show_attribute_colours(context):
    """Switch every 3D viewport of the screen to attribute colours in Solid shading.

    Returns the value for the undo state's "shading" part: the viewports switched, by
    this call or by earlier states still shown, each by pointer with the colour type
    it had before (the screens are not part of Blender's undo, so undo gives these back).
    """
    switched = dict(undo_state.current("shading") or {})
    if context.screen is not None:
        for space in _viewports([context.screen]):
            if space.shading.color_type != 'VERTEX':
                switched.setdefault(space.as_pointer(), space.shading.color_type)
                space.shading.color_type = 'VERTEX'
    return switched


def _show_shading(switched):
    """Show the "shading" part of an undo state: the viewports it switched show
    attribute colours; those an earlier shown state switched and this one did not get
    their colour type back, unless changed by hand since. Viewports are looked up among
    the screens there are, never kept: an area closed since is simply not found."""
    global _applied
    switched = switched or {}
    for space in _viewports(bpy.data.screens):
        pointer = space.as_pointer()
        if pointer in switched and pointer not in _applied:  # redone
            space.shading.color_type = 'VERTEX'
        elif pointer in _applied and pointer not in switched and space.shading.color_type == 'VERTEX':  # undone
            space.shading.color_type = _applied[pointer]
    _applied = switched


def _viewports(screens):
    """The 3D viewports' spaces of ``screens``."""
    for screen in screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == 'VIEW_3D':
                    yield space


# The "shading" part shown now.
_applied = {}
undo_state.add_part("shading", _show_shading)
