"""Heatmaps: distances as a colour attribute through a Blender colour ramp the user edits.

The ramps live in two texture data-blocks (sequential for distances, diverging for
signed distances) so the panel can show Blender's own colour-ramp widget; they are
sampled once into a lookup table and applied to every vertex with numpy.
"""

import bpy
import numpy as np

from .. import core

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
    low, high = core.heatmap.colour_range(distances, signed, low, high)
    rgba = core.heatmap.colours(distances, lut, low, high, clamp)
    source.store_colour_attribute(COLOR_ATTRIBUTE, rgba)
    return low, high, lut


def show_attribute_colours(context):
    """Switch every 3D viewport's Solid shading to attribute colours."""
    screen = context.screen
    if screen is None:
        return
    for area in screen.areas:
        for space in area.spaces:
            if space.type == 'VIEW_3D':
                space.shading.color_type = 'VERTEX'
