"""Which feature of a triangle a closest point lies on, and what depends on it:
pseudo-normal signs at sharp, unevenly fanned vertices and edges of a closed mesh equal
the exact inside test (and the winding number's); a vertex hit is that vertex at the
correctly rounded distance, an edge hit lies between the edge's ends."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

import closest_surface as core
from oracle import closest_on_mesh, exact_features, exact_squared_distance, fraction_sqrt

STRUCTURES = list(core.STRUCTURES.values())


def split_tetrahedron(fan=12, height=10.0):
    """A tall thin tetrahedron (tip at (0, 0, height), base corners on the unit circle)
    whose side over the first base edge is split into ``fan`` thin triangles along that
    edge (and the base fanned to match), closed and outward: the tip's and the split
    edge's ends' fans are very uneven. Returns vertices, triangles and the four planes
    (unit outward normal, offset) of the solid."""
    base = np.array([[np.cos(a), np.sin(a), 0.0] for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)])
    tip = np.array([0.0, 0.0, height])
    along = [base[0] + (base[1] - base[0]) * k / fan for k in range(fan + 1)]  # along[0] is base[0], along[-1] base[1]
    vertices = np.vstack([along, base[2:], tip[None]])
    b2, top = fan + 1, fan + 2
    triangles = [(k, k + 1, top) for k in range(fan)]  # the split side
    triangles += [(fan, b2, top), (b2, 0, top)]  # the two whole sides
    triangles += [(k + 1, k, b2) for k in range(fan)]  # the base, fanned from its third corner
    triangles = np.array(triangles)
    centre = vertices.mean(axis=0)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - centre) > 0
    assert outward.all()  # every face turned out, as written
    solid = [base[0], base[1], base[2]]
    planes = []
    for p, q, r in ((solid[0], solid[1], tip), (solid[1], solid[2], tip), (solid[2], solid[0], tip),
                    (solid[1], solid[0], solid[2])):
        n = np.cross(q - p, r - p)
        n /= np.linalg.norm(n)
        planes.append((n, float(n @ p)))
    return vertices, triangles, planes


def _inside(points, planes):
    """The exact answer for a convex solid, and how far each point is from its nearest plane."""
    heights = np.stack([points @ n - d for n, d in planes], axis=1)
    return (heights < 0).all(axis=1), np.abs(heights).min(axis=1)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
@pytest.mark.parametrize("around", ["tip", "split edge end", "split edge"])
def test_pseudonormal_signs_at_sharp_uneven_fans_equal_the_exact_inside(structure_cls, around):
    vertices, triangles, planes = split_tetrahedron()
    centre = {"tip": vertices[-1], "split edge end": vertices[0], "split edge": (vertices[0] + vertices[12]) / 2}[around]
    rng = np.random.default_rng(7)
    points = centre + rng.normal(scale=0.3, size=(20000, 3))
    inside, clearance = _inside(points, planes)
    clear = clearance > 1e-9  # off the surface: the sign is defined
    assert inside[clear].any() and not inside[clear].all()
    structure = structure_cls(vertices, triangles)
    signed = structure.signed_distances(points).distances
    np.testing.assert_array_equal((signed < 0)[clear], inside[clear])
    winding = structure.winding_numbers(points)
    np.testing.assert_array_equal((winding > 0.5)[clear], inside[clear])


def notched_cube():
    """The cube [0, 2]^3 with the octant [1, 2]^3 cut away, as unit squares split in two
    (outward): its corner (1, 1, 1) is reflex, so points inside have it as their closest
    feature, and its fan there is uneven (one or two triangles per face)."""
    filled = {(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)} - {(1, 1, 1)}
    index = {(i, j, k): 9 * i + 3 * j + k for i in range(3) for j in range(3) for k in range(3)}
    triangles = []
    for cell in sorted(filled):
        for axis in range(3):
            u, w = (axis + 1) % 3, (axis + 2) % 3
            for step in (1, -1):
                neighbour = list(cell)
                neighbour[axis] += step
                if tuple(neighbour) in filled:
                    continue
                base = list(cell)
                base[axis] += step > 0
                quad = []
                for du, dw in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    corner = list(base)
                    corner[u] += du
                    corner[w] += dw
                    quad.append(index[tuple(corner)])
                quad = quad if step > 0 else quad[::-1]  # e_u x e_w is +e_axis
                triangles += [(quad[0], quad[1], quad[2]), (quad[0], quad[2], quad[3])]
    vertices = np.array(sorted(index, key=index.get), dtype=np.float64)
    return vertices, np.array(triangles)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
def test_pseudonormal_signs_at_a_reflex_corner_equal_the_exact_inside(structure_cls):
    vertices, triangles = notched_cube()
    points = np.array([1.0, 1.0, 1.0]) + np.random.default_rng(3).normal(scale=0.3, size=(20000, 3))
    inside = ((points > 0) & (points < 2)).all(axis=1) & ~(points > 1).all(axis=1)
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    clear = distances > 1e-9
    structure = structure_cls(vertices, triangles)
    result, features = structure.closest_features(points)
    at_corner = (features[:, 0] >= 0) & (features[:, 0] == features[:, 1])
    corner = structure.triangles[result.indices, np.maximum(features[:, 0], 0)] == 13  # the vertex (1, 1, 1)
    assert (at_corner & corner & inside & clear).sum() > 1000  # inside points that only the corner's normal signs
    signed = structure.signed_distances(points).distances
    np.testing.assert_array_equal((signed < 0)[clear], inside[clear])
    np.testing.assert_array_equal((structure.winding_numbers(points) > 0.5)[clear], inside[clear])


def kernel_feature(p, a, b, c):
    """The feature the core's triangle kernel reports, in the same words."""
    from closest_surface.kernels.triangles import TriangleFrames

    columns = [np.array([[x] for x in corner], dtype=np.float64) for corner in (a, b, c)]
    frames = TriangleFrames(*columns)
    px, py, pz = (np.array([v], dtype=np.float64) for v in p)
    _, _, squared, pair = frames.closest(px, py, pz, np.array([0]), features=True)
    # With the feature, the same squared distance as without it (the exact one, rounded).
    assert squared[0] == frames.closest(px, py, pz, np.array([0]))[2][0]
    exact = fraction_sqrt(exact_squared_distance(p, a, b, c))
    assert abs(squared[0] ** 0.5 - exact) <= 1e-12 * max(exact, np.abs([p, a, b, c]).max())
    i, j = pair[0]
    if i < 0:
        return "face"
    return ("corner", int(i)) if i == j else ("edge", *sorted((int(i), int(j))))


TRIANGLES = {
    "acute": [(0.0, 0.0, 0.0), (2.0, 0.3, 0.0), (0.7, 1.6, 0.2)],
    "right": [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)],
    "obtuse": [(0.0, 0.0, 0.0), (4.0, 0.0, 0.0), (0.5, 0.3, 0.1)],
    "needle": [(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (5.0, 1e-6, 0.0)],
    "far from the origin": [(1e6, 1e6, 1e6), (1e6 + 1.5, 1e6, 1e6), (1e6 + 0.2, 1e6 + 1.1, 1e6 + 0.3)],
    "collinear": [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (3.0, 3.0, 0.0)],
    "two corners equal": [(0.0, 0.0, 0.0), (1.0, 2.0, 0.5), (1.0, 2.0, 0.5)],
}


def _region_queries(a, b, c, rng):
    """Points in every Voronoi region of the triangle: above the face, off each edge,
    beyond each corner, each at several heights, and on the lines where the edge and
    corner regions meet (where a clamp parameter is exactly 0 or 1 for exact corners)."""
    corners = np.array([a, b, c])
    normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    normal = normal / np.linalg.norm(normal) if np.linalg.norm(normal) > 0 else np.array([0.0, 0.0, 1.0])
    centre = corners.mean(axis=0)
    size = np.ptp(corners, axis=0).max()
    points = []
    for height in (0.0, 0.3 * size, -0.7 * size):
        points.append(centre + height * normal)
        for i in range(3):
            x, y = corners[i], corners[(i + 1) % 3]
            middle = (x + y) / 2
            away = middle - centre
            points.append(middle + 0.5 * away + height * normal)
            points.append(x + 0.8 * (x - centre) + height * normal)
    points.extend(rng.normal(size=(60, 3)) * size + centre)
    return np.array(points)


@pytest.mark.parametrize("shape", list(TRIANGLES))
def test_the_feature_reported_in_every_voronoi_region_is_the_exact_one(shape):
    a, b, c = (np.array(v) for v in TRIANGLES[shape])
    for p in _region_queries(a, b, c, np.random.default_rng(3)):
        assert kernel_feature(p, a, b, c) in exact_features(p, a, b, c), (shape, p)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
def test_face_normals_are_the_unit_normals_of_the_triangles_asked_for(structure_cls):
    rng = np.random.default_rng(8)
    vertices, triangles = rng.normal(size=(60, 3)), rng.integers(0, 60, (80, 3))
    triangles = triangles[(triangles[:, 0] != triangles[:, 1]) & (triangles[:, 1] != triangles[:, 2])
                          & (triangles[:, 0] != triangles[:, 2])]
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    expected = np.cross(b - a, c - a)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    asked = rng.permutation(len(triangles))[:30]
    np.testing.assert_allclose(structure_cls(vertices, triangles).face_normals(asked), expected[asked], atol=1e-9)


def test_on_the_line_through_a_corner_across_its_edge_the_corner_is_reported():
    """Where an edge's clamp parameter is exactly 0 or 1 the closest point is the corner
    itself, not the edge beside it (the pseudo-normal differs)."""
    a, b, c = (np.array(v) for v in TRIANGLES["right"])
    for p, corner in (((0.0, -1.0, 0.3), 0), ((-2.0, 0.0, -0.5), 0), ((1.0, -0.5, 0.0), 1), ((-0.5, 1.0, 1.0), 2)):
        assert exact_features(np.array(p), a, b, c) == {("corner", corner)}
        assert kernel_feature(np.array(p), a, b, c) == ("corner", corner), p


def correctly_rounded(p, q):
    """|p - q| of float64 points, exact (rational) and then rounded to the nearest double."""
    from decimal import Decimal, localcontext
    from fractions import Fraction

    square = sum((Fraction(float(a)) - Fraction(float(b))) ** 2 for a, b in zip(p, q))
    with localcontext() as context:
        context.prec = 60
        return float((Decimal(square.numerator) / Decimal(square.denominator)).sqrt())


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
def test_a_vertex_hit_is_the_vertex_at_the_correctly_rounded_distance(structure_cls):
    # CGAL's aabb_test_triangle_3: the unit axis points and the origin; from (3, 2, 2) the
    # projection onto x + y + z = 1 lands on (1, 0, 0), squared distance exactly 12.
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    triangles = np.array([[1, 2, 3], [0, 2, 1], [0, 3, 2], [0, 1, 3]])
    result = structure_cls(vertices, triangles).closest_points([[3.0, 2.0, 2.0]])
    assert result.points[0].tolist() == [1.0, 0.0, 0.0] and result.distances[0] == np.sqrt(12.0)
    assert result.barycentric[0].tolist().count(1.0) == 1
    # Open3D's test box (corners 0 and 1): a query at a corner is 0 from it, the corner itself.
    corner = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    box = structure_cls(corner, faces).closest_points(corner)
    np.testing.assert_array_equal(box.points, corner)
    assert (box.distances == 0.0).all()
    # A segment (a degenerate triangle): its ends are 0 from themselves, far from the origin too.
    for shift in (0.0, 1e6):
        ends = np.array([[0.1, 0.2, 0.3], [0.7, -0.4, 1.9], [0.4, -0.1, 1.1]]) + shift
        segment = structure_cls(ends, np.array([[0, 1, 2]])).closest_points(ends[:2])
        np.testing.assert_array_equal(segment.points, ends[:2])
        assert (segment.distances == 0.0).all()


coordinate = st.floats(-100, 100, allow_nan=False, width=64)


@settings(max_examples=60, deadline=None)
@given(vertices=hnp.arrays(np.float64, st.tuples(st.integers(3, 8), st.just(3)), elements=coordinate),
       data=st.data(), shift=st.sampled_from([0.0, 1e6]))
def test_vertex_and_edge_hits_against_exact_arithmetic(vertices, data, shift):
    n = len(vertices)
    vertices = vertices + shift
    triangles = data.draw(hnp.arrays(np.int64, st.tuples(st.integers(1, 8), st.just(3)), elements=st.integers(0, n - 1)))
    points = data.draw(hnp.arrays(np.float64, st.tuples(st.integers(1, 8), st.just(3)), elements=coordinate)) + shift
    points = np.vstack([points, vertices[:3] + [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [3.0, -2.0, 5.0]]])
    for structure_cls in STRUCTURES:
        structure = structure_cls(vertices, triangles)
        result, features = structure.closest_features(points)
        plain = structure.closest_points(points)
        np.testing.assert_array_equal(plain.points, result.points)
        np.testing.assert_array_equal(plain.distances, result.distances)
        for i, (first, second) in enumerate(features):
            triangle = structure.triangles[result.indices[i]]
            if first >= 0 and first == second:
                vertex = vertices[triangle[first]]
                assert result.points[i].tolist() == vertex.tolist()
                assert result.distances[i] == correctly_rounded(points[i], vertex)
            elif first >= 0:
                ends = vertices[triangle[[first, second]]]
                assert (result.points[i] >= ends.min(axis=0)).all() and (result.points[i] <= ends.max(axis=0)).all()


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
def test_cloud_distances_are_correctly_rounded(structure_cls):
    rng = np.random.default_rng(12)
    for shift in (0.0, 1e6, 1e15):
        cloud = rng.normal(size=(300, 3)) + shift
        points = np.vstack([rng.normal(size=(200, 3)) * 2 + shift, cloud[:20]])
        result = structure_cls(cloud).closest_points(points)
        expected = [correctly_rounded(p, q) for p, q in zip(points, cloud[result.indices])]
        np.testing.assert_array_equal(result.distances, expected)
        assert (result.distances[-20:] == 0).all()


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
def test_answers_do_not_follow_the_callers_array_changed_after_the_build(structure_cls):
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    for triangles in (np.array([[0, 1, 2]]), None):
        structure = structure_cls(vertices, triangles)
        vertices[1] = 5.0  # the caller reuses its buffer
        result = structure.closest_points([[2.0, 0.0, 0.0]])
        assert result.points[0].tolist() == [1.0, 0.0, 0.0] and result.distances[0] == 1.0
        vertices[1] = [1.0, 0.0, 0.0]
