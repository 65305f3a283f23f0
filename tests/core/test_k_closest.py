"""k_closest on every structure against brute force (every pair measured), and for
clouds against scipy's cKDTree."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

import closest_surface as core
from meshes import STRUCTURES, random_mesh, sphere_mesh
from oracle import all_pairs

REL = 1e-12


def check_against_brute_force(structure, points, vertices, triangles, k, max_distance=None):
    """Each point's k nearest are the brute force's k smallest distances, nearest first,
    with the items at those distances (any of the tied ones at the last), padded past
    the items within reach; every answer equals closest_points' kind of answer."""
    result = structure.k_closest(points, k, max_distance=max_distance)
    n = len(points)
    assert result.indices.shape == (n, k) and result.points.shape == (n, k, 3)
    distances, closest = all_pairs(points, vertices, triangles)
    limit = np.inf if max_distance is None else max_distance
    size = float(np.ptp(vertices, axis=0).max()) or 1.0
    for i in range(n):
        order = np.lexsort((np.arange(distances.shape[1]), distances[i]))
        within = order[distances[i, order] <= limit * (1 + REL)][:k]
        found = result.indices[i] >= 0
        assert abs(int(found.sum()) - len(within)) <= int(max_distance is not None)  # a tie with the limit
        count = int(found.sum())
        assert found[:count].all() and not found[count:].any()
        assert np.isinf(result.distances[i, count:]).all() and np.isnan(result.points[i, count:]).all()
        tol = REL * max(size, float(distances[i].max()))
        np.testing.assert_allclose(result.distances[i, :count], distances[i, within[:count]], rtol=0, atol=tol)
        assert np.all(np.diff(result.distances[i, :count]) >= 0)
        # Each item returned is at the distance returned, and its point is its closest.
        ids = result.indices[i, :count]
        assert len(set(ids.tolist())) == count
        np.testing.assert_allclose(distances[i, ids], result.distances[i, :count], rtol=0, atol=tol)
        np.testing.assert_allclose(result.points[i, :count], closest[i, ids], rtol=0, atol=tol)
        # The items are the k nearest: all but the ones tied with the last are the brute force's.
        last = result.distances[i, count - 1] if count else -np.inf
        sure = within[:count][distances[i, within[:count]] < last - tol]
        assert set(sure.tolist()) <= set(ids.tolist())
    # The nearest of each is closest_points' answer, bit for bit.
    nearest = structure.closest_points(points, max_distance=max_distance)
    for name in ("points", "distances", "indices") + (("barycentric",) if triangles is not None else ()):
        np.testing.assert_array_equal(getattr(result, name)[:, 0], getattr(nearest, name))
    return result


def test_at_a_shared_vertex_the_lowest_triangle_on_it_answers():
    # A fan of triangles round vertex 0, listed in a scrambled order; the query's nearest
    # point is vertex 0, on every one of them at exactly the same distance.
    angles = np.linspace(0, 2 * np.pi, 13)[:-1]
    vertices = np.vstack([[0.0, 0, 0], np.c_[np.cos(angles), np.sin(angles), -np.ones(12)]])
    fan = np.array([[0, 1 + j, 1 + (j + 1) % 12] for j in range(12)])[np.random.default_rng(0).permutation(12)]
    lowest_on_0 = 0  # every triangle is on vertex 0
    for structure_cls in STRUCTURES:
        structure = structure_cls(vertices, fan)
        points = np.array([[0.0, 0.0, 2.0], [1e-3, -2e-3, 5.0], [0.0, 0.0, 1e6]])
        result, features = structure.closest_features(points)
        assert result.indices.tolist() == [lowest_on_0] * 3 and result.points.tolist() == [[0.0, 0, 0]] * 3
        corner = int(np.flatnonzero(fan[lowest_on_0] == 0)[0])
        assert features.tolist() == [[corner, corner]] * 3 and (result.barycentric[:, corner] == 1).all()
        assert (structure.k_closest(points, 12).distances == result.distances[:, None]).all()


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("k", [1, 4, 16])
@pytest.mark.parametrize("cloud", [False, True], ids=["mesh", "cloud"])
def test_k_closest_against_brute_force(structure_cls, k, cloud):
    rng = np.random.default_rng(k)
    vertices, triangles = random_mesh(rng, 150, 220)
    triangles = None if cloud else triangles
    points = np.vstack([rng.normal(size=(60, 3)) * 1.5, vertices[:10], rng.normal(size=(5, 3)) * 30])
    structure = structure_cls(vertices, triangles)
    check_against_brute_force(structure, points, vertices, triangles, k)
    check_against_brute_force(structure, points, vertices, triangles, k, max_distance=0.6)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_more_than_the_structure_holds_pads_every_row(structure_cls):
    vertices, triangles = sphere_mesh(6)
    structure = structure_cls(vertices, triangles)
    points = np.random.default_rng(2).normal(size=(20, 3))
    result = check_against_brute_force(structure, points, vertices, triangles, len(triangles) + 5)
    assert (result.indices[:, :len(triangles)] >= 0).all() and (result.indices[:, len(triangles):] == -1).all()


@pytest.mark.parametrize("k", [1, 4, 16])
def test_clouds_agree_with_scipy_ckdtree(k):
    rng = np.random.default_rng(10 + k)
    cloud = rng.uniform(-1, 1, size=(5000, 3))
    points = rng.uniform(-1.2, 1.2, size=(2000, 3))
    expected_distances, expected_indices = cKDTree(cloud).query(points, k=k)
    for structure_cls in STRUCTURES:
        result = structure_cls(cloud).k_closest(points, k)
        np.testing.assert_allclose(result.distances, np.reshape(expected_distances, (-1, k)), rtol=1e-15, atol=0)
        np.testing.assert_array_equal(result.indices, np.reshape(expected_indices, (-1, k)))
        np.testing.assert_array_equal(result.points, cloud[result.indices])  # the cloud's own points


def test_scipy_padding_is_matched_within_a_bound():
    rng = np.random.default_rng(3)
    cloud = rng.uniform(-1, 1, size=(300, 3))
    points = rng.uniform(-1, 1, size=(100, 3))
    expected_distances, expected_indices = cKDTree(cloud).query(points, k=8, distance_upper_bound=0.2)
    result = core.CovarianceTree(cloud).k_closest(points, 8, max_distance=0.2)
    missing = expected_indices == len(cloud)  # scipy pads with n and inf
    np.testing.assert_array_equal(result.indices == -1, missing)
    np.testing.assert_array_equal(result.indices[~missing], expected_indices[~missing])
    np.testing.assert_allclose(result.distances[~missing], expected_distances[~missing], rtol=1e-15)


def test_k_closest_at_a_vertex_is_the_vertex_exactly():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    triangles = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]])
    result = core.CovarianceTree(vertices, triangles).k_closest([[3.0, 2.0, 2.0], [1.0, 0.0, 0.0]], 3)
    assert result.distances[0, 0] == np.sqrt(12.0) and result.points[0, 0].tolist() == [1.0, 0.0, 0.0]
    assert result.distances[1, :2].tolist() == [0.0, 0.0] and result.points[1, :2].tolist() == [[1.0, 0, 0]] * 2


def test_a_point_shape_gives_k_on_the_last_axis():
    rng = np.random.default_rng(4)
    vertices, triangles = random_mesh(rng, 50, 60)
    structure = core.SphereOctree(vertices, triangles)
    points = rng.normal(size=(3, 4, 3))
    result = structure.k_closest(points, 5, max_distance=np.full((3, 4), 0.7))
    flat = structure.k_closest(points.reshape(-1, 3), 5, max_distance=0.7)
    assert result.distances.shape == (3, 4, 5) and result.barycentric.shape == (3, 4, 5, 3)
    np.testing.assert_array_equal(result.indices.reshape(-1, 5), flat.indices)
    np.testing.assert_array_equal(result.points.reshape(-1, 5, 3), flat.points)
    assert structure.k_closest([0.0, 0.0, 0.0], 2).distances.shape == (2,)


@pytest.mark.parametrize("k, error", [(0, ValueError), (-3, ValueError), (1.5, ValueError), (True, ValueError), ("2", ValueError)])
def test_k_must_be_a_whole_number_of_one_or_more(k, error):
    structure = core.CovarianceTree(np.eye(3))
    with pytest.raises(error, match="k must be a whole number >= 1"):
        structure.k_closest(np.zeros((1, 3)), k)


def test_progress_reaches_the_total_and_can_cancel():
    rng = np.random.default_rng(5)
    structure = core.CovarianceTree(rng.normal(size=(2000, 3)))
    seen = []
    structure.k_closest(rng.normal(size=(5000, 3)), 40, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (5000, 5000) and len(seen) > 1 and all(b[0] > a[0] for a, b in zip(seen, seen[1:]))

    def cancel(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        structure.k_closest(rng.normal(size=(5000, 3)), 40, progress=cancel)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 12), cloud=st.booleans(),
       structure_cls=st.sampled_from(STRUCTURES), scale=st.sampled_from([1e-3, 1.0, 1e4]))
def test_k_closest_property(seed, k, cloud, structure_cls, scale):
    rng = np.random.default_rng(seed)
    vertices, triangles = random_mesh(rng, int(rng.integers(3, 40)), int(rng.integers(1, 40)))
    vertices = vertices * scale + rng.normal(size=3) * scale * 10
    triangles = None if cloud else triangles
    points = vertices[rng.integers(0, len(vertices), 12)] + rng.normal(size=(12, 3)) * scale
    check_against_brute_force(structure_cls(vertices, triangles), points, vertices, triangles, k)
