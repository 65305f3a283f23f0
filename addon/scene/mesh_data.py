"""Moving mesh, point cloud and curves data between Blender and numpy, in world space,
without per-vertex loops."""

import bmesh
import numpy as np


def world_matrix(obj):
    """``obj.matrix_world`` as a float64 (4, 4) array."""
    return np.array(obj.matrix_world, dtype=np.float64)


def to_world(local, matrix):
    return local @ matrix[:3, :3].T + matrix[:3, 3]


def to_local(world, matrix):
    """Inverse of :func:`to_world`; raises ``numpy.linalg.LinAlgError`` for singular matrices."""
    linear = np.linalg.inv(matrix[:3, :3])
    return (world - matrix[:3, 3]) @ linear.T


def read_vertices(mesh):
    """Local vertex positions, (v, 3) float64."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def read_point_positions(geometry):
    """Local point positions of a point cloud or curves data (a curve's control points),
    (n, 3) float64."""
    co = np.empty(len(geometry.points) * 3, dtype=np.float32)
    if len(co):
        geometry.attributes["position"].data.foreach_get("vector", co)
    return co.reshape(-1, 3).astype(np.float64)


def read_point_selection(geometry):
    """The selected points of a point cloud or curves data, (n,) bool: its ".selection"
    attribute (a float one selects where above 0; on curves, whole curves' points where it
    selects curves), every point where it has none."""
    attribute = geometry.attributes.get(".selection")
    if attribute is None or not len(geometry.points):
        return np.ones(len(geometry.points), dtype=bool)
    values = np.empty(len(attribute.data), dtype=bool if attribute.data_type == 'BOOLEAN' else np.float32)
    attribute.data.foreach_get("value", values)
    if attribute.domain == 'CURVE':
        return np.repeat(values > 0, np.diff(_curve_offsets(geometry)))
    return values > 0


def write_point_selection(geometry, flags):
    """Select exactly the points ``flags`` (n,) bool of a point cloud or curves data; curves
    that select whole curves (their selection domain) select those holding any of them."""
    domain = getattr(geometry, "selection_domain", 'POINT')  # point clouds select points
    if domain == 'CURVE' and len(flags):  # every curve has a point (Blender's rule)
        flags = np.logical_or.reduceat(flags, _curve_offsets(geometry)[:-1])
    attributes = geometry.attributes
    attribute = attributes.get(".selection")
    if attribute is not None and (attribute.domain != domain or attribute.data_type != 'BOOLEAN'):
        attributes.remove(attribute)
        attribute = None
    if attribute is None:
        attribute = attributes.new(".selection", 'BOOLEAN', domain)
    attribute.data.foreach_set("value", flags)
    geometry.update_tag()


def write_point_positions(geometry, local, previous):
    """Set every point position of a point cloud or curves data from a (n, 3) array, each
    Bezier handle moved as far as its point (from ``previous``), and tag it changed."""
    for name in ("handle_left", "handle_right"):
        handles = geometry.attributes.get(name)
        if handles is not None and handles.domain == 'POINT' and len(local):
            co = np.empty(len(local) * 3, dtype=np.float32)
            handles.data.foreach_get("vector", co)
            moved = co.reshape(-1, 3).astype(np.float64) + (local - previous)
            handles.data.foreach_set("vector", moved.astype(np.float32).ravel())
    geometry.attributes["position"].data.foreach_set("vector", np.ascontiguousarray(local, dtype=np.float32).ravel())
    geometry.update_tag()


def _curve_offsets(curves):
    """The first point of every curve, and the point count at the end, (curves + 1,) int."""
    offsets = np.empty(len(curves.curves) + 1, dtype=np.int32)
    curves.curve_offset_data.foreach_get("value", offsets)
    return offsets


def read_corner_vertices(mesh):
    """The vertex of every face corner, (corners,) int32: one attribute array, at 1M
    triangles 0.16 s faster than the triangles' "vertices", looked up one by one. In
    Edit Mode the attributes are the BMesh's, without it: there the corners say."""
    corner_vertices = np.empty(len(mesh.loops), dtype=np.int32)
    if mesh.is_editmode:
        mesh.loops.foreach_get("vertex_index", corner_vertices)
    elif len(corner_vertices):
        mesh.attributes[".corner_vert"].data.foreach_get("value", corner_vertices)
    return corner_vertices


def read_selection(mesh):
    """Vertex selection flags, (v,) bool."""
    flags = np.empty(len(mesh.vertices), dtype=bool)
    mesh.vertices.foreach_get("select", flags)
    return flags


def write_vertices(mesh, local):
    """Set every vertex position from a (v, 3) array and tag the mesh for redraw."""
    mesh.vertices.foreach_set("co", np.ascontiguousarray(local, dtype=np.float32).ravel())
    mesh.update()


class EditMeshAccess:
    """Read and write the vertex positions of a mesh in edit mode.

    Edit mode keeps its own BMesh; ``mesh.vertices`` is refreshed from it with
    ``update_from_editmode`` for fast reading, and positions are written back through
    the BMesh so that edit-mode undo records them.
    """

    def __init__(self, obj):
        self.obj = obj
        obj.update_from_editmode()
        self.mesh = obj.data

    def read(self):
        return read_vertices(self.mesh), read_selection(self.mesh)

    def write(self, indices, local):
        bm = bmesh.from_edit_mesh(self.mesh)
        bm.verts.ensure_lookup_table()
        verts = bm.verts
        # BMesh has no bulk setter; this loop only runs over the moved vertices.
        for index, co in zip(indices.tolist(), local.tolist()):
            verts[index].co = co
        bmesh.update_edit_mesh(self.mesh, loop_triangles=False, destructive=False)
        self.obj.update_from_editmode()

    def select_only(self, indices):
        """Select exactly the vertices ``indices`` (and deselect edges and faces)."""
        bm = bmesh.from_edit_mesh(self.mesh)
        bm.verts.ensure_lookup_table()
        for element in (*bm.verts, *bm.edges, *bm.faces):
            element.select = False
        for index in indices.tolist():
            bm.verts[index].select = True
        bm.select_flush(True)
        bmesh.update_edit_mesh(self.mesh, loop_triangles=False, destructive=False)

    def store_layer(self, kind, name, values):
        """Write one value per vertex into the BMesh layer behind a point attribute.

        ``kind`` is the BMesh layer type: "float" for a float attribute, "float_vector"
        for a vector one (``values`` then has 3 columns), "float_color" for a colour
        attribute (4 columns).
        """
        bm = bmesh.from_edit_mesh(self.mesh)
        layers = getattr(bm.verts.layers, kind)
        layer = layers.get(name) or layers.new(name)
        for vertex, value in zip(bm.verts, values.tolist()):
            vertex[layer] = value
        bmesh.update_edit_mesh(self.mesh, loop_triangles=False, destructive=False)
