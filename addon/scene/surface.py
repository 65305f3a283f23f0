"""Target objects' evaluated surfaces in world space, with their search structures.

Structures are cached per object and rebuilt only when the evaluated world-space
geometry (mesh, modifiers, transform) or the structure settings change: the cache key
is the geometry itself, compared exactly, so no change can be missed. Each build drops
the trees of objects that no longer exist under their names. Where only some
vertices moved (and some triangles changed), the cached structure is refitted instead
(see ``REFIT_SHARE``).
"""

import contextlib
import itertools
import time

import bpy
import numpy as np

from ... import core
from ..common import (NothingToSearch, UserError, check_evaluated, is_collection_instance, is_target_type,
                     target_object)
from .mesh_data import read_corner_vertices, read_point_positions, read_vertices, to_world
from .progress import progress_part

_cache = {}
# A target with as many vertices and triangles as when its tree was built, at most this
# share of them moved or changed since (edits, sculpt strokes, quads whose diagonals
# flipped), keeps its tree and refits it as a build fits (``tight``).
# Measured at 62k triangles, moving 1-25% of the vertices by up to 0.3 of the mesh's
# size: refits took 0.3-0.45 of a build and queries after them 0.95-1.3 times as long
# as on a fresh tree (the most for a quarter moved that far; 0.86-1.5 in a noisier
# run). When every vertex moves (a transform, a twist, a pose) the nodes' frames no
# longer fit: near queries after a refit ran 2-3 times slower, so those rebuild.
REFIT_SHARE = 0.25
# What a structure's items are called, per target element ("FACES" is searched as the
# evaluated mesh's triangles, "EDGES" as segments, "POINTS" as a point cloud).
ITEM_NAMES = {"FACES": "triangles", "EDGES": "edges", "POINTS": "points"}
# Each change to a surface's structure gets a new number (the overlay's batches follow it).
_revisions = itertools.count()


class TargetSurface:
    """Closest-point queries against one object's evaluated surface, in world space.

    Attributes
    ----------
    structure : core.SearchStructure
        Built (or refitted) over the world-space geometry the object had then.
    searched : core.SearchStructure or core.TransformedStructure
        What queries search: the structure, or the structure seen through the rigid
        move (and uniform scale) of the object since, when that is all that changed.
    element : str
        What of the object is searched: "FACES", "EDGES" or "POINTS".
    build_seconds : float
        Time the build or refit took (0 when the cache was up to date).
    update : str
        How the structure last followed the object: "built", "refitted", "moved" (its
        queries moved into its space) or "kept" (nothing changed).
    refitted : bool
        The structure's last change was a refit to moved vertices, not a build.
    revision : int
        Changes whenever the structure does (built or refitted).
    """

    def __init__(self, obj, element, vertices, triangles, corner_normals, placement, structure, build_seconds):
        self.name = obj.name
        self.element = element
        self.triangles = triangles
        self.structure = structure
        self._take(obj, vertices, corner_normals, placement, build_seconds)
        self.refitted = False
        self.update = "built"
        # Shares are counted from the geometry the tree was built for: many small edits
        # that add up to a large one rebuild it.
        self._built = vertices, triangles
        self._build_cost = build_seconds
        self._fresh_query_seconds = None  # a search's time right after the build
        self._extra_search_seconds = 0.0  # what searches after refits cost beyond it, together
        self._worn = False  # they came to cost more than a build

    def _take(self, obj, vertices, corner_normals, placement, build_seconds):
        self.matrix = np.array(obj.matrix_world)  # the transform the world-space structure has
        self.vertices = vertices
        self._seen = vertices  # the geometry last followed: the structure's, or moved from it
        # A mesh placed once: its object-space vertices and their world matrix (see read_surface).
        self.placement = placement
        self.corner_normals = corner_normals
        self.searched = self.structure
        self.build_seconds = build_seconds
        self.revision = next(_revisions)

    def follow(self, obj, vertices, triangles, corner_normals, placement, progress=None, animated=False, signed=False):
        """Take the object's current geometry if the counts stayed and at most
        ``REFIT_SHARE`` of the vertices and of the triangles differ from those the
        structure was built for, refitting it; False otherwise (it needs a new one). A
        generator that yields after each stage of the refit (see :func:`_timed_steps`).

        ``animated`` (a frame range, live measurement: every vertex may move each time)
        refits whatever moved, unless searches after refits came to cost more than a build
        (see :meth:`note_search`), and where only the object's transform changed moves the
        queries instead (``placement``, as :func:`read_surface` gives it, tells so): for
        ``signed`` distances only by a rotation, uniform scale and translation (see
        ``core.TransformedStructure``)."""
        self.update = "kept"
        if len(vertices) != len(self.vertices) or _count(triangles) != _count(self.triangles):
            return False
        same_triangles = triangles is None or np.array_equal(triangles, self.triangles)
        # What is searched now still fits (for an animated follow, a move of the queries may do).
        fits = self.searched is self.structure or (animated and (self.searched.scale is not None or not signed))
        if same_triangles and fits and np.array_equal(vertices, self._seen):
            self.corner_normals = corner_normals
            self.build_seconds = 0.0
            return True
        if same_triangles and np.array_equal(vertices, self.vertices):
            self.corner_normals = corner_normals
            self.searched, self._seen = self.structure, vertices
            self.build_seconds = 0.0
            return True
        if animated and same_triangles and placement is not None and self.placement is not None and np.array_equal(
                placement[0], self.placement[0]):
            try:
                searched = core.TransformedStructure(self.structure, _relative(self.placement[1], placement[1]))
            except ValueError:  # a mirror, or a transform that crushes the mesh
                searched = None
            if searched is not None and (searched.scale is not None or not signed):
                self.corner_normals = corner_normals  # read at the new transform
                self.searched, self.build_seconds, self.update = searched, 0.0, "moved"
                self._seen = vertices
                return True
        built_vertices, built_triangles = self._built
        if animated:
            if self._worn:
                return False
        else:
            moved = np.count_nonzero((vertices != built_vertices).any(axis=1))
            changed = 0 if same_triangles else np.count_nonzero((triangles != built_triangles).any(axis=1))
            if moved > REFIT_SHARE * len(vertices) or changed > REFIT_SHARE * _count(triangles):
                return False
        _, seconds = yield from _timed_steps(
            self.structure.refit_in_steps(vertices, None if same_triangles else triangles, tight=True), progress)
        self.triangles = triangles
        self._take(obj, vertices, corner_normals, placement, seconds)
        self.refitted = True
        self.update = "refitted"
        return True

    def move_to(self, obj, signed=False):
        """Follow a change of ``obj``'s transform alone (its mesh as when last followed):
        move the queries to where it is now, as :meth:`follow` does, without reading it.
        False where that cannot be done (instances, curves; a mirror; for ``signed``
        distances anything but a similarity)."""
        if self.placement is None:
            return False
        now = np.array(obj.matrix_world)
        try:
            searched = core.TransformedStructure(self.structure, _relative(self.placement[1], now))
        except ValueError:
            return False
        if searched.scale is None and signed:
            return False
        if self.corner_normals is not None:  # the same object-space normals, through the new transform
            normals = self.corner_normals
            self.corner_normals = CornerNormals(normals.local, normals.corners, now, normals.faces,
                                                normals.loop_triangles)
        self.searched, self.build_seconds, self.update = searched, 0.0, "moved"
        self._seen = None  # not read: the next follow compares the geometry anew
        return True

    def note_search(self, seconds):
        """Tell the surface a search of the same points as every time took ``seconds``.
        A refit keeps the tree's grouping of the items, which a large deformation makes
        loose: once the searches after refits have cost, together, more over a fresh
        tree's than a build of it took, animated follows rebuild (as one rents skis until
        the rent paid would have bought them: never more than twice the best cost)."""
        if self.update == "built":
            self._fresh_query_seconds = seconds
        elif self._fresh_query_seconds is not None and self.update == "refitted":
            self._extra_search_seconds += max(0.0, seconds - self._fresh_query_seconds)
            self._worn = self._extra_search_seconds > self._build_cost

    @property
    def item_name(self):
        return ITEM_NAMES[self.element]

    def normals(self, indices, barycentric, closest, points):
        """Unit directions to offset along from ``closest`` points on this surface, found
        for ``points``: the corner normals blended over each triangle; edges and points have
        no normal, so from them the direction away, towards the point (zero where it lies on one)."""
        if self.corner_normals is not None:
            return self.corner_normals.blended(indices, barycentric)
        away = points - closest
        length = np.linalg.norm(away, axis=1, keepdims=True)
        return np.divide(away, length, out=np.zeros_like(away), where=length > 0)


def _relative(built, now):
    """The 4x4 move from world matrix ``built`` to ``now``: ``now @ built^-1``, its last row exact."""
    linear = now[:3, :3] @ np.linalg.inv(built[:3, :3])
    moved = np.eye(4)
    moved[:3, :3] = linear
    moved[:3, 3] = now[:3, 3] - linear @ built[:3, 3]
    return moved


def _count(triangles):
    return 0 if triangles is None else len(triangles)


class CornerNormals:
    """The corner normals of a surface's triangles, taken to world space only where a
    match needs them (at 1M triangles that is 0.28 s less per read for 100k matches), and
    where each triangle comes from: ``faces`` (triangles,), the face (polygon) of its mesh
    Blender shows, and ``loop_triangles`` (triangles,), its index among that mesh's loop
    triangles (for instances, the instanced mesh's)."""

    def __init__(self, local, corners, matrix, faces, loop_triangles):
        self.local = local  # (corners, 3) float32, in the space ``matrix`` takes to world space
        self.corners = corners  # (triangles, 3): each triangle's corners
        self.faces, self.loop_triangles = faces, loop_triangles
        # Normals transform with the inverse transpose; it keeps them outward under mirroring.
        self.normal_matrix = np.linalg.inv(matrix[:3, :3]).T

    def blended(self, indices, barycentric):
        """Unit normals at points of triangles ``indices`` (k,) with weights
        ``barycentric`` (k, 3): the world-space unit corner normals, blended."""
        normals = self.local[self.corners[indices]].astype(np.float64) @ self.normal_matrix.T  # (k, 3, 3)
        normals /= np.maximum(np.linalg.norm(normals, axis=2, keepdims=True), 1e-300)
        blended = np.einsum("kc,kcj->kj", barycentric, normals)
        length = np.linalg.norm(blended, axis=1, keepdims=True)
        return np.divide(blended, length, out=np.zeros_like(blended), where=length > 0)


class Matches:
    """Closest points over one or more target surfaces.

    Attributes
    ----------
    points, distances, indices, barycentric : as in ``core.ClosestPoints`` (for a point
        cloud, ``indices`` are vertex indices and ``barycentric`` is (1, 0, 0))
    surface : ndarray, shape (n,), int64
        Which surface each match lies on (-1 where none was found).
    normals : ndarray, shape (n, 3)
        Interpolated unit surface normal at each match, or on edges and points the unit
        direction from the match to the point (NaN where none was found).
    """

    def __init__(self, surfaces, n):
        self.surfaces = surfaces
        self.points = np.full((n, 3), np.nan)
        self.distances = np.full(n, np.inf)
        self.indices = np.full(n, -1, dtype=np.int64)
        self.barycentric = np.full((n, 3), np.nan)
        self.surface = np.full(n, -1, dtype=np.int64)
        self.normals = np.full((n, 3), np.nan)

    @property
    def found(self):
        return self.indices >= 0

    def assign(self, where, other):
        """Take ``other``'s matches (over the same surfaces) for the points ``where``."""
        for name in ("points", "distances", "indices", "barycentric", "surface", "normals"):
            getattr(self, name)[where] = getattr(other, name)


def closest_on_surfaces(surfaces, points, max_distance=None, normals=None, progress=None, sign=None, workers=1):
    """The closest match over all ``surfaces`` for each world-space point.

    With ``sign`` ("pseudonormal" or "winding_number") distances are signed, negative
    inside the surface the match lies on. Points whose ``normals`` row is NaN (a vertex in
    no face) are matched without the facing filter.
    """
    points = np.asarray(points, dtype=np.float64)
    if normals is not None and np.isnan(normals).any():
        return _partly_facing(surfaces, points, max_distance, normals, progress, workers)
    matches = Matches(surfaces, len(points))
    limit = np.full(len(points), np.inf if max_distance is None else float(max_distance))
    for number, surface in enumerate(surfaces):
        # Each surface searches only within the best distance found on earlier ones.
        bound = np.minimum(limit, np.abs(matches.distances))
        if sign:
            result = surface.searched.signed_distances(points, method=sign, max_distance=bound)
        else:
            result = surface.searched.closest_points(
                points, max_distance=bound, normals=normals, workers=workers,
                progress=None if progress is None else progress_part(progress, number, len(surfaces)),
            )
        better = result.found & (np.abs(result.distances) < np.abs(matches.distances))
        for name in ("points", "distances", "indices"):
            getattr(matches, name)[better] = getattr(result, name)[better]
        # A point cloud's match is the point itself: all weight on it.
        matches.barycentric[better] = [1.0, 0.0, 0.0] if result.barycentric is None else result.barycentric[better]
        matches.surface[better] = number
        matches.normals[better] = surface.normals(result.indices[better], matches.barycentric[better],
                                                  result.points[better], points[better])
    return matches


def _partly_facing(surfaces, points, max_distance, normals, progress, workers):
    """:func:`closest_on_surfaces` with the facing filter for points with a normal only."""
    free = np.isnan(normals).any(axis=1)
    matches = Matches(surfaces, len(points))
    for number, (part, part_normals) in enumerate(((~free, normals[~free]), (free, None))):
        matches.assign(part, closest_on_surfaces(
            surfaces, points[part], max_distance, part_normals, workers=workers,
            progress=None if progress is None else progress_part(progress, number, 2)))
    return matches


def closest_in_slices(surfaces, points, slice_size=None, normals=None, progress=None, workers=1, **options):
    """:func:`closest_on_surfaces` (same options) over slices of ``slice_size`` points per
    worker, all at once without; a generator that yields after each slice and returns
    the :class:`Matches`. ``progress(done, total)`` counts over all the points."""
    points = np.asarray(points, dtype=np.float64)
    # Each worker needs blocks of its own in a slice, or the threads would have nothing to share.
    size = None if slice_size is None else slice_size * max(workers, 1)
    if size is None or size >= len(points):  # one call, its matches as they come
        matches = closest_on_surfaces(surfaces, points, normals=normals, progress=progress, workers=workers, **options)
        yield
        return matches
    # Slices of neighbours: in a random order they cost 1.3-1.4 times as much at 1M triangles.
    order = core.query_order(points)
    matches = Matches(surfaces, len(points))
    for start in range(0, len(points), size):
        part = order[start:start + size]
        matches.assign(part, closest_on_surfaces(
            surfaces, points[part], normals=None if normals is None else normals[part], workers=workers, **options,
            progress=None if progress is None else (lambda done, total, start=start, count=len(part): progress(
                start + done * count // max(total, 1), len(points)))))
        yield
    return matches


def resolve_targets(context, target="", collection=""):
    """Target objects: the named object, or the search targets of the named collection."""
    if target:
        objects = [target_object(target)]
    elif collection:
        group = bpy.data.collections.get(collection)
        if group is None:
            raise UserError(f"No collection named '{collection}' for the targets: check the spelling")
        # What Blender does not evaluate (disabled in the viewport) is not part of the scene's surface,
        # and a collection outside the scene is drawn (if at all) only where an instance of it puts it.
        depsgraph = context.evaluated_depsgraph_get()
        in_scene = context.view_layer.objects
        members = [o for o in group.all_objects if is_target_type(o)]
        objects = [o for o in members if o.name in in_scene and o.evaluated_get(depsgraph).is_evaluated]
        if members and not any(o.name in in_scene for o in members):
            instancers = [o.name for o in in_scene if is_collection_instance(o) and o.instance_collection == group]
            raise UserError(f"The target collection '{collection}' is not in the scene, so its objects are not where "
                            "they are drawn: " + (f"pick its instance '{instancers[0]}' as the target" if instancers
                                                  else "link it to the scene, or instance it and pick the instance"))
        if not objects:
            raise UserError(f"The target collection '{collection}' holds no objects to search (meshes, curves, "
                            "surfaces, texts, metaballs, point clouds, collection instances) enabled in the viewport")
    else:
        raise ValueError("resolve_targets needs a target or a collection name")
    return objects


def target_surface_steps(context, objects, structure, options, element, role="target", progress=None, animated=False,
                         signed=False):
    """The cached :class:`TargetSurface` of each object, ``structure`` (a name of
    ``core.STRUCTURES``) built with ``options`` over its ``element`` ("FACES", "EDGES"
    or "POINTS"), as a generator that yields after each stage of a build (not at all
    when the cache is up to date) and returns the surfaces, so that a tool answers Esc
    while a large tree is built; ``progress(done, total)`` follows the builds and
    ``role`` names the objects in messages. ``animated`` follows a changed surface as
    over frames, for ``signed`` distances if asked (see :meth:`TargetSurface.follow`).
    Builds run on the scene's Threads, as the searches do."""
    depsgraph = context.evaluated_depsgraph_get()
    workers = context.scene.closest_surface.threads
    surfaces = []
    for number, obj in enumerate(objects):
        part = None if progress is None else progress_part(progress, number, len(objects))
        surfaces.append((yield from _target_surface_steps(obj, depsgraph, structure, options, element, role, part,
                                                          animated, signed, workers)))
    return surfaces


def read_surface(obj, depsgraph, element="FACES"):
    """World-space vertices, the items to search and the corner normals of the evaluated
    mesh (for a curve, surface, text or metaball object, the mesh Blender makes of it;
    for a point cloud, its points), and of every mesh instance the object makes (Geometry
    Nodes, instancing, particles; for points also point clouds), each placed by its
    instance's transform.

    The items are, for ``element`` "FACES", the triangles with their :class:`CornerNormals`;
    for "EDGES", each edge as a triangle with a repeated corner, (a, b, b), which the core
    searches as a segment; for "POINTS", None (the vertices are the point cloud). Only
    faces have corner normals (None otherwise).
    """
    evaluated = obj.evaluated_get(depsgraph)
    # (part, world matrices (k, 4, 4)) pairs: each mesh read once, placed k times.
    placed = _instances(obj, depsgraph, element)
    if obj.type == 'POINTCLOUD':
        if element == "POINTS" and not placed:
            placed = [(_read_local(evaluated.data, element), np.array(evaluated.matrix_world, dtype=np.float64)[None])]
    elif obj.type == 'EMPTY':
        pass  # a collection instance: its instances are all there is
    elif obj.type != 'MESH':
        # The mesh Blender makes of a curve, text, ...: with Geometry Nodes the depsgraph
        # yields it as one of the object's instances; else (and for a bare curve's wire) to_mesh.
        placed = placed or [_own_mesh(evaluated, element)]
    elif not evaluated.is_instancer or evaluated.show_instancer_for_viewport:
        # An instancer's own mesh is not drawn unless it says so (Show Instancer).
        placed.insert(0, _own_mesh(evaluated, element))
    if len(placed) == 1 and len(placed[0][1]) == 1:  # a plain mesh: normals to world space lazily
        (local, _), matrix = placed[0][0], placed[0][1][0]
        return (*_place(placed[0][0], matrix, element), (local, matrix))
    return (*_joined([_place_copies(part, matrices, element) for part, matrices in placed], element), None)


def _own_mesh(evaluated, element):
    """``(part, world matrix (1, 4, 4))`` of an evaluated object's own mesh."""
    mesh = evaluated.to_mesh()
    try:
        return _read_local(mesh, element), np.array(evaluated.matrix_world, dtype=np.float64)[None]
    finally:
        evaluated.to_mesh_clear()


def _instances(obj, depsgraph, element):
    """``(part, world matrices)`` per mesh that ``obj`` instances (and, searching points,
    per point cloud: Geometry Nodes' distributed points), read while the depsgraph yields
    them (its instance objects last no longer)."""
    # Instancing and particles make the object an instancer; Geometry Nodes' instances do not.
    if not (obj.is_instancer or any(m.type == 'NODES' and m.show_viewport for m in obj.modifiers)):
        return []  # the scene's instances are not looked through for plain meshes
    parts, matrices = {}, {}
    for instance in depsgraph.object_instances:
        if not instance.is_instance or instance.parent is None or instance.parent.original != obj:
            continue
        if instance.object.type != 'MESH' and (instance.object.type != 'POINTCLOUD' or element != "POINTS"):
            continue
        mesh = instance.object.data
        key = mesh.as_pointer()
        if key not in parts:
            parts[key], matrices[key] = _read_local(mesh, element), []
        matrices[key].append(instance.matrix_world.copy())
    placed = []
    for key, part in parts.items():
        stack = np.array(matrices[key], dtype=np.float64)
        if element == "FACES":
            # A face's normal needs the inverse transform: an instance scaled to nothing has no surface.
            stack = stack[np.abs(np.linalg.det(stack[:, :3, :3])) >= 1e-30]
        if len(stack):
            placed.append((part, stack))
    return placed


def _read_local(mesh, element):
    """Object-space vertices and items of ``mesh`` (or of a point cloud, for points): for
    faces, each triangle's corners, every corner's vertex, the corner normals and each
    triangle's face; for edges, (a, b, b) rows; for points, None."""
    if isinstance(mesh, bpy.types.PointCloud):
        return read_point_positions(mesh), None
    local = read_vertices(mesh)
    if element == "EDGES":
        ends = np.empty(len(mesh.edges) * 2, dtype=np.int32)
        mesh.edges.foreach_get("vertices", ends)
        return local, ends.reshape(-1, 2).astype(np.int64)[:, [0, 1, 1]]
    if element != "FACES":
        return local, None
    corners = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("loops", corners)
    corner_vertices = read_corner_vertices(mesh)
    normals = np.empty(len(mesh.corner_normals) * 3, dtype=np.float32)
    mesh.corner_normals.foreach_get("vector", normals)
    faces = np.empty(len(mesh.loop_triangles), dtype=np.int32)
    mesh.loop_triangles.foreach_get("polygon_index", faces)
    return local, (corners.reshape(-1, 3), corner_vertices, normals.reshape(-1, 3), faces)


def _place(part, matrix, element):
    """A part from :func:`_read_local` in world space by ``matrix``: (vertices, items, normals)."""
    local, items = part
    if element != "FACES":
        return to_world(local, matrix), items, None
    corners, corner_vertices, normals, faces = items
    if np.linalg.det(matrix[:3, :3]) < 0:
        # A mirroring transform turns every triangle over in world space: reversed
        # corners keep the surface facing out (signs of signed distances, facing tests).
        corners = corners[:, ::-1]
    return to_world(local, matrix), corner_vertices[corners].astype(np.int64), CornerNormals(
        normals, corners, matrix, faces, np.arange(len(faces), dtype=np.int32))


def _place_copies(part, matrices, element):
    """A part placed by each of ``matrices`` (k, 4, 4) at once: world vertices (k v, 3),
    items renumbered to them and, for faces, world corner normals, each triangle's
    corners among them (mirrored copies reversed, as in :func:`_place`), its face and its
    loop triangle."""
    local, items = part
    linear, shift = matrices[:, :3, :3], matrices[:, :3, 3]
    copies = np.arange(len(matrices))[:, None, None]
    vertices = (local @ linear.transpose(0, 2, 1) + shift[:, None]).reshape(-1, 3)
    if element == "POINTS":
        return vertices, None, None
    if element == "EDGES":
        return vertices, (items + copies * len(local)).reshape(-1, 3), None
    corners, corner_vertices, normals, faces = items
    mirrored = (np.linalg.det(linear) < 0)[:, None, None]
    corners = np.where(mirrored, corners[:, ::-1], corners)  # (k, m, 3)
    triangles = corner_vertices.astype(np.int64)[corners] + copies * len(local)
    # The inverse transpose is the cofactor matrix over the determinant; of that only its
    # sign matters, as the normals are made unit length (before float32 could lose them).
    rows = linear[:, 0], linear[:, 1], linear[:, 2]
    cofactors = np.stack([np.cross(rows[1], rows[2]), np.cross(rows[2], rows[0]), np.cross(rows[0], rows[1])], axis=1)
    cofactors *= np.where(mirrored, -1.0, 1.0)
    world_normals = (normals @ cofactors.transpose(0, 2, 1)).reshape(-1, 3)
    world_normals /= np.maximum(np.linalg.norm(world_normals, axis=1, keepdims=True), 1e-300)
    corners = (corners + copies * len(normals)).reshape(-1, 3)
    own = (np.tile(faces, len(matrices)), np.tile(np.arange(len(faces), dtype=np.int32), len(matrices)))
    return vertices, triangles.reshape(-1, 3), (world_normals.astype(np.float32), corners, *own)


def _joined(placed, element):
    """Parts from :func:`_place_copies` as one surface: vertices stacked, items and corners renumbered."""
    if not placed:
        return np.empty((0, 3)), None if element == "POINTS" else np.empty((0, 3), dtype=np.int64), None
    vertices = np.concatenate([vertices for vertices, _, _ in placed])
    if element == "POINTS":
        return vertices, None, None
    starts = np.cumsum([0] + [len(vertices) for vertices, _, _ in placed[:-1]])
    items = np.concatenate([items + start for (_, items, _), start in zip(placed, starts)])
    if element != "FACES":
        return vertices, items, None
    tables = [normals for _, _, normals in placed]
    loop_starts = np.cumsum([0] + [len(table[0]) for table in tables[:-1]])
    corners = np.concatenate([table[1] + start for table, start in zip(tables, loop_starts)])
    world, faces, loop_triangles = (np.concatenate([table[k] for table in tables]) for k in (0, 2, 3))
    return vertices, items, CornerNormals(world, corners, np.eye(4), faces, loop_triangles)


def check_positions(owner, world):
    """A :class:`UserError` unless every world-space position is one the core takes."""
    if not np.all(np.isfinite(world)):
        raise UserError(f"{owner} has non-finite vertex positions (NaN or inf)")
    if world.size and np.abs(world).max() > core.COORDINATE_LIMIT:
        raise UserError(f"{owner} has vertices beyond +-{core.COORDINATE_LIMIT:g} in world space: scale it down")


def _target_surface_steps(obj, depsgraph, structure_name, options, element, role, progress, animated, signed, workers):
    """The cached :class:`TargetSurface` of ``obj``'s ``element``, rebuilt when anything
    changed (refitted or moved as :meth:`TargetSurface.follow` can): a generator that
    yields after each stage of a build (see :func:`target_surface_steps`)."""
    check_evaluated(obj, depsgraph, role)
    owner = f"The {role} '{obj.name}'"
    # Faces need the inverse transform for their normals; edges and points do not.
    if element == "FACES" and abs(np.linalg.det(np.array(obj.matrix_world)[:3, :3])) < 1e-30:
        raise UserError(f"{owner} has a zero scale: it has no surface to search")
    key = (structure_name, tuple(sorted(options.items())), element)
    cached = _cache.get(obj.name_full)
    if cached is not None and cached[0] == key and obj.name_full in _known and (
            not _known[obj.name_full] or cached[1].move_to(obj, signed)):
        return cached[1]  # the caller knows the geometry is as cached: not read again
    vertices, triangles, corner_normals, placement = read_surface(obj, depsgraph, element)
    # Only a target's element is the user's choice.
    is_target = role == "target"
    if element != "POINTS" and len(triangles) == 0:
        what = element.lower()
        # A point cloud has points only (unless Geometry Nodes make a mesh of it).
        others = "Edges or Points" if element == "FACES" and obj.type != 'POINTCLOUD' else "Points"
        raise NothingToSearch(what, f"{owner} has no {what}: pick a mesh with {what}"
                              + (f", or set Target Element to {others}" if is_target else ""))
    if len(vertices) == 0:
        raise NothingToSearch("vertices", f"{owner} has no vertices: pick a mesh with some")
    check_positions(owner, vertices)
    if cached is not None and cached[0] == key:
        try:
            followed = yield from cached[1].follow(obj, vertices, triangles, corner_normals, placement, progress,
                                                      animated, signed)
        except BaseException:  # Esc or a failure during a refit: that tree is neither old nor new
            del _cache[obj.name_full]
            raise
        if followed:
            return cached[1]
    # The stale tree, and those of objects deleted or renamed since, go before the build:
    # they would add to its peak memory (some 300 MB per tree at 1M triangles).
    _cache.pop(obj.name_full, None)
    existing = {o.name_full for o in bpy.data.objects}
    for name in [name for name in _cache if name not in existing]:
        del _cache[name]
    structure, seconds = yield from _timed_steps(
        core.STRUCTURES[structure_name].build_in_steps(vertices, triangles, workers=workers, **options), progress)
    surface = TargetSurface(obj, element, vertices, triangles, corner_normals, placement, structure, seconds)
    _cache[obj.name_full] = (key, surface)
    return surface


def _timed_steps(steps, progress):
    """``yield from`` the generator ``steps`` of a core build or refit, which yields the
    fraction done, telling ``progress(done, total)`` (if any) of each; returns its value
    and the seconds spent in its own stages, not in the waits between them."""
    seconds = 0.0
    while True:
        start = time.perf_counter()
        try:
            fraction = next(steps)
        except StopIteration as finished:
            seconds += time.perf_counter() - start
            if progress is not None:
                progress(1000, 1000)
            return finished.value, seconds
        seconds += time.perf_counter() - start
        if progress is not None:
            progress(int(1000 * fraction), 1000)
        yield


# Objects a caller knows from Blender's depsgraph to be as cached, by name: False where
# nothing changed, True where only the transform may have (see known_targets).
_known = {}


@contextlib.contextmanager
def known_targets(unchanged=(), moved=()):
    """Within it, the cached surfaces of the objects named in ``unchanged`` are taken as
    they are, and those of ``moved`` (their meshes as cached, only their transforms
    changed) moved to where they are now, without reading their meshes again: for a
    caller that knows so from Blender's depsgraph (Live; at a million triangles the read
    and compare take some 0.45 s)."""
    _known.update(dict.fromkeys(unchanged, False))
    _known.update(dict.fromkeys(moved, True))
    try:
        yield
    finally:
        _known.clear()


def cached_surface(name):
    """The cached surface of the object called ``name``, or None."""
    cached = _cache.get(name)
    return None if cached is None else cached[1]


def clear_cache():
    _cache.clear()
