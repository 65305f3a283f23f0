"""Lengths as a person reads them: in the scene's unit system and scale, one unit for a
set of values (a legend's labels, a report's figures), through ``bpy.utils.units``."""

import re

import bpy

# The scene's fixed length units, as Blender writes them after a number.
_SUFFIXES = {
    'KILOMETERS': "km", 'METERS': "m", 'CENTIMETERS': "cm", 'MILLIMETERS': "mm", 'MICROMETERS': "µm",
    'MILES': "mi", 'FEET': "'", 'INCHES': '"', 'THOU': "thou",
}
_NUMBER = re.compile(r"^\s*-?[\d.]+(?:e[-+]?\d+)?\s*")


def length_format(scene, values=(), digits=4):
    """A function writing a length (Blender units) in one unit of ``scene``'s unit system:
    its Length unit, or where that is Adaptive the unit Blender picks for the largest of
    ``values``; plain numbers where the scene has no unit system."""
    settings = scene.unit_settings
    if settings.system == 'NONE':
        return lambda value: f"{value:.{digits}g}"
    scale = settings.scale_length
    suffix = _SUFFIXES.get(settings.length_unit)
    if suffix is None:  # Adaptive
        largest = max((abs(v) for v in values if v == v and abs(v) != float("inf")), default=1.0) or 1.0
        suffix = _NUMBER.sub("", bpy.utils.units.to_string(settings.system, 'LENGTH', largest * scale, precision=digits))
    factor = bpy.utils.units.to_value(settings.system, 'LENGTH', "1" + suffix)
    space = "" if suffix in ("'", '"') else " "
    return lambda value: f"{value * scale / factor:.{digits}g}{space}{suffix}"


def parse_lengths(scene, text, option):
    """Lengths (Blender units) from ``text``, a comma-separated list a person types in the
    scene's units ("0.1, 0.5, 1", "2 mm, 1 cm"; a number without a unit is in the scene's
    base unit); a :class:`ValueError` naming ``option`` for anything else or a negative one."""
    settings = scene.unit_settings
    values = []
    for part in (piece.strip() for piece in text.split(",")):
        try:
            value = (float(part) if settings.system == 'NONE' else
                     bpy.utils.units.to_value(settings.system, 'LENGTH', part) / settings.scale_length)
        except ValueError:
            raise ValueError(f"{option}: '{part}' is not a length: give numbers separated by commas, as 0.1, 0.5, 1")
        if not 0 <= value < float("inf"):
            raise ValueError(f"{option}: '{part}' is not a finite length >= 0")
        values.append(value)
    return values
