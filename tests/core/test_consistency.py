"""One consistency suite run over every search structure against brute-force oracles.

Tolerance: distances within 1e-12 of max(distance, mesh size), closest points likewise,
indices equal except at exact ties (where the oracle's distance to our triangle must
equal its minimum).
"""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

import closest_surface as core
from meshes import STRUCTURES, mesh_or_cloud, random_mesh, run_steps, small_leaves, sphere_mesh
from oracle import (all_pairs, assert_brute_force_distances, closest_on_mesh, closest_on_triangles, exact_closest_on_mesh,
                    fraction_sqrt)

REL = 1e-12


def size_of(vertices):
    return float(np.ptp(vertices, axis=0).max()) or 1.0


def check_exact(structure_cls, vertices, triangles, points, refit_from=None, refit_from_triangles=None, **options):
    """Compare against the rational (exact) oracle: for small cases. With ``refit_from``
    the structure is built on those vertices (and ``refit_from_triangles``) and
    refitted onto ``vertices`` (and ``triangles``)."""
    built_triangles = triangles if refit_from_triangles is None else refit_from_triangles
    structure = structure_cls(vertices if refit_from is None else refit_from, built_triangles, **options)
    if refit_from is not None:
        structure.refit(vertices, None if refit_from_triangles is None else triangles)
    result = structure.closest_points(points)
    distances, winners = exact_closest_on_mesh(points, vertices, triangles)
    tol = REL * np.maximum(distances, size_of(vertices))
    np.testing.assert_array_less(np.abs(result.distances - distances), tol + 1e-300)
    for i, w in enumerate(winners):
        assert result.indices[i] in w or _within(result, i, points, vertices, triangles, distances[i], tol[i])
    # The returned point lies on the returned triangle and is at the returned distance,
    # up to the rounding of world coordinates themselves (a few ulps of their magnitude).
    # (+1e-300: at subnormal scales both sides round to 0 and must still pass.)
    point_tol = tol * 4 + 8 * np.finfo(float).eps * np.abs(vertices).max() + 1e-300
    tri = vertices[triangles[result.indices]]
    rebuilt = np.einsum("nc,ncj->nj", result.barycentric, tri)
    np.testing.assert_array_less(np.linalg.norm(rebuilt - result.points, axis=1), point_tol)
    np.testing.assert_array_less(np.abs(scaled_norms(result.points - points) - result.distances), point_tol)
    assert np.all(result.barycentric >= -1e-9) and np.allclose(result.barycentric.sum(axis=1), 1.0)
    return result


def scaled_norms(rows):
    """Row lengths that neither under- nor overflow: of the rows over their largest magnitude."""
    scale = np.abs(rows).max(axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    return np.linalg.norm(rows / scale, axis=1) * scale[:, 0]


def _within(result, i, points, vertices, triangles, best, tol):
    from oracle import exact_squared_distance

    d = fraction_sqrt(exact_squared_distance(points[i], *vertices[triangles[result.indices[i]]]))
    return abs(d - best) <= tol


def check_float(structure_cls, vertices, triangles, points, **options):
    """Compare against the float64 oracle: for larger, well-conditioned cases."""
    result = structure_cls(vertices, triangles, **options).closest_points(points)
    expected_points, distances, indices = closest_on_mesh(points, vertices, triangles)
    tol = REL * np.maximum(distances, size_of(vertices)) * 10
    np.testing.assert_array_less(np.abs(result.distances - distances), tol)
    differ = result.indices != indices
    if differ.any():
        # Only ties may differ: the oracle must find our triangle as close as its own.
        ours = triangles[result.indices[differ]]
        _, sq = closest_on_triangles(points[differ], *(vertices[ours[:, k]] for k in range(3)))
        np.testing.assert_array_less(np.abs(np.sqrt(sq) - distances[differ]), tol[differ])
    np.testing.assert_array_less(np.linalg.norm(result.points - expected_points, axis=1)[~differ], tol[~differ] * 10)
    return result


@pytest.fixture(params=STRUCTURES, ids=lambda c: c.__name__)
def structure_cls(request):
    return request.param


def test_random_mesh_and_points(structure_cls):
    rng = np.random.default_rng(7)
    vertices, triangles = random_mesh(rng)
    points = rng.normal(size=(1500, 3)) * 1.5
    check_float(structure_cls, vertices, triangles, points)


def test_closed_sphere_near_and_far(structure_cls):
    rng = np.random.default_rng(8)
    vertices, triangles = sphere_mesh()
    directions = rng.normal(size=(2000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = np.concatenate([rng.uniform(0.9, 1.1, 1000), rng.uniform(0.0, 5.0, 1000)])
    check_float(structure_cls, vertices, triangles, directions * radii[:, None])


def test_obtuse_corner_trap(structure_cls):
    # The if/elif region chain answers 0.5 here; the truth is about 0.304.
    vertices = np.array([[0.0, 0, 0], [-1, 0.1, 0], [1, 0, 0]])
    result = check_exact(structure_cls, vertices, np.array([[0, 1, 2]]), np.array([[-0.4, -0.01, 0.3]]))
    assert result.distances[0] == pytest.approx(0.30415, abs=1e-4)


ADVERSARIAL = {
    "needle": (np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1e-9, 0], [0.2, 1e-7, 1e-8]]), np.array([[0, 1, 2], [0, 3, 1]])),
    "obtuse": (np.array([[0.0, 0, 0], [-1, 0.1, 0], [1, 0, 0], [0, -0.02, 0.5]]), np.array([[0, 1, 2], [0, 2, 3]])),
    "collinear": (np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 0, 1]]), np.array([[0, 1, 2], [2, 1, 0], [1, 2, 3]])),
    "coincident": (np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [1, 0, 0]]), np.array([[0, 1, 1], [0, 0, 0], [0, 1, 2]])),
    "duplicated": (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2], [0, 1, 2], [1, 2, 0], [2, 1, 0]])),
    "coplanar_overlap": (
        np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, 0], [3, 0.5, 0], [0.5, 3, 0]]),
        np.array([[0, 1, 2], [3, 4, 5], [0, 4, 5]]),
    ),
    "single": (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])),
    # A detail a millionth of the mesh's size, far from its centre: frames and boxes of
    # tiny nodes computed among coordinates of 1e3.
    "mixed_scales": (
        np.vstack([np.random.default_rng(2).normal(size=(8, 3)) * 1e3,
                   np.random.default_rng(3).normal(size=(8, 3)) * 1e-3 + [500.0, -300.0, 200.0]]),
        np.vstack([np.random.default_rng(4).integers(0, 8, size=(10, 3)),
                   np.random.default_rng(5).integers(8, 16, size=(10, 3))]),
    ),
}


def adversarial_queries(vertices, triangles, rng):
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    s = size_of(vertices)
    on_vertices = vertices
    on_edges = np.vstack([(a + b) / 2, a + 0.3 * (c - a), b + 0.7 * (c - b)])
    on_faces = (a + b + c) / 3
    near = rng.normal(size=(20, 3)) * s + vertices.mean(axis=0)
    far = rng.normal(size=(5, 3)) * 1e6 * s
    return np.vstack([on_vertices, on_edges, on_faces, near, far])


@pytest.mark.parametrize("case", sorted(ADVERSARIAL))
def test_adversarial_meshes_exact(structure_cls, case):
    vertices, triangles = ADVERSARIAL[case]
    points = adversarial_queries(vertices, triangles, np.random.default_rng(3))
    check_exact(structure_cls, vertices, triangles, points, **small_leaves(structure_cls))


@pytest.mark.parametrize("case", sorted(ADVERSARIAL))
def test_adversarial_meshes_exact_after_refit(structure_cls, case):
    # Built on a perturbed copy and refitted onto the mesh: the refit turns its
    # triangles (degenerate ones too) from the perturbed frames.
    vertices, triangles = ADVERSARIAL[case]
    rng = np.random.default_rng(5)
    perturbed = vertices + rng.normal(scale=0.1 * size_of(vertices), size=vertices.shape)
    points = adversarial_queries(vertices, triangles, rng)
    check_exact(structure_cls, vertices, triangles, points, refit_from=perturbed, **small_leaves(structure_cls))


@pytest.mark.parametrize("case", sorted(ADVERSARIAL))
def test_adversarial_meshes_exact_after_refit_onto_other_triangles(structure_cls, case):
    # Built on other triangles (the rows shuffled, some corners turned or reversed) and
    # refitted onto the mesh's: every item takes another's place in the tree.
    vertices, triangles = ADVERSARIAL[case]
    rng = np.random.default_rng(6)
    perturbed = vertices + rng.normal(scale=0.1 * size_of(vertices), size=vertices.shape)
    corners = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]])[rng.integers(0, 4, len(triangles))]
    other = np.take_along_axis(triangles[rng.permutation(len(triangles))], corners, axis=1)
    points = adversarial_queries(vertices, triangles, rng)
    check_exact(structure_cls, vertices, triangles, points, refit_from=perturbed, refit_from_triangles=other,
                **small_leaves(structure_cls))


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1.0, 1e3, 1e6])
@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_scales_and_far_from_origin(structure_cls, scale, offset):
    rng = np.random.default_rng(11)
    vertices, triangles = sphere_mesh(8)
    vertices = vertices * scale + offset
    points = np.vstack([rng.normal(size=(15, 3)) * scale * 1.3 + offset, vertices[:5]])
    check_exact(structure_cls, vertices, triangles, points, **small_leaves(structure_cls))


@pytest.mark.filterwarnings("error")
def test_largest_coordinates_exact(structure_cls):
    # Coordinates near COORDINATE_LIMIT: their squares, summed over a node's items in
    # float32, would overflow (float32 copies must be scaled first).
    rng = np.random.default_rng(13)
    vertices, triangles = sphere_mesh(16)
    vertices = vertices * core.COORDINATE_LIMIT
    points = np.clip(rng.normal(size=(6, 3)) * 0.6, -1, 1) * core.COORDINATE_LIMIT
    check_exact(structure_cls, vertices, triangles, np.vstack([points, vertices[:3]]))


@pytest.mark.filterwarnings("error")
def test_subnormal_scale_builds_without_overflow(structure_cls):
    # Extents near 1e-310: the reciprocal of the extent overflows, so no scale factor may
    # use it. (Squared distances underflow to 0 there, so only sanity can be asserted.)
    rng = np.random.default_rng(12)
    vertices, triangles = sphere_mesh(6)
    vertices = vertices * 1e-310
    points = rng.normal(size=(15, 3)) * 1.3e-310
    result = structure_cls(vertices, triangles, **small_leaves(structure_cls)).closest_points(points)
    assert result.found.all() and np.all(result.indices < len(triangles))
    assert np.all(result.points >= vertices.min(axis=0)) and np.all(result.points <= vertices.max(axis=0))


coordinate = st.floats(-100, 100, allow_nan=False, width=64)


@settings(max_examples=40, deadline=None)
@given(
    vertices=hnp.arrays(np.float64, st.tuples(st.integers(3, 9), st.just(3)), elements=coordinate),
    data=st.data(),
)
def test_hypothesis_meshes(vertices, data):
    n = len(vertices)
    triangles = data.draw(hnp.arrays(np.int64, st.tuples(st.integers(1, 10), st.just(3)), elements=st.integers(0, n - 1)))
    points = data.draw(hnp.arrays(np.float64, st.tuples(st.integers(1, 6), st.just(3)), elements=coordinate))
    # Queries on the mesh's own vertices and edges are the hardest cases.
    points = np.vstack([points, vertices[:2], (vertices[triangles[0, 0]] + vertices[triangles[0, 1]]) / 2])
    for structure_cls in STRUCTURES:
        check_exact(structure_cls, vertices, triangles, points, **small_leaves(structure_cls))


def test_point_cloud(structure_cls):
    rng = np.random.default_rng(5)
    cloud = rng.normal(size=(700, 3))
    points = np.vstack([rng.normal(size=(600, 3)) * 2, cloud[:50]])
    result = structure_cls(cloud).closest_points(points)
    d = np.linalg.norm(points[:, None] - cloud[None], axis=2)
    np.testing.assert_allclose(result.distances, d.min(axis=1), rtol=1e-13, atol=1e-15)
    assert np.array_equal(result.indices, d.argmin(axis=1))
    np.testing.assert_array_equal(result.points, cloud[result.indices])
    assert result.barycentric is None


def test_one_point_cloud(structure_cls):
    result = structure_cls(np.array([[1.0, 2, 3]])).closest_points(np.array([[0.0, 0, 0], [1, 2, 3]]))
    np.testing.assert_allclose(result.distances, [np.sqrt(14), 0])
    assert result.indices.tolist() == [0, 0]


def test_ties_resolve_to_lowest_index(structure_cls):
    # Four copies of one triangle, listed in shuffled order, and a duplicate cloud point.
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    triangles = np.array([[1, 2, 0], [0, 1, 2], [2, 0, 1], [0, 1, 2]])
    points = np.random.default_rng(2).normal(size=(50, 3))
    assert np.all(structure_cls(vertices, triangles).closest_points(points).indices == 0)
    cloud = np.array([[5.0, 5, 5], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    assert np.all(structure_cls(cloud).closest_points(points * 0.1).indices == 1)


def test_max_distance_scalar_and_per_point(structure_cls):
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    triangles = np.array([[0, 1, 2]])
    points = np.array([[0.2, 0.2, 0.5], [0.2, 0.2, 2.0], [0.2, 0.2, 0.0], [0.2, 0.2, 1.0]])
    structure = structure_cls(vertices, triangles)
    result = structure.closest_points(points, max_distance=1.0)
    assert result.indices.tolist() == [0, -1, 0, 0]  # 1.0 exactly is within (inclusive)
    assert np.isinf(result.distances[1]) and np.all(np.isnan(result.points[1])) and np.all(np.isnan(result.barycentric[1]))
    per_point = structure.closest_points(points, max_distance=[0.4, 3.0, 0.0, 0.0])
    assert per_point.indices.tolist() == [-1, 0, 0, -1]
    np.testing.assert_allclose(per_point.distances[[1, 2]], [2.0, 0.0])
    assert per_point.found.tolist() == [False, True, True, False]


def test_empty_query(structure_cls):
    result = structure_cls(np.eye(3), np.array([[0, 1, 2]])).closest_points(np.empty((0, 3)))
    assert result.points.shape == (0, 3) and result.distances.shape == (0,) and result.indices.shape == (0,)


def test_float32_input_is_widened(structure_cls):
    rng = np.random.default_rng(4)
    vertices, triangles = random_mesh(rng, 50, 60)
    points = rng.normal(size=(100, 3)).astype(np.float32)
    a = structure_cls(vertices.astype(np.float32), triangles).closest_points(points)
    b = structure_cls(vertices.astype(np.float32).astype(np.float64), triangles).closest_points(points.astype(np.float64))
    assert a.distances.dtype == np.float64
    np.testing.assert_array_equal(a.distances, b.distances)


@pytest.mark.parametrize("inner_scale", [0.98, 0.7])
def test_normals_keep_only_facing_triangles(structure_cls, inner_scale):
    # A shell: an outward-facing sphere and inside it an inward-facing one, thin or
    # thick. With outward normals only the outer sphere's triangles may match; the
    # oracle applies the same rule to every (point, triangle) pair. In the thick shell
    # the points inside are nearer the inner sphere's items than any outer one: no
    # bound taken from an item may come from a triangle that does not face the point.
    rng = np.random.default_rng(14)
    vertices, triangles = sphere_mesh(16)
    inner = (vertices * inner_scale, triangles[:, ::-1])  # faces point inwards
    shell_vertices = np.vstack([vertices, inner[0]])
    shell_triangles = np.vstack([triangles, inner[1] + len(vertices)])
    points = rng.normal(size=(300, 3))
    points *= (rng.uniform(0.5, 1.5, 300) / np.linalg.norm(points, axis=1))[:, None]
    normals = points * rng.uniform(0.5, 2.0, (300, 1))  # outward, not unit
    result = structure_cls(shell_vertices, shell_triangles).closest_points(points, normals=normals)
    a, b, c = (shell_vertices[shell_triangles[:, k]] for k in range(3))
    face_normals = np.cross(b - a, c - a)
    facing = face_normals @ normals.T > 0  # (m, n)
    _, sq = closest_on_triangles(
        np.repeat(points, len(a), axis=0), np.tile(a, (300, 1)), np.tile(b, (300, 1)), np.tile(c, (300, 1))
    )
    sq = np.where(facing.T, sq.reshape(300, len(a)), np.inf)
    np.testing.assert_allclose(result.distances, np.sqrt(sq.min(axis=1)), rtol=1e-12, atol=1e-12)
    assert np.all(result.indices < len(triangles))  # never the inward-facing inner sphere


def test_normals_with_nothing_facing_find_nothing(structure_cls):
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    structure = structure_cls(vertices, np.array([[0, 1, 2]]))
    result = structure.closest_points([[0.2, 0.2, 1.0], [0.2, 0.2, 1.0]], normals=[[0, 0, -1.0], [0, 0, 1.0]])
    assert result.indices.tolist() == [-1, 0]
    assert np.isinf(result.distances[0])


@pytest.mark.parametrize("cloud", [False, True], ids=["mesh", "cloud"])
def test_pickled_structure_answers_as_built_and_refits(structure_cls, cloud):
    rng, vertices, triangles, points = mesh_or_cloud(21, cloud, 300, 500, 1500)
    structure = structure_cls(vertices, triangles)
    structure.refit(vertices)  # a covariance tree keeps its refit plan: that travels too
    loaded = pickle.loads(pickle.dumps(structure))
    original, answer = structure.closest_points(points), loaded.closest_points(points)
    for field in ("distances", "indices", "points", "barycentric"):
        np.testing.assert_array_equal(getattr(answer, field), getattr(original, field))
    assert_brute_force_distances(answer, points, vertices, triangles)
    # The loaded copy is a structure of its own: refitting it leaves the original as it was.
    moved = vertices + rng.normal(scale=0.05, size=vertices.shape)
    loaded.refit(moved)
    assert_brute_force_distances(loaded.closest_points(points), points, moved, triangles)
    np.testing.assert_array_equal(structure.closest_points(points).distances, original.distances)


_ALL_PAIRS = {}


def check_within(structure, points, max_distance, vertices, triangles, exact=False, nearest_first=True):
    """``within_distance`` against every (point, item) pair (``exact``: by the rational
    oracle): the items clearly within reach found, none clearly beyond it, point by
    point (nearest first, ties by index, unless ``nearest_first`` is False), the
    distances the oracle's, the closest points its too (float oracle) and at those
    distances on those triangles."""
    result = structure.within_distance(points, max_distance, nearest_first=nearest_first)
    key = (exact,) + tuple(None if a is None else np.asarray(a).tobytes() for a in (points, vertices, triangles))
    if key not in _ALL_PAIRS:  # the rational oracle takes seconds: once per case, not per structure
        _ALL_PAIRS[key] = all_pairs(points, vertices, triangles, exact)
    distances, closest = _ALL_PAIRS[key]
    tol = REL * np.maximum(distances, size_of(vertices)) * 10 + 1e-300
    reach = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (len(points),))[:, None]
    found = np.zeros(distances.shape, dtype=bool)
    q, i = result.queries, result.indices
    found[q, i] = True
    assert len(q) == result.offsets[-1] and found.sum() == len(q), "an item listed twice for a point"
    assert not (found & (distances > reach + tol)).any(), "an item beyond reach listed"
    assert (found | (distances > reach - tol)).all(), "an item within reach missed"
    np.testing.assert_array_less(np.abs(result.distances - distances[q, i]), tol[q, i])
    # Up to the rounding of world coordinates themselves (a few ulps of their magnitude).
    point_tol = tol[q, i] * 10 + 8 * np.finfo(float).eps * np.abs(vertices).max()
    if closest is not None:
        np.testing.assert_array_less(np.linalg.norm(result.points - closest[q, i], axis=1), point_tol)
    np.testing.assert_array_less(np.abs(np.linalg.norm(result.points - points[q], axis=1) - result.distances), point_tol)
    same = q[1:] == q[:-1]
    later = (result.distances[1:] > result.distances[:-1]) | ((result.distances[1:] == result.distances[:-1]) & (i[1:] > i[:-1]))
    assert (later | ~same).all() or not nearest_first, "a point's pairs out of order"
    assert (np.diff(q) >= 0).all()
    if triangles is None:
        assert result.barycentric is None
        np.testing.assert_array_equal(result.points, vertices[i])
    else:
        rebuilt = np.einsum("nc,ncj->nj", result.barycentric, vertices[triangles[i]])
        np.testing.assert_array_less(np.linalg.norm(rebuilt - result.points, axis=1), point_tol)
    return result


@pytest.mark.parametrize("cloud", [False, True], ids=["mesh", "cloud"])
def test_within_distance_finds_every_item_in_reach(structure_cls, cloud):
    rng, vertices, triangles, points = mesh_or_cloud(23, cloud, 150, 300, 400)
    structure = structure_cls(vertices, triangles)
    found = check_within(structure, points, 0.5, vertices, triangles)
    unordered = structure.within_distance(points, 0.5)  # the default: point by point, in no particular order
    np.testing.assert_array_equal(unordered.offsets, found.offsets)
    for k in range(len(points)):
        part = slice(found.offsets[k], found.offsets[k + 1])
        assert sorted(unordered.indices[part]) == sorted(found.indices[part])
    assert found.counts.min() == 0 and found.counts.max() > 3  # points far from everything, and among several items
    # Per-point reaches, zero for ten random points and for ten at vertices.
    per_point = rng.uniform(0.0, 1.0, len(points))
    per_point[:10] = per_point[-10:] = 0.0
    at_zero = check_within(structure, np.vstack([points[:-10], vertices[:10]]), per_point, vertices, triangles)
    if cloud:  # a point at a cloud point is at distance 0 from it exactly
        last = at_zero.offsets[-11:]
        for k in range(10):
            assert k in at_zero.indices[last[k]:last[k + 1]]
    # Bounds refitted looser still find everything.
    moved = vertices + rng.normal(scale=0.1, size=vertices.shape)
    structure.refit(moved)
    check_within(structure, points, 0.5, moved, triangles)
    check_within(structure, points[:20], np.inf, moved, triangles)


@pytest.mark.parametrize("case", sorted(ADVERSARIAL))
def test_within_distance_on_adversarial_meshes(structure_cls, case):
    vertices, triangles = ADVERSARIAL[case]
    points = adversarial_queries(vertices, triangles, np.random.default_rng(24))
    structure = structure_cls(vertices, triangles, **small_leaves(structure_cls))
    for reach in (0.0, 0.05, 0.5):
        check_within(structure, points, reach * size_of(vertices), vertices, triangles, exact=True)


@pytest.mark.parametrize("scale, offset", [(1e-6, 0.0), (1e6, 0.0), (1.0, 1e6), (1e-3, 1e6)])
def test_within_distance_scales_and_far_from_origin(structure_cls, scale, offset):
    rng = np.random.default_rng(25)
    vertices, triangles = sphere_mesh(8)
    vertices = vertices * scale + offset
    points = np.vstack([rng.normal(size=(15, 3)) * scale * 1.3 + offset, vertices[:5]])
    check_within(structure_cls(vertices, triangles, **small_leaves(structure_cls)), points, 0.3 * scale, vertices, triangles,
                 exact=True)


def test_within_distance_checks_its_input_and_reports_progress(structure_cls):
    from closest_surface.tree.queries import QUERY_BLOCK

    rng, vertices, triangles, _ = mesh_or_cloud(26, False, 100, 150, 0)
    structure = structure_cls(vertices, triangles)
    with pytest.raises(TypeError, match="within_distance needs max_distance"):
        structure.within_distance(vertices[:3], None)
    with pytest.raises(ValueError, match="max_distance must be >= 0"):
        structure.within_distance(vertices[:3], [0.1, -1.0, 0.2])
    with pytest.raises(ValueError, match="points row 1"):
        structure.within_distance([[0.0, 0, 0], [np.nan, 0, 0]], 0.1)
    with pytest.raises(TypeError, match="nearest_first must be True or False; got 'yes'"):
        structure.within_distance(vertices[:3], 0.1, nearest_first="yes")
    points = rng.normal(size=(2 * QUERY_BLOCK + 5, 3))
    calls = []
    result = structure.within_distance(points, 0.2, nearest_first=True,
                                       progress=lambda done, total: calls.append((done, total)))
    steps = -(-len(points) // structure._query_block())
    assert calls == [(min((k + 1) * structure._query_block(), len(points)), len(points)) for k in range(steps)]
    sample = rng.choice(len(points), 40, replace=False)
    part = check_within(structure, points[sample], 0.2, vertices, triangles)
    for j, k in enumerate(sample):  # the same pairs point by point as in the whole batch
        np.testing.assert_array_equal(part.indices[part.offsets[j]:part.offsets[j + 1]],
                                      result.indices[result.offsets[k]:result.offsets[k + 1]])

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        structure.within_distance(points, 0.2, progress=stop)


def test_pickle_of_another_release_is_refused(structure_cls, monkeypatch):
    from closest_surface.structures import search_structure as structure_module

    vertices, triangles = random_mesh(np.random.default_rng(22), 50, 80)
    monkeypatch.setattr(structure_module, "__version__", "0.0.1")
    old = pickle.dumps(structure_cls(vertices, triangles))
    monkeypatch.undo()
    with pytest.raises(ValueError, match=rf"this {structure_cls.__name__} was pickled by Closest Surface 0\.0\.1 "
                                         rf"and this is {core.__version__}.*build it again"):
        pickle.loads(old)
    unmarked = structure_cls(vertices, triangles).__dict__.copy()
    with pytest.raises(ValueError, match="a release that did not record its version"):
        structure_cls.__new__(structure_cls).__setstate__(unmarked)


@pytest.mark.parametrize(
    "structure_cls, options",
    [
        (core.CovarianceTree, {"leaf_size": 1}), (core.CovarianceTree, {"leaf_size": 64}),
        (core.CovarianceTree, {"min_diagonal": 8.0}), (core.CovarianceTree, {"exact_box_items": 0}),
        (core.SphereOctree, {"min_count": 1}),
        (core.SphereOctree, {"min_diagonal": 2.0}), (core.BucketGrid, {"resolution": 1}),
        (core.BucketGrid, {"resolution": 1000}), (core.BucketGrid, {"bucket_size": 0.5}),
    ],
    ids=lambda v: v.__name__ if isinstance(v, type) else "-".join(f"{k}={x}" for k, x in v.items()),
)
def test_build_options_keep_results_exact(structure_cls, options):
    rng = np.random.default_rng(16)
    vertices, triangles = random_mesh(rng, 200, 300)
    points = rng.normal(size=(500, 3)) * 1.5
    check_float(structure_cls, vertices, triangles, points, **options)
    structure, default = structure_cls(vertices, triangles, **options), structure_cls(vertices, triangles)
    if "min_diagonal" in options:
        assert structure.tree.node_count < default.tree.node_count
    if options.get("resolution") == 1:
        assert structure.tree.depth == 0


@pytest.mark.parametrize("cloud", [False, True], ids=["mesh", "cloud"])
def test_build_in_steps_yields_rising_fractions_and_builds_an_exact_structure(structure_cls, cloud):
    _, vertices, triangles, points = mesh_or_cloud(17, cloud, 1000, 3000, 400)
    fractions, structure = run_steps(structure_cls.build_in_steps(vertices, triangles))
    assert isinstance(structure, structure_cls)
    assert all(isinstance(f, float) for f in fractions)
    assert fractions == sorted(fractions) and 0.0 < fractions[0] and fractions[-1] < 1.0
    # The trees built level by level yield after each level but the last, every
    # structure after its tree (the bucket grid after its sort), then after the items.
    levels = structure.tree.depth if structure_cls in (core.CovarianceTree, core.SphereOctree) else 1
    assert len(fractions) >= levels + 2
    result = structure.closest_points(points)
    assert_brute_force_distances(result, points, vertices, triangles)
    # The same structure as a build in one call.
    one_go = structure_cls(vertices, triangles).closest_points(points)
    for field in ("distances", "indices", "points"):
        np.testing.assert_array_equal(getattr(result, field), getattr(one_go, field))


def test_build_in_steps_stops_when_closed_and_checks_input_at_the_first_step(structure_cls, monkeypatch):
    rng = np.random.default_rng(18)
    vertices, triangles = random_mesh(rng, 300, 600)
    fits = []
    fit_bounds = structure_cls._fit_bounds
    monkeypatch.setattr(structure_cls, "_fit_bounds", lambda self, built: fits.append(built) or fit_bounds(self, built))
    steps = structure_cls.build_in_steps(vertices, triangles)
    next(steps)
    steps.close()
    # Closed after its first stage, the build never reached its last one.
    assert fits == []
    with pytest.raises(StopIteration):
        next(steps)
    structure_cls(vertices, triangles)
    assert len(fits) == 1
    bad = structure_cls.build_in_steps(vertices, triangles + len(vertices))
    with pytest.raises(ValueError, match="triangles"):
        next(bad)


def test_refit_in_steps_stops_part_way_and_is_refused_until_refitted(structure_cls):
    rng = np.random.default_rng(19)
    vertices, triangles = random_mesh(rng, 400, 800)
    moved = vertices + rng.normal(size=vertices.shape) * 0.05
    points = rng.normal(size=(300, 3)) * 1.5
    structure = structure_cls(vertices, triangles)
    # Bad input is refused at the first step, before anything changes.
    with pytest.raises(ValueError, match="same number of vertices"):
        next(structure.refit_in_steps(moved[:-1]))
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    np.testing.assert_allclose(structure.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)
    steps = structure.refit_in_steps(moved, tight=True)
    fraction = next(steps)
    assert isinstance(fraction, float) and 0.0 < fraction < 1.0
    steps.close()
    for search in (lambda: structure.closest_points(points), lambda: structure.node_boxes(1),
                   lambda: structure.winding_numbers(points)):
        with pytest.raises(RuntimeError, match="refit was stopped part-way: refit it again, or build a new one"):
            search()
    # Run to its end, a refit makes it whole again.
    fractions = list(structure.refit_in_steps(moved))
    assert fractions == sorted(fractions) and all(0.0 < f < 1.0 for f in fractions)
    _, distances, _ = closest_on_mesh(points, moved, triangles)
    np.testing.assert_allclose(structure.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)
