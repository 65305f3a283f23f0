"""Reading and writing Blender data: sources, targets and the search cache, attributes,
files, units and progress."""
