"""Signed distances (pseudo-normals, winding numbers) and two-way Hausdorff distance."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import closest_surface as core
from oracle import closest_on_mesh, hausdorff_samples as oracle_samples, solid_angle_winding
from closest_surface.measures.signed import METHODS as SIGN_METHODS
from meshes import STRUCTURES, small_leaves, sphere_mesh


def torus_mesh(major=1.0, minor=0.35, nu=40, nv=20):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, nu, endpoint=False), np.linspace(0, 2 * np.pi, nv, endpoint=False), indexing="ij")
    vertices = np.stack([(major + minor * np.cos(v)) * np.cos(u), (major + minor * np.cos(v)) * np.sin(u), minor * np.sin(v)], -1).reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx, np.roll(idx, -1, axis=0)
    c, d = np.roll(b, -1, axis=1), np.roll(a, -1, axis=1)
    triangles = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return vertices, triangles


def inradius(vertices, triangles):
    """Distance from the origin to the nearest face plane (the polyhedron's inscribed sphere)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    return float(np.min(np.abs(np.einsum("ij,ij->i", a, n)) / np.linalg.norm(n, axis=1)))


def sphere_cases(rng, n=1500):
    vertices, triangles = sphere_mesh(24)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radius = rng.uniform(0.0, 2.0, n)
    inner = inradius(vertices, triangles)
    # Between the inscribed sphere and the unit sphere the analytic answer is not the mesh's.
    keep = (radius < inner * 0.999) | (radius > 1.0)
    return vertices, triangles, directions[keep] * radius[keep, None], radius[keep] < 1.0


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("method", SIGN_METHODS)
def test_sphere_signs_and_magnitudes(structure_cls, method):
    rng = np.random.default_rng(1)
    vertices, triangles, points, inside = sphere_cases(rng, 600 if structure_cls in (core.LinearSearch, core.SphereSearch) else 1500)
    result = structure_cls(vertices, triangles).signed_distances(points, method=method)
    np.testing.assert_array_equal(result.distances < 0, inside)
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    np.testing.assert_allclose(np.abs(result.distances), distances, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("method", SIGN_METHODS)
def test_torus_signs(method):
    vertices, triangles = torus_mesh()
    rng = np.random.default_rng(2)
    points = rng.uniform(-1.6, 1.6, size=(3000, 3)) * [1, 1, 0.4]
    ring = np.hypot(np.hypot(points[:, 0], points[:, 1]) - 1.0, points[:, 2])  # distance to the core circle
    # The faceted torus lies between these tubes (chords cut inside the smooth one).
    inside, outside = ring < 0.35 * np.cos(np.pi / 20) * np.cos(np.pi / 40) - 0.01, ring > 0.36
    points, inside = points[inside | outside], inside[inside | outside]
    result = core.CovarianceTree(vertices, triangles).signed_distances(points, method=method)
    np.testing.assert_array_equal(result.distances < 0, inside)
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    np.testing.assert_allclose(np.abs(result.distances), distances, rtol=1e-12, atol=1e-12)


def test_open_half_sphere_needs_the_winding_number():
    vertices, triangles = sphere_mesh(24)
    keep = np.all(vertices[triangles][:, :, 2] <= 1e-9, axis=1)  # the lower half, open at z = 0
    bowl = core.CovarianceTree(vertices, triangles[keep])
    rng = np.random.default_rng(3)
    # Inside the bowl and well below the rim (just under the opening the winding number is
    # about 1/2, honestly undecided); outside the sphere it is well below 1/2.
    deep = rng.uniform(-0.6, 0.6, size=(300, 3))
    deep[:, 2] = -rng.uniform(0.3, 0.75, 300)
    deep *= np.minimum(1.0, 0.9 / np.linalg.norm(deep, axis=1))[:, None]  # stay inside the sphere
    far = rng.normal(size=(300, 3))
    far = far / np.linalg.norm(far, axis=1, keepdims=True) * rng.uniform(1.1, 2.0, (300, 1))
    points = np.vstack([deep, far])
    truth = np.r_[np.ones(300, bool), np.zeros(300, bool)]
    winding = bowl.signed_distances(points, method="winding_number")
    np.testing.assert_array_equal(winding.distances < 0, truth)
    pseudo = bowl.signed_distances(points, method="pseudonormal")
    assert np.any((pseudo.distances < 0) != truth)  # near the rim the closest feature's side misleads
    numbers = bowl.winding_numbers(points)
    assert np.all(numbers[:300] > 0.5) and np.all(numbers[300:] < 0.5)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_winding_numbers_of_an_open_mesh_are_within_the_tolerance_and_far_points_skip_its_triangles(
        structure_cls, monkeypatch):
    from closest_surface.measures import winding

    vertices, triangles = sphere_mesh(24)
    bowl = triangles[np.all(vertices[triangles][:, :, 2] <= 1e-9, axis=1)]  # open: every value, not just 0 or 1
    structure = structure_cls(vertices, bowl)
    rng = np.random.default_rng(5)
    points = rng.normal(size=(400, 3))
    points *= (rng.uniform(0.2, 3.0, 400) / np.linalg.norm(points, axis=1))[:, None]
    exact = solid_angle_winding(points, vertices, bowl)
    assert np.ptp(exact) > 0.5
    for tolerance in (0.3, 1e-2, 1e-3, 1e-6, 0.0):
        np.testing.assert_allclose(structure.winding_numbers(points, tolerance), exact, rtol=0, atol=tolerance + 1e-13)
    # From far enough the whole mesh is one node: no triangle is summed exactly.
    summed = []
    original = winding._solid_angles
    monkeypatch.setattr(winding, "_solid_angles", lambda *args: summed.append(len(args[2])) or original(*args))
    far = rng.normal(size=(50, 3))
    far *= (50.0 / np.linalg.norm(far, axis=1))[:, None]
    np.testing.assert_allclose(structure.winding_numbers(far), solid_angle_winding(far, vertices, bowl), atol=1e-3)
    assert sum(summed) == 0
    structure.winding_numbers(vertices[bowl[:10, 0]] * 1.01)  # and near it, some are
    assert sum(summed) > 0


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_each_nodes_expansion_is_within_its_proven_error_bound(structure_cls):
    # The node tables against the node's triangles, and the expansion against the exact
    # solid angles of the node's triangles, from near the node's sphere to far: within
    # 4 T / (d - r)^5 everywhere (an expansion one term short would miss it far away).
    from closest_surface.measures import winding

    vertices, triangles = sphere_mesh(12)
    vertices = vertices * [1.0, 0.7, 1.3] + np.random.default_rng(1).normal(size=vertices.shape) * 0.03
    structure = structure_cls(vertices, triangles)
    tables, tree = winding._expansions(structure), structure.tree
    a, b, c = (vertices[triangles[structure.leaf_order, k]] for k in range(3))  # by position in the leaves
    areas, centroids = 0.5 * np.cross(b - a, c - a), (a + b + c) / 3
    rng = np.random.default_rng(2)
    for node in range(tree.node_count):
        items = slice(tree.item_start[node], tree.item_start[node] + tree.item_count[node])
        if not tree.item_count[node]:
            continue
        weight = np.linalg.norm(areas[items], axis=1)
        centre = weight @ centroids[items] / weight.sum()
        reach = max(np.linalg.norm(corner[items] - centre, axis=1).max() for corner in (a, b, c))
        np.testing.assert_allclose(tables.vector_area[node], areas[items].sum(axis=0), rtol=0, atol=1e-13 * weight.sum())
        np.testing.assert_allclose(tables.centre[node] + structure.origin, centre, rtol=1e-12, atol=1e-12)
        assert tables.radius[node] == pytest.approx(reach, rel=1e-12)
        assert tables.area[node] == pytest.approx(weight.sum(), rel=1e-12)
        assert tables.third_moment[node] == pytest.approx(third_moment_bound(a[items], b[items], c[items], centre), rel=1e-9)
        directions = rng.normal(size=(40, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        distance = reach * np.geomspace(1.05, 200, 40)
        seen_from = centre + directions * distance[:, None]
        node_triangles = triangles[structure.leaf_order[items]]
        exact = solid_angle_winding(seen_from, vertices, node_triangles) * 4 * np.pi
        y = tables.centre[[node] * 40] - (seen_from - structure.origin)
        expanded = winding._expansion(tables, np.full(40, node), y, np.linalg.norm(y, axis=1))
        bound = 4 * tables.third_moment[node] / (distance - reach) ** 5
        assert np.all(np.abs(expanded - exact) <= bound * (1 + 1e-9) + 1e-14), node


@pytest.fixture(scope="module")
def bunny():
    """The Stanford bunny (Turk and Levoy 1994; 35947 vertices, 69451 triangles, holes in
    its base), and 60 points: in its box, near its surface and far off, with their exact
    winding numbers (every triangle's solid angle summed)."""
    data = np.load(Path(__file__).parent / "data" / "stanford_bunny.npz")
    vertices, triangles = data["vertices"], data["triangles"]
    rng = np.random.default_rng(12)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    points = np.vstack([rng.uniform(low, high, size=(30, 3)),
                        vertices[rng.integers(0, len(vertices), 25)] + rng.normal(size=(25, 3)) * 1e-3,
                        rng.normal(size=(5, 3))])
    exact = np.concatenate([solid_angle_winding(points[i:i + 10], vertices, triangles) for i in range(0, 60, 10)])
    return vertices, triangles, points, exact


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_winding_numbers_on_the_bunny_are_within_the_default_tolerance(structure_cls, bunny):
    vertices, triangles, points, exact = bunny
    assert np.ptp(exact) > 0.9  # inside, outside and near the holes
    found = structure_cls(vertices, triangles).winding_numbers(points)
    np.testing.assert_allclose(found, exact, rtol=0, atol=1e-3)


def third_moment_bound(a, b, c, centre):
    """The sum over triangles of their second moment of area about ``centre`` (area times
    the squared distance of the centroid plus a twelfth of the corners' squared distances
    from it) times their farthest corner from ``centre``."""
    g = (a + b + c) / 3
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    second = area * (np.sum((g - centre) ** 2, axis=1) + sum(np.sum((v - g) ** 2, axis=1) for v in (a, b, c)) / 12)
    farthest = np.max([np.linalg.norm(v - centre, axis=1) for v in (a, b, c)], axis=0)
    return float(np.sum(second * farthest))


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("tolerance", [0.05, 1e-3])
def test_the_nodes_a_point_accepts_have_error_bounds_adding_up_to_the_tolerance(structure_cls, tolerance, monkeypatch):
    # The proof's claim, checked from the geometry: per point, the bounds 4 T / (d - r)^5
    # of the nodes summed whole add up to at most the tolerance (in turns: over 4 pi).
    from closest_surface.measures import winding

    vertices, triangles = sphere_mesh(12)
    structure = structure_cls(vertices, triangles)
    tree, accepted = structure.tree, []
    original = winding.WindingCollector.prune

    def prune(self, depth, q, nodes):
        q, nodes, keep, bound = original(self, depth, q, nodes)
        accepted.append((q[~keep], nodes[~keep]))
        return q, nodes, keep, bound

    monkeypatch.setattr(winding.WindingCollector, "prune", prune)
    rng = np.random.default_rng(3)
    points = np.vstack([rng.normal(size=(30, 3)) * 0.7, rng.normal(size=(10, 3)) * 3])
    structure.winding_numbers(points, tolerance)
    corners = [vertices[triangles[structure.leaf_order, k]] for k in range(3)]
    total = np.zeros(len(points))
    for q, nodes in accepted:
        for query, node in zip(q, nodes):
            items = slice(tree.item_start[node], tree.item_start[node] + tree.item_count[node])
            a, b, c = (corner[items] for corner in corners)
            weight = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
            centre = weight @ ((a + b + c) / 3) / weight.sum()
            reach = max(np.linalg.norm(v - centre, axis=1).max() for v in (a, b, c))
            clear = np.linalg.norm(centre - points[query]) - reach
            assert clear > 0
            total[query] += 4 * third_moment_bound(a, b, c, centre) / clear**5 / (4 * np.pi)
    assert sum(len(q) for q, _ in accepted) > 0
    assert np.all(total <= tolerance * (1 + 1e-9))
    assert total.max() > tolerance / 10  # (the budget is used: a bound 10 times too loose would show)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), tolerance=st.sampled_from([0.3, 0.05, 1e-3, 1e-6]),
       structure_cls=st.sampled_from(STRUCTURES), scale=st.sampled_from([1e-4, 1.0, 1e5]))
def test_winding_numbers_within_the_tolerance_on_hypothesis_meshes(seed, tolerance, structure_cls, scale):
    rng = np.random.default_rng(seed)
    vertices = rng.normal(size=(int(rng.integers(3, 60)), 3)) * scale + rng.normal(size=3) * scale * 5
    triangles = rng.integers(0, len(vertices), size=(int(rng.integers(1, 120)), 3))
    points = np.vstack([rng.normal(size=(30, 3)) * scale * 2 + vertices.mean(axis=0),
                        vertices[rng.integers(0, len(vertices), 10)] + rng.normal(size=(10, 3)) * scale * 1e-3])
    exact = solid_angle_winding(points, vertices, triangles)
    found = structure_cls(vertices, triangles, **small_leaves(structure_cls)).winding_numbers(points, tolerance)
    np.testing.assert_allclose(found, exact, rtol=0, atol=tolerance + 1e-12)


@pytest.mark.parametrize("bad", [-1e-3, np.nan, np.inf * -1, "0.1", None])
def test_a_tolerance_must_be_a_number_of_zero_or_more(bad):
    structure = core.CovarianceTree(*sphere_mesh(6))
    with pytest.raises(ValueError, match="tolerance must be a number >= 0"):
        structure.winding_numbers(np.zeros((1, 3)), bad)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_contains_is_the_solid_of_a_closed_mesh_and_the_winding_rule_on_an_open_one(structure_cls):
    rng = np.random.default_rng(9)
    vertices, triangles = torus_mesh()
    points = rng.uniform(-1.6, 1.6, size=(3000, 3)) * [1, 1, 0.4]
    ring = np.hypot(np.hypot(points[:, 0], points[:, 1]) - 1.0, points[:, 2])
    inside, outside = ring < 0.35 * np.cos(np.pi / 20) * np.cos(np.pi / 40) - 0.01, ring > 0.36
    torus = structure_cls(vertices, triangles)
    np.testing.assert_array_equal(torus.contains(points[inside | outside]), inside[inside | outside])
    assert torus.contains([1.0, 0.0, 0.0]).tolist() is True and torus.contains([[0.0, 0.0, 0.0]]).tolist() == [False]
    # An open bowl: inside where the exact winding number is above one half (away from 1/2).
    vertices, triangles = sphere_mesh(24)
    bowl = structure_cls(vertices, triangles[np.all(vertices[triangles][:, :, 2] <= 1e-9, axis=1)])
    points = rng.uniform(-1.5, 1.5, size=(2000, 3))
    exact = solid_angle_winding(points, vertices, bowl.triangles)
    clear = np.abs(exact - 0.5) > 0.1
    np.testing.assert_array_equal(bowl.contains(points)[clear], (exact > 0.5)[clear])
    assert (exact[clear] > 0.5).any() and (exact[clear] < 0.5).any()
    with pytest.raises(TypeError, match="winding numbers need a mesh"):
        structure_cls(vertices).contains(points)
    with pytest.raises(ValueError, match="points row 0"):
        bowl.contains([[np.nan, 0.0, 0.0]])


def test_some_flipped_faces():
    vertices, triangles = sphere_mesh(24)
    rng = np.random.default_rng(4)
    flipped = triangles.copy()
    chosen = rng.choice(len(triangles), len(triangles) // 20, replace=False)
    flipped[chosen] = flipped[chosen][:, ::-1]
    structure = core.CovarianceTree(vertices, flipped)
    directions = rng.normal(size=(2000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radius = np.r_[rng.uniform(0.0, 0.6, 1000), rng.uniform(1.4, 2.5, 1000)]  # away from the surface
    points = directions * radius[:, None]
    inside = radius < 1
    winding = structure.signed_distances(points, method="winding_number")
    np.testing.assert_array_equal(winding.distances < 0, inside)
    # Pseudo-normals need consistent orientation: near the flipped faces they get it wrong.
    pseudo = structure.signed_distances(points, method="pseudonormal")
    assert np.any((pseudo.distances < 0) != inside)
    np.testing.assert_allclose(np.abs(pseudo.distances), np.abs(winding.distances), rtol=1e-12)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_signs_and_winding_numbers_follow_a_refit(structure_cls):
    rng = np.random.default_rng(5)
    vertices, triangles, points, inside = sphere_cases(rng, 400)
    structure = structure_cls(vertices, triangles)
    for method in SIGN_METHODS:  # what the signs derive from the vertices, worked out before the refit
        structure.signed_distances(points, method=method)
    # Turned, stretched and moved: a point is inside the new mesh where its preimage was inside the old.
    turn, stretch = 0.8, np.diag([1.5, 0.8, 1.1])
    matrix = np.array([[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0], [0, 0, 1]]) @ stretch
    moved, mapped = (p @ matrix.T + [0.3, -0.2, 0.1] for p in (vertices, points))
    structure.refit(moved)
    _, distances, _ = closest_on_mesh(mapped, moved, triangles)
    for method in SIGN_METHODS:
        result = structure.signed_distances(mapped, method=method)
        np.testing.assert_array_equal(result.distances < 0, inside)
        np.testing.assert_allclose(np.abs(result.distances), distances, rtol=1e-12, atol=1e-12)
    # Within the tolerance after the refit too: the tables go with the old vertices.
    np.testing.assert_allclose(structure.winding_numbers(mapped, 1e-4), solid_angle_winding(mapped, moved, triangles),
                               atol=1e-4)


def test_signed_distances_validate():
    with pytest.raises(TypeError, match="a point cloud has no inside"):
        core.CovarianceTree(np.eye(3)).signed_distances(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="method must be one of"):
        core.CovarianceTree(np.eye(3), np.array([[0, 1, 2]])).signed_distances(np.zeros((1, 3)), method="ray")


def test_two_way_hausdorff_against_brute_force():
    va, ta = sphere_mesh(16)
    vb, tb = sphere_mesh(10)
    vb = vb * [1.2, 0.9, 1.0] + [0.1, 0.0, -0.05]
    result = core.hausdorff(core.CovarianceTree(va, ta), core.BucketGrid(vb, tb))
    samples_a = np.vstack([va, va[ta].mean(axis=1)])
    samples_b = np.vstack([vb, vb[tb].mean(axis=1)])
    forward = closest_on_mesh(samples_a, vb, tb)[1].max()
    backward = closest_on_mesh(samples_b, va, ta)[1].max()
    assert result.forward == pytest.approx(forward, rel=1e-12)
    assert result.backward == pytest.approx(backward, rel=1e-12)
    assert result.symmetric == max(result.forward, result.backward)
    assert closest_on_mesh(result.forward_point[None], vb, tb)[1][0] == pytest.approx(forward, rel=1e-12)
    with pytest.raises(TypeError, match="structure_b must be a mesh search structure"):
        core.hausdorff(core.CovarianceTree(va, ta), core.CovarianceTree(vb))
    # Samples passed: no bound on the surfaces' own distances.
    assert core.hausdorff(core.CovarianceTree(va, ta), core.BucketGrid(vb, tb), samples_a=samples_a).forward_bound is None
    with pytest.raises(TypeError, match="hausdorff_samples needs a mesh search structure"):
        core.hausdorff_samples(core.CovarianceTree(vb))
    # From distances found by any search: the same result, and a clear error for a miscount.
    found = core.HausdorffResult.from_distances(samples_a, closest_on_mesh(samples_a, vb, tb)[1],
                                                samples_b, closest_on_mesh(samples_b, va, ta)[1])
    assert (found.forward, found.backward) == (forward, backward)
    with pytest.raises(ValueError, match=r"backward must hold one distance per sample \(%d\); got shape \(3,\)" % len(samples_b)):
        core.HausdorffResult.from_distances(samples_a, np.zeros(len(samples_a)), samples_b, np.zeros(3))
    with pytest.raises(ValueError, match="covering_b must be a number >= 0; got -1.0"):
        core.HausdorffResult.from_distances(samples_a, np.zeros(len(samples_a)), samples_b, np.zeros(len(samples_b)), 0.1, -1.0)



def _assert_same_points(rows, expected):
    """The same points in any order (each within rounding of one of the others)."""
    assert rows.shape == expected.shape
    gaps = np.sqrt(((rows[:, None] - expected[None]) ** 2).sum(axis=2))
    assert gaps.min(axis=1).max() < 1e-14 and gaps.min(axis=0).max() < 1e-14


@pytest.mark.parametrize("subdivisions", [1, 2, 3, 4])
def test_hausdorff_bounds_the_surfaces_own_distance(subdivisions):
    # Coarse spheres: between samples the surfaces lie farther apart than at them.
    va, ta = sphere_mesh(6)
    vb, tb = sphere_mesh(8)
    vb = vb * [1.3, 0.8, 1.0] + [0.2, 0.0, -0.1]
    result = core.hausdorff(core.CovarianceTree(va, ta), core.CovarianceTree(vb, tb), subdivisions=subdivisions)
    samples, expected_covering = oracle_samples(va, ta, subdivisions)
    own, covering = core.hausdorff_samples(core.CovarianceTree(va, ta), subdivisions)
    _assert_same_points(own, samples)
    assert covering == pytest.approx(expected_covering, rel=1e-12)
    forward = closest_on_mesh(samples, vb, tb)[1].max()
    assert result.forward == pytest.approx(forward, rel=1e-12)
    # The lattice of 12 steps holds these samples: its value lies between the sampled
    # one and the bound (the surfaces' own lies there too).
    dense = closest_on_mesh(oracle_samples(va, ta, 12)[0], vb, tb)[1].max()
    assert result.forward <= dense <= result.forward_bound
    assert result.forward_bound == pytest.approx(result.forward + covering, rel=1e-12)
    assert result.symmetric_bound == max(result.forward_bound, result.backward_bound)


@pytest.mark.parametrize("gap", [0.6, -0.4], ids=["apart", "crossing"])
@pytest.mark.parametrize("subdivisions", [1, 3])
def test_closest_approach_lies_in_its_range(gap, subdivisions):
    # Spheres of radius 1 and 0.6 (faceted), their centres 1.6 + gap apart.
    va, ta = sphere_mesh(6)
    vb, tb = sphere_mesh(7)
    vb = vb * 0.6 + [1.6 + gap, 0.0, 0.0]
    result = core.hausdorff(core.CovarianceTree(va, ta), core.CovarianceTree(vb, tb), subdivisions=subdivisions)
    own, other = oracle_samples(va, ta, subdivisions)[0], oracle_samples(vb, tb, subdivisions)[0]
    sampled = min(closest_on_mesh(own, vb, tb)[1].min(), closest_on_mesh(other, va, ta)[1].min())
    assert result.closest_approach == pytest.approx(sampled, rel=1e-12)
    # The 12-step lattices come closer (they hold these samples), and no closer than the bound.
    dense = min(closest_on_mesh(oracle_samples(va, ta, 12)[0], vb, tb)[1].min(),
                closest_on_mesh(oracle_samples(vb, tb, 12)[0], va, ta)[1].min())
    assert result.closest_approach_bound <= dense <= result.closest_approach * (1 + 1e-12)
    if gap > 0:
        assert result.closest_approach_bound > 0.3  # the surfaces stay some 0.6 apart
    else:  # they cross: the bound cannot say more than that they may touch
        assert result.closest_approach_bound == 0.0


@pytest.mark.parametrize("corners", [
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(0.75), 0.0]],  # equilateral: the worst case
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.45, 0.08, 0.0]],  # obtuse
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],  # right-angled
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.3, 0.002, 0.0]],  # a needle
], ids=["equilateral", "obtuse", "right", "needle"])
@pytest.mark.parametrize("subdivisions", [1, 2, 5])
def test_hausdorff_samples_cover_each_triangle(corners, subdivisions):
    corners = np.array(corners) * 3.0 + [10.0, -4.0, 2.0]
    triangle = core.CovarianceTree(corners, np.array([[0, 1, 2]]))
    samples, covering = core.hausdorff_samples(triangle, subdivisions)
    # Random points on the triangle, and their distance to the nearest sample.
    rng = np.random.default_rng(subdivisions)
    r1, r2 = np.sqrt(rng.random(20000)), rng.random(20000)
    points = (1 - r1)[:, None] * corners[0] + (r1 * (1 - r2))[:, None] * corners[1] + (r1 * r2)[:, None] * corners[2]
    farthest = np.sqrt(((points[:, None] - samples[None]) ** 2).sum(axis=2).min(axis=1)).max()
    assert farthest <= covering
    equilateral = np.allclose(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1), 3.0)
    if equilateral and subdivisions == 2:  # the centres of its corner sub-triangles are that far
        assert farthest >= 0.97 * covering
    with pytest.raises(ValueError, match="subdivisions must be a whole number >= 1"):
        core.hausdorff_samples(triangle, 0)
