"""A structure seen through a similarity (TransformedStructure) against brute force on
the moved items."""

import numpy as np
import pytest

import closest_surface as core
from closest_surface.structures.transformed import similarity_scale
from meshes import STRUCTURES, random_mesh, small_leaves, sphere_mesh
from oracle import closest_on_mesh, exact_closest_on_mesh


def similarity(rng, scale):
    """A random rotation (no mirror) times ``scale``, and a translation, as a 4x4 matrix."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    matrix = np.eye(4)
    matrix[:3, :3] = scale * q
    matrix[:3, 3] = rng.normal(size=3) * 10 * scale
    return matrix


def moved(vertices, matrix):
    return vertices @ matrix[:3, :3].T + matrix[:3, 3]


@pytest.mark.parametrize("cls", STRUCTURES)
@pytest.mark.parametrize("scale", [1.0, 1e-3, 250.0])
def test_closest_points_equal_brute_force_on_the_moved_mesh(cls, scale):
    rng = np.random.default_rng(7)
    vertices, triangles = random_mesh(rng)
    matrix = similarity(rng, scale)
    view = core.TransformedStructure(cls(vertices, triangles, **small_leaves(cls)), matrix)
    assert view.scale == pytest.approx(scale, rel=1e-12) and np.array_equal(view.matrix, matrix)
    world = moved(vertices, matrix)
    points = world[rng.integers(0, len(world), 300)] + rng.normal(size=(300, 3)) * scale
    found = view.closest_points(points)
    closest, distances, _ = closest_on_mesh(points, world, triangles)
    size = scale * 10
    np.testing.assert_allclose(found.distances, distances, rtol=0, atol=1e-12 * size)
    np.testing.assert_allclose(found.points, closest, rtol=0, atol=1e-12 * size)
    # The items and weights are those of the built mesh, so they place the answer on the moved one.
    a, b, c = (world[triangles[found.indices, k]] for k in range(3))
    placed = found.barycentric[:, :1] * a + found.barycentric[:, 1:2] * b + found.barycentric[:, 2:] * c
    np.testing.assert_allclose(placed, found.points, rtol=0, atol=1e-11 * size)


def test_max_distance_and_normals_are_in_the_moved_space():
    rng = np.random.default_rng(3)
    vertices, triangles = sphere_mesh(16)
    matrix = similarity(rng, 4.0)
    view = core.TransformedStructure(core.CovarianceTree(vertices, triangles), matrix)
    plain = core.CovarianceTree(moved(vertices, matrix), triangles)
    directions = rng.normal(size=(400, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = matrix[:3, 3] + directions * rng.uniform(0.0, 8.0, (400, 1))
    limit = rng.uniform(0.0, 4.0, 400)
    for args in ({"max_distance": 1.5}, {"max_distance": limit}, {"normals": directions},
                 {"normals": -directions, "max_distance": limit}):
        found, expected = view.closest_points(points, **args), plain.closest_points(points, **args)
        np.testing.assert_array_equal(found.found, expected.found)
        np.testing.assert_allclose(found.distances[found.found], expected.distances[found.found], atol=1e-12)
    # Against brute force and, for the signs, the convex sphere's own inside (behind every face's plane).
    world = moved(vertices, matrix)
    _, distances, _ = closest_on_mesh(points, world, triangles)
    inside = convex_inside(points, world, triangles)
    bounded = view.closest_points(points, max_distance=limit)
    np.testing.assert_array_equal(bounded.found, distances <= limit)
    for method in ("pseudonormal", "winding_number"):
        signed = view.signed_distances(points, method=method, max_distance=limit)
        expected = plain.signed_distances(points, method=method, max_distance=limit)
        np.testing.assert_array_equal(np.sign(signed.distances), np.sign(expected.distances))
        np.testing.assert_allclose(signed.distances, expected.distances, atol=1e-12)
        kept = signed.found
        np.testing.assert_allclose(np.abs(signed.distances[kept]), distances[kept], rtol=0, atol=1e-11)
        np.testing.assert_array_equal(signed.distances[kept] < 0, inside[kept])
        assert inside[kept].any() and not inside[kept].all()


def convex_inside(points, vertices, triangles):
    """Inside a closed convex mesh wound outwards: behind the plane of every face."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    keep = np.linalg.norm(normals, axis=1) > 1e-12  # the poles' slivers have no plane
    side = np.einsum("pk,tk->pt", points, normals[keep]) - np.einsum("tk,tk->t", a[keep], normals[keep])
    return (side < 0).all(axis=1)


def test_shapes_and_clouds():
    rng = np.random.default_rng(5)
    cloud = rng.normal(size=(500, 3))
    matrix = similarity(rng, 2.0)
    view = core.TransformedStructure(core.CovarianceTree(cloud), matrix)
    points = rng.normal(size=(4, 5, 3)) * 3
    found = view.closest_points(points)
    assert found.distances.shape == (4, 5) and found.points.shape == (4, 5, 3)
    world = moved(cloud, matrix)
    brute = np.linalg.norm(points[..., None, :] - world, axis=-1)
    np.testing.assert_allclose(found.distances, brute.min(axis=-1), atol=1e-12)
    np.testing.assert_array_equal(found.indices, brute.argmin(axis=-1))
    with pytest.raises(TypeError, match="normals"):
        view.closest_points(points, normals=points)


def affine_cases(rng):
    """Transforms that are not similarities: a float32-rounded rotation (as Blender stores
    one), a non-uniform scale, a shear."""
    rotation = similarity(rng, 1.0)
    rounded = rotation.astype(np.float32).astype(np.float64)
    stretched = rotation.copy()
    stretched[:3, :3] = rotation[:3, :3] @ np.diag([1.0, 2.5, 0.4])
    sheared = rotation.copy()
    sheared[:3, :3] = rotation[:3, :3] @ np.array([[1.0, 0.6, 0.0], [0.0, 1.0, 0.3], [0.0, 0.0, 1.0]])
    return {"float32 rotation": rounded, "non-uniform scale": stretched, "shear": sheared}


@pytest.mark.parametrize("cls", STRUCTURES)
@pytest.mark.parametrize("case", ["float32 rotation", "non-uniform scale", "shear"])
def test_other_affine_transforms_are_exact_too(cls, case):
    rng = np.random.default_rng(11)
    vertices, triangles = random_mesh(rng)
    # And a triangle apart, whose last point below projects a hair inside a corner: near
    # a vertex, not on it.
    vertices = np.vstack([vertices, [[100.0, 0.0, 0.0], [101.0, 0.0, 0.0], [100.0, 1.0, 0.0]]])
    triangles = np.vstack([triangles, [[200, 201, 202]]])
    matrix = affine_cases(rng)[case]
    view = core.TransformedStructure(cls(vertices, triangles, **small_leaves(cls)), matrix)
    assert view.scale is None
    world = moved(vertices, matrix)
    points = world[rng.integers(0, len(world), 300)] + rng.normal(size=(300, 3))
    # Points on a vertex (exact ties of the triangles around it) and one far away.
    points[:20] = world[triangles[:20, 0]]
    points[20] = [1e3, -1e3, 50.0]
    a, b, c = world[200:203]
    normal = np.cross(b - a, c - a)
    points[21] = a + 1e-8 * ((b - a) + (c - a)) + 0.5 * normal / np.linalg.norm(normal)
    found = view.closest_points(points)
    assert found.indices[21] == 400 and 1.0 - 1e-6 < found.barycentric[21, 0] < 1.0
    closest, distances, indices = closest_on_mesh(points, world, triangles)
    size = np.abs(world).max()
    np.testing.assert_allclose(found.distances, distances, rtol=0, atol=1e-12 * size)
    # Near that corner, far from the origin, the float64 oracle's projection is some 1e-8
    # off (cancellation): the exact oracle judges that point.
    np.testing.assert_allclose(np.delete(found.points, 21, axis=0), np.delete(closest, 21, axis=0), rtol=0,
                               atol=1e-12 * size)
    exact, winners = exact_closest_on_mesh(points[21:22], world, triangles)
    assert winners == [{400}] and abs(found.distances[21] - exact[0]) <= 1e-15 * size
    a, b, c = (world[triangles[found.indices, k]] for k in range(3))
    placed = found.barycentric[:, :1] * a + found.barycentric[:, 1:2] * b + found.barycentric[:, 2:] * c
    np.testing.assert_allclose(placed, found.points, rtol=0, atol=1e-11 * size)
    # On a vertex every triangle around it is at distance 0: the lowest index answers.
    np.testing.assert_array_equal(found.indices[:20], indices[:20])
    assert (found.distances[:20] == 0).all()
    limit = rng.uniform(0.0, 1.0, 300)
    limit[30:40] = found.distances[30:40]  # inclusive: a point exactly at the limit is found
    bounded = view.closest_points(points, max_distance=limit)
    within = found.distances <= limit
    assert within[30:40].all() and not within.all()
    np.testing.assert_array_equal(bounded.found, within)
    np.testing.assert_array_equal(bounded.distances[within], found.distances[within])
    assert (bounded.indices[~within] == -1).all() and np.isinf(bounded.distances[~within]).all()
    assert np.isnan(bounded.points[~within]).all() and np.isnan(bounded.barycentric[~within]).all()
    # Shaped points and limits, and progress reported through.
    calls = []
    shaped = view.closest_points(points[:20].reshape(4, 5, 3), max_distance=limit[:20].reshape(4, 5),
                                 progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_array_equal(shaped.distances.ravel(), bounded.distances[:20])
    assert calls and calls[-1][0] == calls[-1][1]


def test_a_cloud_under_a_shear_equals_brute_force():
    rng = np.random.default_rng(12)
    cloud = rng.normal(size=(400, 3))
    matrix = affine_cases(rng)["shear"]
    view = core.TransformedStructure(core.CovarianceTree(cloud), matrix)
    points = rng.normal(size=(200, 3)) * 2
    found = view.closest_points(points)
    brute = np.linalg.norm(points[:, None] - moved(cloud, matrix)[None], axis=2)
    np.testing.assert_allclose(found.distances, brute.min(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(found.indices, brute.argmin(axis=1))
    assert found.barycentric is None


def test_signed_distances_and_their_defaults_under_a_similarity():
    rng = np.random.default_rng(14)
    vertices, triangles = sphere_mesh(12)
    matrix = similarity(rng, 0.5)
    view = core.TransformedStructure(core.CovarianceTree(vertices, triangles), matrix)
    plain = core.CovarianceTree(moved(vertices, matrix), triangles)
    points = matrix[:3, 3] + rng.normal(size=(4, 5, 3)) * 0.5
    limit = rng.uniform(0.1, 0.6, (4, 5))
    np.testing.assert_allclose(view.signed_distances(points).distances,
                               plain.signed_distances(points, method="pseudonormal").distances, atol=1e-12)
    world = moved(vertices, matrix)
    unsigned = np.abs(view.signed_distances(points).distances).ravel()
    np.testing.assert_allclose(unsigned, closest_on_mesh(points.reshape(-1, 3), world, triangles)[1], atol=1e-11)
    bounded, expected = view.signed_distances(points, max_distance=limit), plain.signed_distances(points, max_distance=limit)
    np.testing.assert_array_equal(bounded.found, expected.found)
    assert bounded.distances.shape == (4, 5) and not expected.found.all()
    calls = []
    view.closest_points(points, progress=lambda done, total: calls.append(done))
    assert calls


def test_bad_points_and_normals_are_named():
    view = core.TransformedStructure(core.CovarianceTree(*sphere_mesh(8)), similarity(np.random.default_rng(2), 1.0))
    with pytest.raises(ValueError, match="^points must have shape"):
        view.closest_points(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="^points must have shape"):
        view.signed_distances(np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"^normals must have the points' shape \(5, 3\); got \(4, 3\)$"):
        view.closest_points(np.zeros((5, 3)), normals=np.ones((4, 3)))
    with pytest.raises(ValueError, match="^normals must have shape"):
        view.closest_points(np.zeros((5, 3)), normals=np.ones((5, 2)))


def test_similarity_scale():
    rotation = similarity(np.random.default_rng(3), 1.0)[:3, :3]
    assert similarity_scale(0.25 * rotation) == pytest.approx(0.25, rel=1e-12)
    for linear in (np.zeros((3, 3)), -rotation, np.diag([1.0, 1.0, 1.0 + 1e-9])):
        assert similarity_scale(linear) is None


def test_what_needs_a_similarity_says_so():
    rng = np.random.default_rng(13)
    vertices, triangles = sphere_mesh(8)
    view = core.TransformedStructure(core.CovarianceTree(vertices, triangles), affine_cases(rng)["float32 rotation"])
    points = rng.normal(size=(5, 3))
    with pytest.raises(ValueError, match=r"^normals \(the facing filter\) need a transform that is a similarity: "
                       "refit the structure to the moved vertices$"):
        view.closest_points(points, normals=points)
    with pytest.raises(ValueError, match=r"^signed distances need a transform that is a similarity \(pseudo-normals "
                       r"and the winding numbers of open meshes weigh angles, which other transforms change\): refit "
                       "the structure to the moved vertices$"):
        view.signed_distances(points)


@pytest.mark.parametrize("linear, words", [
    (np.diag([1.0, 1.0, -1.0]), r"^matrix mirrors or flattens the items \(its determinant is not positive\), which "
                                "turns them inside out: refit the structure to the moved vertices$"),
    (np.zeros((3, 3)), "^matrix mirrors or flattens"),
    (np.diag([1.0, 1e-9, 1e-9]), r"^matrix stretches one way 1e\+09 times as much as another \(at most 1e\+08\)"),
    (np.diag([1.0, 1.0, 1e-9]), r"^matrix stretches one way 1e\+09 times"),
])
def test_transforms_that_turn_or_crush_the_items_are_refused(linear, words):
    structure = core.LinearSearch(*random_mesh(np.random.default_rng(1), 20, 30))
    matrix = np.eye(4)
    matrix[:3, :3] = linear
    with pytest.raises(ValueError, match=words):
        core.TransformedStructure(structure, matrix)


def test_stretches_up_to_the_condition_limit_are_taken_and_matrices_are_float():
    structure = core.LinearSearch(*random_mesh(np.random.default_rng(1), 20, 30))
    assert core.TransformedStructure(structure, np.diag([1e8, 1.0, 1.0, 1.0])).scale is None
    view = core.TransformedStructure(structure, np.eye(4, dtype=int))
    assert view.matrix.dtype == np.float64 and view.scale == 1.0


def test_bad_matrices_and_structures_are_refused():
    structure = core.LinearSearch(*random_mesh(np.random.default_rng(1), 20, 30))
    with pytest.raises(ValueError, match="4x4"):
        core.TransformedStructure(structure, np.eye(3))
    with pytest.raises(ValueError, match="finite"):
        core.TransformedStructure(structure, np.full((4, 4), np.nan))
    perspective = np.eye(4)
    perspective[3, 2] = 1.0
    with pytest.raises(ValueError, match="last row"):
        core.TransformedStructure(structure, perspective)
    with pytest.raises(TypeError, match="SearchStructure; got ndarray"):
        core.TransformedStructure(np.eye(3), np.eye(4))
    view = core.TransformedStructure(structure, np.eye(4))
    with pytest.raises(ValueError, match="max_distance"):
        view.closest_points([[0.0, 0.0, 0.0]], max_distance=-1.0)
