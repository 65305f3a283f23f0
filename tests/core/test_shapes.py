"""Points of any shape (..., 3) in, arrays (...) and (..., 3) out, on every method and
structure: each answer equals the flat (n, 3) query's row for row (which the
consistency suite checks against brute force), and nested lists work as arrays do."""

import numpy as np
import pytest

import closest_surface as core
from meshes import STRUCTURES, random_mesh
from oracle import closest_on_triangles

SHAPES = [(), (1,), (7,), (4, 5), (2, 3, 4), (0,), (3, 0)]


@pytest.fixture(scope="module")
def mesh():
    return random_mesh(np.random.default_rng(5), 60, 80)


def queries(shape, seed=1):
    return np.random.default_rng(seed).normal(size=shape + (3,)) * 1.5


@pytest.mark.parametrize("structure_cls", STRUCTURES)
@pytest.mark.parametrize("shape", SHAPES)
def test_closest_points_keep_the_points_shape(structure_cls, shape, mesh):
    tree = structure_cls(*mesh)
    points = queries(shape)
    flat = tree.closest_points(points.reshape(-1, 3), max_distance=np.linspace(0.2, 2, points.size // 3))
    result = tree.closest_points(points, max_distance=np.linspace(0.2, 2, points.size // 3).reshape(shape))
    assert result.points.shape == shape + (3,) and result.barycentric.shape == shape + (3,)
    assert result.distances.shape == shape and result.indices.shape == shape
    for name in ("points", "distances", "indices", "barycentric"):
        np.testing.assert_array_equal(getattr(result, name).reshape(-1, *getattr(flat, name).shape[1:]),
                                      getattr(flat, name))
    # The same with a flat max_distance, and as nested lists.
    if points.size:  # (an empty list holds no shape but (0,): no points)
        listed = tree.closest_points(points.tolist(), max_distance=np.linspace(0.2, 2, points.size // 3))
        np.testing.assert_array_equal(listed.distances, result.distances)
    assert tree.closest_points([]).distances.shape == (0,)


@pytest.mark.parametrize("shape", SHAPES)
def test_every_other_method_keeps_the_points_shape(shape, mesh):
    tree = core.CovarianceTree(*mesh)
    cloud = core.CovarianceTree(mesh[0])
    points = queries(shape, seed=2)
    rows = points.reshape(-1, 3)
    normals = queries(shape, seed=3)
    facing = tree.closest_points(points, normals=normals)
    np.testing.assert_array_equal(facing.indices.reshape(-1), tree.closest_points(rows, normals=normals.reshape(-1, 3)).indices)
    signed = tree.signed_distances(points, method="winding_number", max_distance=np.full(shape, 1.0))
    assert signed.distances.shape == shape
    np.testing.assert_array_equal(signed.distances.reshape(-1), tree.signed_distances(rows, "winding_number", 1.0).distances)
    winding = tree.winding_numbers(points)
    assert winding.shape == shape
    np.testing.assert_array_equal(winding.reshape(-1), tree.winding_numbers(rows))
    assert tree.contains(points).shape == shape and tree.contains(points).dtype == bool
    result, features = tree.closest_features(points)
    assert result.distances.shape == shape and features.shape == shape + (2,)
    np.testing.assert_array_equal(features.reshape(-1, 2), tree.closest_features(rows)[1])
    for structure in (tree, cloud):
        pairs = structure.within_distance(points, np.full(shape, 0.8))
        flat = structure.within_distance(rows, 0.8)
        assert pairs.counts.shape == shape
        np.testing.assert_array_equal(pairs.offsets, flat.offsets)
        np.testing.assert_array_equal(pairs.indices, flat.indices)
        np.testing.assert_array_equal(pairs.queries, flat.queries)
    indices = np.arange(int(np.prod(shape, dtype=int))).reshape(shape) % len(mesh[1])
    np.testing.assert_array_equal(tree.face_normals(indices).reshape(-1, 3), tree.face_normals(indices.reshape(-1)))
    assert tree.face_normals(indices).shape == shape + (3,)


def test_a_single_point_gives_scalars_as_numpy_does(mesh):
    tree = core.CovarianceTree(*mesh)
    one = tree.closest_points([0.1, 0.2, 0.3])
    assert one.points.shape == (3,) and one.distances.shape == () and one.indices.shape == ()
    row = tree.closest_points([[0.1, 0.2, 0.3]])
    assert float(one.distances) == row.distances[0] and int(one.indices) == row.indices[0]
    assert tree.winding_numbers((0.0, 0.0, 0.0)).shape == ()


@pytest.mark.parametrize("bad", [np.zeros((4, 2)), np.zeros(()), np.zeros((2, 3, 4)), [[0, 0], [0, 0, 0]]])
def test_a_last_axis_other_than_three_is_refused_with_its_shape(bad, mesh):
    tree = core.CovarianceTree(*mesh)
    with pytest.raises((ValueError, TypeError), match=r"shape \(\.\.\., 3\)|numeric array"):
        tree.closest_points(bad)


def test_normals_of_another_shape_are_refused(mesh):
    tree = core.CovarianceTree(*mesh)
    with pytest.raises(ValueError, match=r"normals must have the points' shape \(2, 2, 3\); got \(4, 3\)"):
        tree.closest_points(np.zeros((2, 2, 3)), normals=np.ones((4, 3)))


def test_a_per_point_max_distance_of_another_shape_is_refused(mesh):
    tree = core.CovarianceTree(*mesh)
    with pytest.raises(ValueError, match="max_distance must be a scalar or have shape"):
        tree.closest_points(np.zeros((2, 2, 3)), max_distance=np.ones((2, 3)))


def test_closest_points_on_triangles_broadcast_as_numpy_does():
    rng = np.random.default_rng(4)
    points = rng.normal(size=(5, 1, 3))
    a, b, c = rng.normal(size=(3, 4, 3))  # four triangles, against each of five points
    result = core.closest_points_on_triangles(points, a, b, c)
    assert result.points.shape == (5, 4, 3) and result.distances.shape == (5, 4)
    p, sq = closest_on_triangles(np.repeat(points[:, 0], 4, axis=0), *(np.tile(v, (5, 1)) for v in (a, b, c)))
    np.testing.assert_allclose(result.points.reshape(-1, 3), p, rtol=0, atol=1e-13)
    np.testing.assert_allclose(result.distances.reshape(-1), np.sqrt(sq), rtol=1e-13)
    single = core.closest_points_on_triangles([0.2, 0.2, 1.0], [0, 0, 0], [1, 0, 0], [0, 1, 0])
    assert single.distances.shape == () and abs(float(single.distances) - 1.0) < 1e-15
    np.testing.assert_allclose(single.points, [0.2, 0.2, 0.0], rtol=0, atol=1e-15)
