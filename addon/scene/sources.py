"""What an operator moves or measures: a mesh's vertices (selected ones in Edit Mode, all
or a vertex group's in Object Mode) or the points of a point cloud or curves object
(selected ones in their Edit Mode, all in Object Mode), read and written in bulk, in
world space."""

import numpy as np

from ..common import SOURCE_KINDS, UserError, a_kind, check_editable, check_evaluated, source_object
from .mesh_data import (EditMeshAccess, read_corner_vertices, read_point_positions, read_point_selection, read_vertices,
                        to_local, to_world, world_matrix, write_point_positions, write_point_selection, write_vertices)
from .surface import check_positions


class _Source:
    """Chosen points of one object, with the attributes written back onto them.

    Attributes
    ----------
    indices : ndarray, shape (k,), int64
        Indices of the vertices (or points) chosen.
    world : ndarray, shape (k, 3), float64
        Their world-space positions.
    weights : ndarray, shape (k,), float64
        Weight of each (a vertex group's; 1 without one).
    """

    def __init__(self, obj, edit_mode, local, indices, weights):
        self.obj = obj
        self.edit_mode = edit_mode
        self.matrix = world_matrix(obj)
        self._local = local
        self.indices = indices
        self.weights = weights[indices]
        self.world = to_world(local[indices], self.matrix)
        check_positions(f"The source '{obj.name}'", self.world)

    @property
    def vertex_count(self):
        return len(self._local)

    @property
    def movable(self):
        """(k,) bool: the chosen vertices (or points) a write can move."""
        return np.ones(len(self.indices), dtype=bool)

    key_name = None  # the shape key a write goes through, if any

    def has_zero_scale(self):
        """Its transform has no inverse: world-space points have no place in its own space."""
        return abs(np.linalg.det(self.matrix[:3, :3])) < 1e-30

    def check_writable(self):
        check_editable(self.obj)
        if self.has_zero_scale():
            raise UserError(f"'{self.obj.name}' has a zero scale: its vertices cannot be placed in world space")

    def _moved_local(self, world, moved):
        """All local positions, the chosen ones under ``moved`` at ``world``, and the indices moved."""
        local = self._local.copy()
        changed = self.indices[moved]
        local[changed] = to_local(world[moved], self.matrix)
        return local, changed

    def store_attribute(self, name, values, fill=np.nan):
        """Write a float point attribute: ``values`` for the chosen vertices, ``fill`` elsewhere."""
        full = np.full(self.vertex_count, fill, dtype=np.float32)
        full[self.indices] = values
        self._store(self.obj.data.attributes, name, 'FLOAT', "float", "value", full)

    def store_position_attribute(self, name, world):
        """Write a vector point attribute of positions in the object's own space: ``world``
        (k, 3) for the chosen vertices, the others' own positions (moved there, they stay put)."""
        full = self._local.astype(np.float32)
        full[self.indices] = to_local(world, self.matrix)
        self._store(self.obj.data.attributes, name, 'FLOAT_VECTOR', "float_vector", "vector", full)

    def store_vector_attribute(self, name, vectors, fill=np.nan):
        """Write a vector point attribute of directions in world axes: ``vectors`` (k, 3)
        for the chosen vertices, ``fill`` elsewhere."""
        full = np.full((self.vertex_count, 3), fill, dtype=np.float32)
        full[self.indices] = vectors
        self._store(self.obj.data.attributes, name, 'FLOAT_VECTOR', "float_vector", "vector", full)

    def store_colour_attribute(self, name, rgba, fill=(0.5, 0.5, 0.5, 1.0)):
        """Write a point colour attribute (for a mesh, made the displayed one): ``rgba``
        for the chosen vertices, ``fill`` elsewhere."""
        full = np.tile(np.array(fill, dtype=np.float32), (self.vertex_count, 1))
        full[self.indices] = rgba
        return self._store(self.obj.data.color_attributes, name, 'FLOAT_COLOR', "float_color", "color", full)

    def _store(self, attributes, name, data_type, layer_kind, field, values):
        """Create (or retype) a point attribute and fill it (by the kind's ``_fill``)."""
        attribute = attributes.get(name)
        if attribute is not None and (attribute.domain != 'POINT' or attribute.data_type != data_type):
            attributes.remove(attribute)
            attribute = None
        if attribute is None:
            attribute = attributes.new(name, data_type, 'POINT')
        name = attribute.name
        self._fill(attribute, layer_kind, field, values)
        return attributes.get(name)


class SourceVertices(_Source):
    """Chosen vertices of one mesh object, read as ``read`` says (Object Mode):

    - "mix": where the shape keys put them (the active key's mix with the others, as
      drawn before modifiers), written back through the active key so that the mix
      lands where asked; the mesh's own vertices without keys;
    - "evaluated": where the viewport shows them (shape keys and modifiers), when the
      evaluated mesh has the same vertices (else as "key"; :attr:`shown` says which);
    - "key": the active shape key's own positions (the mesh's without keys).
    """

    def __init__(self, obj, edit_mode, vertex_group, read, depsgraph):
        mesh = obj.data
        self._key = None
        self._gain = None  # how far the mix moves per unit the active key moves, per vertex
        #: Read where the viewport shows the vertices (the shape-key mix and modifiers).
        self.shown = False
        if edit_mode:
            self._edit = EditMeshAccess(obj)
            local, selected = self._edit.read()
            indices = np.flatnonzero(selected)
        else:
            self._key = mesh.shape_keys.key_blocks[obj.active_shape_key_index] if mesh.shape_keys else None
            local = _read_key(self._key) if self._key is not None else read_vertices(mesh)
            indices = np.arange(len(local))
            if read == "evaluated":
                evaluated = _shown_vertices(obj, depsgraph)
                if evaluated is not None and len(evaluated) == len(local):
                    local, self.shown = evaluated, True
            elif read == "mix" and self._key is not None:
                local, self._gain = _key_mix(obj, mesh.shape_keys, self._key, len(local))
        weights = np.ones(len(local))
        if vertex_group:
            group = obj.vertex_groups.get(vertex_group)
            if group is None:
                raise UserError(
                    f"'{obj.name}' has no vertex group '{vertex_group}': "
                    f"it has {[g.name for g in obj.vertex_groups] or 'none'}"
                )
            weights = _group_weights(mesh, group.index)
            indices = indices[weights[indices] > 0]
        super().__init__(obj, edit_mode, local, indices, weights)

    def vertex_normals(self):
        """World-space unit vertex normals of the chosen vertices (the base mesh's); NaN
        rows for vertices in no face, whose normal Blender makes up (along their position),
        and for those only in faces of no area (a zero normal)."""
        mesh = self.obj.data
        normals = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertex_normals.foreach_get("vector", normals)
        normals = normals.reshape(-1, 3)[self.indices].astype(np.float64) @ np.linalg.inv(self.matrix[:3, :3])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        in_face = np.zeros(len(mesh.vertices), dtype=bool)
        in_face[read_corner_vertices(mesh)] = True
        # Only faces of no area meet at a vertex whose normal is zero: it has no direction either.
        normals[~in_face[self.indices] | ~np.any(normals, axis=1)] = np.nan
        return normals

    def write(self, world, moved):
        """Move the chosen vertices under ``moved`` (k,) bool to ``world`` (k, 3).

        The others keep their stored coordinates bit for bit.
        """
        local, changed = self._moved_local(world, moved)
        if self.edit_mode:
            self._edit.write(changed, local[changed])
            return
        mesh = self.obj.data
        if self._key is not None:
            if self._gain is not None:  # the key moves so that the mix moves as far as asked
                key = _read_key(self._key)
                key[changed] += (local[changed] - self._local[changed]) / self._gain[changed, None]
                local = key
            self._key.data.foreach_set("co", local.astype(np.float32).ravel())
            if self._key == mesh.shape_keys.reference_key:
                write_vertices(mesh, local)
            else:
                mesh.update()
        else:
            write_vertices(mesh, local)

    @property
    def movable(self):
        """(k,) bool: the chosen vertices a write can move (where the active shape key has
        no effect on the mix, it cannot move them)."""
        if self._gain is None:
            return np.ones(len(self.indices), dtype=bool)
        return np.abs(self._gain[self.indices]) > 1e-6

    @property
    def key_name(self):
        return None if self._key is None else self._key.name

    def store_colour_attribute(self, name, rgba, fill=(0.5, 0.5, 0.5, 1.0)):
        attribute = super().store_colour_attribute(name, rgba, fill)
        self.obj.data.color_attributes.active_color = attribute
        return attribute

    def _fill(self, attribute, layer_kind, field, values):
        """Fill a point attribute, through the BMesh in edit mode."""
        if self.edit_mode:
            self._edit.store_layer(layer_kind, attribute.name, values)
        else:
            attribute.data.foreach_set(field, values.ravel())
            self.obj.data.update()

    def select(self, mask):
        """Select exactly the chosen vertices under ``mask`` (edit mode through the BMesh)."""
        if self.edit_mode:
            self._edit.select_only(self.indices[mask])
            return
        flags = np.zeros(self.vertex_count, dtype=bool)
        flags[self.indices[mask]] = True
        self.obj.data.vertices.foreach_set("select", flags)
        self.obj.data.update()


class SourcePoints(_Source):
    """Chosen points of a point cloud or curves object: all of them in Object Mode, the
    selected ones in its Edit Mode, which works on the object's own data (a curves
    object's points are its control points, a Bezier point's handles moving with it)."""

    def __init__(self, obj, edit_mode, vertex_group):
        if vertex_group:
            raise UserError(f"'{obj.name}' is a {SOURCE_KINDS[obj.type]}, which has no vertex groups: "
                            "clear Vertex Group")
        local = read_point_positions(obj.data)
        indices = np.flatnonzero(read_point_selection(obj.data)) if edit_mode else np.arange(len(local))
        super().__init__(obj, edit_mode, local, indices, np.ones(len(local)))

    def vertex_normals(self):
        """NaN rows: points have no normal of their own."""
        return np.full((len(self.indices), 3), np.nan)

    def write(self, world, moved):
        """Move the chosen points under ``moved`` (k,) bool to ``world`` (k, 3); the others
        keep their stored coordinates bit for bit."""
        local, _ = self._moved_local(world, moved)
        write_point_positions(self.obj.data, local, self._local)

    def _fill(self, attribute, layer_kind, field, values):
        """Fill a point attribute: in Edit Mode too, on the object's own data."""
        attribute.data.foreach_set(field, values.ravel())
        self.obj.data.update_tag()

    def select(self, mask):
        """Select exactly the chosen points under ``mask`` (for curves selected by whole
        curves, the curves holding any of them)."""
        flags = np.zeros(self.vertex_count, dtype=bool)
        flags[self.indices[mask]] = True
        write_point_selection(self.obj.data, flags)


def measured_noun(sources):
    """What reports call the sources' chosen elements: "vertices", "points" or both."""
    kinds = {"vertices" if s.obj.type == 'MESH' else "points" for s in sources}
    return " and ".join(sorted(kinds, reverse=True))


def resolve_sources(context, targets, source="", vertex_group="", allow_target=False, read="mix"):
    """The vertices to work on: ``source``'s (names, one per line), edit mode's selection, or the selected objects',
    meshes in Object Mode read as ``read`` says (see :class:`SourceVertices`)."""
    if source:
        # A source in Edit Mode is read and written through its edit data (its selected
        # vertices or points, as when clicked there): its mesh is stale and would be replaced on leaving.
        objects = [source_object(name, "source") for name in source.split("\n")]
        edit_mode = any(obj.mode == 'EDIT' for obj in objects)
        for obj in objects:
            check_evaluated(obj, context.evaluated_depsgraph_get(), "source")
    elif context.mode in {'EDIT_MESH', 'EDIT_POINTCLOUD', 'EDIT_CURVES'}:
        objects, edit_mode = list(context.objects_in_mode_unique_data), True
    else:
        objects, edit_mode = _selected_sources(context, targets), False
    _check_own_data(objects)
    if not allow_target:
        for obj in objects:
            if obj in targets:
                raise UserError(f"'{obj.name}' is the target itself: choose another object as the source")
            shared = next((t for t in targets if obj.data == t.data), None)
            if shared is not None:
                raise UserError(
                    f"'{obj.name}' and the target '{shared.name}' share the {'mesh' if obj.type == 'MESH' else 'data'} "
                    f"'{obj.data.name}' (linked duplicates): what moves one moves the other; give the source its own "
                    "(Object > Relations > Make Single User > Object & Data)")
    kinds = [SourceVertices if obj.type == 'MESH' else SourcePoints for obj in objects]
    depsgraph = context.evaluated_depsgraph_get()
    sources = [SourceVertices(obj, edit_mode and obj.mode == 'EDIT', vertex_group, read, depsgraph)
               if kind is SourceVertices else kind(obj, edit_mode and obj.mode == 'EDIT', vertex_group)
               for kind, obj in zip(kinds, objects)]
    if sum(len(s.indices) for s in sources) == 0:
        if vertex_group:
            raise UserError(f"Nothing to do: no vertex is in the group '{vertex_group}'")
        noun = measured_noun(sources)
        what = f"no {noun} are selected" if edit_mode else f"the chosen objects have no {noun}"
        raise UserError(f"Nothing to do: {what}")
    return sources


def _selected_sources(context, targets):
    """The selected objects to work on. Members of a target collection that are selected
    are sources, left out of ``targets`` (changed in place) while other targets remain; a
    single target stays the target."""
    selected = [o for o in context.selected_objects if o.type in SOURCE_KINDS]
    objects = [o for o in selected if o not in targets]
    members = [o for o in selected if o in targets]
    if len(targets) > 1 and members and len(members) < len(targets):
        objects += members
        targets[:] = [t for t in targets if t not in members]
    if not objects:
        others = [o for o in context.selected_objects if o.type not in SOURCE_KINDS]
        if others:
            raise UserError(f"'{others[0].name}' is {a_kind(others[0])}, whose shape the tools cannot move or measure: "
                            "select mesh, point cloud or Curves (hair) objects, or convert it (Object > Convert > Mesh)")
        raise UserError("Nothing selected: select the mesh, point cloud or curves objects to work on "
                        "(other than the target)")
    return objects


def _check_own_data(objects):
    """A :class:`UserError` if two of the objects share one mesh (or point cloud or curves
    data): it holds one set of vertices and attributes, so what is written for one would
    be overwritten for the other."""
    owners = {}
    for obj in objects:
        first = owners.setdefault(obj.data.as_pointer(), obj)
        if first is not obj:
            kind = "mesh" if obj.type == 'MESH' else "data"
            raise UserError(
                f"'{first.name}' and '{obj.name}' share the {kind} '{obj.data.name}', which holds one set of "
                f"vertices for both: select only one of them, or give each its own {kind} "
                "(Object > Relations > Make Single User > Object & Data)"
            )


def _shown_vertices(obj, depsgraph):
    """The evaluated mesh's local vertex positions (shape-key mix, deforming modifiers), or
    None where Blender makes none."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        return None if mesh is None else read_vertices(mesh)
    finally:
        evaluated.to_mesh_clear()


def _key_mix(obj, keys, active, count):
    """The relative shape keys' mix (v, 3) and, per vertex, how far it moves per unit the
    ``active`` key moves: its own weight (value times vertex group; 1 for the reference
    key), less the weights of the keys relative to it. Absolute keys, or a pinned key
    (Shape Key Lock), show the active key alone: gain 1."""
    if not keys.use_relative or obj.show_only_shape_key:
        return _read_key(active), np.ones(count)
    reference = keys.reference_key
    mix = _read_key(reference)
    gain = np.full(count, 1.0 if active == reference else 0.0)
    for block in keys.key_blocks:
        if block == reference or block.mute or block.value == 0:
            continue
        weight = np.full(count, block.value)
        group = obj.vertex_groups.get(block.vertex_group) if block.vertex_group else None
        if group is not None:
            weight *= _group_weights(obj.data, group.index)
        mix += weight[:, None] * (_read_key(block) - _read_key(block.relative_key))
        if block == active:
            gain += weight
        if block.relative_key == active:
            gain -= weight
    return mix, gain


def _read_key(key):
    co = np.empty(len(key.data) * 3, dtype=np.float32)
    key.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _group_weights(mesh, group_index):
    # Vertex groups have no bulk accessor in Blender's Python API.
    weights = np.zeros(len(mesh.vertices))
    for vertex in mesh.vertices:
        for element in vertex.groups:
            if element.group == group_index:
                weights[vertex.index] = element.weight
    return weights
