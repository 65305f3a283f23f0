"""The triangle kernel, bounding spheres, refit and node boxes, each against an
independent reference."""

import os
import subprocess
import sys
import weakref
from pathlib import Path

import numpy as np
import pytest

import closest_surface as core
from oracle import (closest_on_mesh, closest_on_triangles, exact_squared_distance, fraction_sqrt,
                    minimal_sphere_radius,
                    worst_spots as oracle_worst_spots)
from meshes import STRUCTURES, random_mesh, run_steps, sphere_mesh

ROOT = Path(__file__).resolve().parents[2]


def test_closest_points_on_triangles_matches_exact_oracle():
    rng = np.random.default_rng(0)
    n = 400
    a, b, c = rng.normal(size=(3, n, 3))
    # Make some triangles degenerate and some obtuse or needle-like.
    c[:40] = a[:40] + 0.37 * (b[:40] - a[:40])
    b[40:60] = a[40:60]
    c[60:80] = (a[60:80] + b[60:80]) / 2 + 1e-9 * rng.normal(size=(20, 3))
    points = rng.normal(size=(n, 3)) * 2
    result = core.closest_points_on_triangles(points, a, b, c)
    exact = np.array([fraction_sqrt(exact_squared_distance(p, x, y, z)) for p, x, y, z in zip(points, a, b, c)])
    np.testing.assert_allclose(result.distances, exact, rtol=1e-12, atol=1e-13)
    rebuilt = np.einsum("nc,ncj->nj", result.barycentric, np.stack([a, b, c], axis=1))
    np.testing.assert_allclose(rebuilt, result.points, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(result.points - points, axis=1), result.distances, atol=1e-12)


@pytest.mark.parametrize("scale", [1e-30, 1e-3, 1.0, 1e4, 3e16])
def test_float32_screen_stays_within_its_error_bound(scale):
    # The search drops a triangle when its float32 distance, less the bound, exceeds
    # another's plus the bound: the bound must hold for every kind of triangle.
    from closest_surface.kernels.triangles import TriangleFrames, screen_error

    rng = np.random.default_rng(29)
    n = 4000
    a = rng.normal(size=(n, 3))
    b, c = a + 0.01 * rng.normal(size=(2, n, 3))  # small
    b[1000:2000] = a[1000:2000] + rng.normal(size=(1000, 3))  # needles
    c[1000:2000] = a[1000:2000] + 0.3 * (b[1000:2000] - a[1000:2000]) + 1e-7 * rng.normal(size=(1000, 3))
    b[2000:3000], c[2000:3000] = rng.normal(size=(2, 1000, 3))  # large, obtuse
    c[3000:3500] = a[3000:3500] - 40 * (b[3000:3500] - a[3000:3500]) + 1e-9 * rng.normal(size=(500, 3))  # slivers
    b[3500:], c[3500:] = a[3500:], a[3500:] + rng.normal(size=(500, 3))  # degenerate: two corners shared
    a, b, c = a * scale, b * scale, c * scale
    points = rng.normal(size=(n, 3)) * scale * rng.choice([0.01, 1.0, 30.0], size=(n, 1))
    frames = TriangleFrames(*(np.ascontiguousarray(x.T) for x in (a, b, c)))
    screened = frames.screen_distances(*(np.ascontiguousarray(points.T, dtype=np.float32)), np.arange(n))
    exact = np.sqrt(closest_on_triangles(points, a, b, c)[1])
    bound = screen_error(np.abs(points).max(), max(np.abs(x).max() for x in (a, b, c)))
    assert np.all(np.abs(screened.astype(np.float64) - exact) <= bound)


def test_closest_points_on_triangles_regions_by_hand():
    a, b, c = np.array([0.0, 0, 0]), np.array([2.0, 0, 0]), np.array([0.0, 2, 0])
    points = np.array([[0.5, 0.5, 3], [-1, -1, 0], [1, -1, 0], [2, 2, 0], [3, -1, 0]])
    result = core.closest_points_on_triangles(points, a, b, c)
    np.testing.assert_allclose(result.points, [[0.5, 0.5, 0], [0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(result.barycentric, [[0.5, 0.25, 0.25], [1, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0.5], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(result.distances, [3, np.sqrt(2), 1, np.sqrt(2), np.sqrt(2)])


def test_closest_points_on_triangles_validates():
    with pytest.raises(ValueError, match=r"must broadcast to one shape .* a \(2, 3\)"):
        core.closest_points_on_triangles(np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"points row 1 .* must be finite"):
        core.closest_points_on_triangles([[0, 0, 0], [np.nan, 0, 0]], [0, 0, 0], [1, 0, 0], [0, 1, 0])


def test_bounding_spheres_enclose_and_are_minimal():
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 2000, 3))
    c[:100] = a[:100] + 0.5 * (b[:100] - a[:100])  # collinear
    b[100:150] = a[100:150]  # coincident corners
    centres, radii = core.bounding_spheres(a, b, c)
    for corner in (a, b, c):
        assert np.all(np.linalg.norm(corner - centres, axis=1) <= radii * (1 + 1e-12))
    # By hand: the sphere on the longest edge when it holds the third corner, else the circumsphere.
    for i in range(len(a)):
        expected = minimal_sphere_radius(a[i], b[i], c[i])
        assert radii[i] == pytest.approx(expected, rel=1e-9, abs=1e-12), i


def test_bounding_sphere_right_and_equilateral_by_hand():
    centres, radii = core.bounding_spheres(
        np.array([[0.0, 0, 0], [0, 0, 0]]), np.array([[2.0, 0, 0], [1, 0, 0]]), np.array([[0.0, 2, 0], [0.5, np.sqrt(3) / 2, 0]])
    )
    np.testing.assert_allclose(centres[0], [1, 1, 0])
    assert radii[0] == pytest.approx(np.sqrt(2))
    np.testing.assert_allclose(centres[1], [0.5, np.sqrt(3) / 6, 0], atol=1e-15)
    assert radii[1] == pytest.approx(1 / np.sqrt(3))


@pytest.mark.parametrize("count", [1, 1023, 1024, 1025, 5000])
def test_shifted_rows_equal_numpys_broadcast(count):
    # Blocks of rows plus the rest: every size around a block's must add the same bits.
    from closest_surface.kernels.vectors import shifted

    rng = np.random.default_rng(count)
    rows = rng.normal(size=(count, 3)) * 10.0 ** rng.integers(-20, 20, size=(count, 1))
    offset = np.array([1e-3, -7.5e5, 3.25])
    np.testing.assert_array_equal(shifted(rows, offset), rows + offset)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("deformation", ["random", "twist"])
def test_refit_stays_exact_after_deformation(structure_cls, deformation):
    rng = np.random.default_rng(9)
    vertices, triangles = sphere_mesh(20)
    structure = structure_cls(vertices, triangles)
    points = rng.normal(size=(800, 3)) * 1.3
    # The second refit, to other positions, reuses what the first found about the tree
    # (the covariance tree's fit plan).
    first = _deformed(vertices, deformation, rng)
    for moved in (first, first * [1.3, 0.8, 1.0] + 0.2):
        structure.refit(moved)
        result = structure.closest_points(points)
        _, distances, _ = closest_on_mesh(points, moved, triangles)
        np.testing.assert_allclose(result.distances, distances, rtol=1e-12, atol=1e-12)


def _deformed(vertices, kind, rng):
    if kind == "random":
        return vertices + rng.normal(scale=0.15, size=vertices.shape)
    angle = 2.0 * vertices[:, 2]
    cos, sin = np.cos(angle), np.sin(angle)
    return np.stack([cos * vertices[:, 0] - sin * vertices[:, 1], sin * vertices[:, 0] + cos * vertices[:, 1], vertices[:, 2] * 1.5], axis=1)


@pytest.mark.parametrize("deformation", ["random", "twist", "degenerate"])
def test_refit_frames_are_the_frames_of_the_moved_triangles(deformation):
    # A refit starts each triangle from its previous turn and turns again only where
    # another edge became the (first) longest: the frames must be those computed afresh
    # from the moved corners (the twist keeps ties between equal edges).
    from closest_surface.kernels.triangles import TriangleFrames

    rng = np.random.default_rng(29)
    vertices, triangles = sphere_mesh(40)
    structure = core.CovarianceTree(vertices, triangles)
    before = structure.items.frames.first_corner.copy()
    if deformation == "degenerate":  # every third triangle's corners made one point or a line
        moved = vertices.copy()
        moved[triangles[::3, 1]] = moved[triangles[::3, 0]]
        moved[triangles[1::3, 2]] = (moved[triangles[1::3, 0]] + moved[triangles[1::3, 1]]) / 2
    else:
        moved = _deformed(vertices, deformation, rng)
    structure.refit(moved)
    refitted = structure.items.frames
    fresh = TriangleFrames(*structure.items.corner_columns)
    assert (refitted.first_corner != before).mean() > 0.05  # many turned again
    np.testing.assert_array_equal(refitted.first_corner, fresh.first_corner)
    np.testing.assert_array_equal(refitted.table, fresh.table)
    np.testing.assert_array_equal(refitted.screen, fresh.screen)


def test_turned_frames_settle_ties_for_the_longest_edge_by_input_order():
    # Corners handed over turned (as a refit does) must give the frames of the corners
    # in input order, where the first longest edge in input order starts the frame:
    # every tie pattern between equal longest edges, from every previous turn.
    from closest_surface.kernels.triangles import TURNS, TriangleFrames

    by_hand = np.array([
        [[0, 0, 0], [2, 0, 0], [1, 3, 0]],  # bc = ca longest
        [[1, 3, 0], [0, 0, 0], [2, 0, 0]],  # ab = ca longest
        [[2, 0, 0], [1, 3, 0], [0, 0, 0]],  # ab = bc longest
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]],  # equilateral: all three tie
        [[0, 0, 0], [1, 1, 0], [1, 1, 0]],  # two corners coincide: ab = ca
        [[0, 0, 0], [0, 0, 0], [0, 0, 0]],  # one point: every edge ties at 0
        [[0, 0, 0], [3, 0, 0], [0, 4, 0]],  # no tie
    ], dtype=float)
    corners = [np.ascontiguousarray(by_hand[:, k].T) for k in range(3)]
    fresh = TriangleFrames(*corners)
    for previous in range(3):
        turns = np.full(len(by_hand), previous, dtype=np.int8)
        turned = [corners[TURNS[previous, j]] for j in range(3)]  # frame corner j is input corner TURNS[t, j]
        refitted = TriangleFrames(*turned, turns=turns)
        np.testing.assert_array_equal(refitted.first_corner, fresh.first_corner)
        np.testing.assert_array_equal(refitted.table, fresh.table)
        np.testing.assert_array_equal(refitted.screen, fresh.screen)
    np.testing.assert_array_equal(fresh.first_corner, [1, 0, 0, 0, 0, 0, 1])


@pytest.mark.parametrize("deformation", ["random", "twist"])
def test_covariance_tree_refit_boxes_from_levels_down_hold_their_triangles(monkeypatch, deformation):
    from closest_surface.structures import oriented_boxes

    # Large trees refit inner boxes from the boxes REFIT_LEVELS down: force it on a small one.
    monkeypatch.setattr(oriented_boxes, "_REFIT_MIN_LEAVES", 0)
    rng = np.random.default_rng(19)
    vertices, triangles = sphere_mesh(40)
    moved = _deformed(vertices, deformation, rng)
    structure = core.CovarianceTree(vertices, triangles)
    tree = structure.tree
    assert tree.depth > oriented_boxes.REFIT_LEVELS + 2
    structure.refit(moved)
    local = moved - structure.origin
    for node in range(tree.node_count):
        items = structure.leaf_order[tree.item_start[node]:tree.item_start[node] + tree.item_count[node]]
        corners = local[triangles[items].ravel()] @ structure.bounds.frames.axes[:, node].reshape(3, 3).T
        assert np.all(corners >= structure.bounds.low[node] - 1e-12) and np.all(corners <= structure.bounds.high[node] + 1e-12), node
    # The boxes hold the tight ones (around every leaf box beneath), and some are looser.
    refitted = structure.bounds.low.copy(), structure.bounds.high.copy()
    structure.refit(moved, tight=True)
    tight = structure.bounds.low.copy(), structure.bounds.high.copy()
    assert np.all(refitted[0] <= tight[0] + 1e-12) and np.all(refitted[1] >= tight[1] - 1e-12)
    assert np.any(refitted[0] < tight[0] - 1e-9)
    points = rng.normal(size=(800, 3)) * 1.3
    _, distances, _ = closest_on_mesh(points, moved, triangles)
    for option in (False, True):
        structure.refit(moved, tight=option)
        np.testing.assert_allclose(structure.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)
    # tight=True fits every box around all the leaf boxes beneath, as a build does.
    np.testing.assert_array_equal(structure.bounds.low, tight[0])
    np.testing.assert_array_equal(structure.bounds.high, tight[1])
    with pytest.raises(TypeError, match="tight must be True or False"):
        structure.refit(moved, tight="yes")


@pytest.mark.parametrize("mesh", ["shared vertices", "triangle soup"])
def test_covariance_tree_refit_fits_every_leaf_to_its_corners(mesh):
    # Refits fit each leaf over its distinct corner vertices, in tables of similar widths.
    vertices, triangles = sphere_mesh(90)
    if mesh == "triangle soup":
        vertices, triangles = vertices[triangles].reshape(-1, 3), np.arange(3 * len(triangles)).reshape(-1, 3)
    structure = core.CovarianceTree(vertices, triangles)
    rng = np.random.default_rng(23)
    for moved in (_deformed(vertices, "twist", rng), _deformed(vertices, "random", rng)):
        structure.refit(moved)  # the second reuses the first's tables
    tables = structure.bounds.frames.refit_plan.steps[0].tables
    assert len(tables) > 1 and len({rows.shape[0] for _, rows in tables}) > 1
    tree = structure.tree
    leaves = tree.leaves_in_item_order
    corners = (moved - structure.origin)[triangles[structure.leaf_order]]  # (item, corner, xyz), leaf order
    owner = np.repeat(np.arange(len(leaves)), tree.item_count[leaves])
    projected = np.einsum("mij,mcj->mci", structure.bounds.frames.axes[:, leaves].T.reshape(-1, 3, 3)[owner], corners)
    first = tree.item_start[leaves]
    np.testing.assert_allclose(structure.bounds.low[leaves], np.minimum.reduceat(projected.min(axis=1), first), rtol=0, atol=1e-12)
    np.testing.assert_allclose(structure.bounds.high[leaves], np.maximum.reduceat(projected.max(axis=1), first), rtol=0, atol=1e-12)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_refit_point_cloud(structure_cls):
    rng = np.random.default_rng(10)
    cloud = rng.normal(size=(300, 3))
    structure = structure_cls(cloud)
    moved = cloud * [2.0, 0.5, 1.0] + 3.0
    structure.refit(moved)
    points = rng.normal(size=(200, 3)) * 2 + 3
    d = np.linalg.norm(points[:, None] - moved[None], axis=2)
    result = structure.closest_points(points)
    assert np.array_equal(result.indices, d.argmin(axis=1))
    np.testing.assert_array_equal(result.points, moved[result.indices])


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_refit_lets_the_old_items_go_before_it_fits_the_bounds(structure_cls, monkeypatch):
    # The old items hold the triangle frames (177 bytes a triangle): kept through the
    # fit, they raised a 1M-triangle job's peak memory by a fifth. The signed distances'
    # and winding numbers' tables, derived from them, must not keep them either.
    vertices, triangles = sphere_mesh(8)
    structure = structure_cls(vertices, triangles)
    structure.signed_distances(vertices[:5])
    structure.winding_numbers(vertices[:5])
    old = weakref.ref(structure.items)
    alive_during_fit = []
    prepare = type(structure)._prepare_items

    def spy(self, **how):
        alive_during_fit.append(old() is not None)
        return prepare(self, **how)

    monkeypatch.setattr(type(structure), "_prepare_items", spy)
    structure.refit(vertices * 1.1)
    assert alive_during_fit == [False]


def test_refit_rejects_other_counts_and_bad_triangles_and_changes_nothing():
    vertices, triangles = sphere_mesh(8)
    structure = core.CovarianceTree(vertices, triangles)
    points = np.random.default_rng(12).normal(size=(200, 3))
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    bad = [
        ((np.eye(4)[:, :3],), ValueError, "same number of vertices"),
        ((vertices * 2, triangles[1:]), ValueError, "same number of triangles"),
        ((vertices * 2, triangles + len(vertices)), ValueError, "indexes a vertex outside"),
        ((vertices * 2, triangles.astype(float) + 0.5), TypeError, "whole-number vertex indices"),
    ]
    for arguments, error, message in bad:
        with pytest.raises(error, match=message):
            structure.refit(*arguments)
        np.testing.assert_allclose(structure.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)
    cloud = core.CovarianceTree(vertices)
    with pytest.raises(TypeError, match="a cloud has none"):
        cloud.refit(vertices * 2, triangles)


def test_refit_onto_flipped_quad_diagonals():
    # A grid of quads whose diagonals flip where an edit moved it, as Blender
    # triangulates them: the refitted tree answers for the new triangles.
    n = 30
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    v = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([v[:-1, :-1], v[1:, :-1], v[1:, 1:], v[:-1, 1:]], axis=-1).reshape(-1, 4)
    split = lambda flip: np.where(flip[:, None, None], quads[:, [[0, 1, 3], [1, 2, 3]]], quads[:, [[0, 1, 2], [0, 2, 3]]]).reshape(-1, 3)
    moved = vertices.copy()
    bump = np.linalg.norm(vertices[:, :2] - [9.0, 12.0], axis=1) < 4
    moved[bump, 2] = 3.0 * np.random.default_rng(13).random(bump.sum())
    flip = np.zeros(len(quads), dtype=bool)
    flip[np.any(bump[quads], axis=1)] = True
    for structure_cls in STRUCTURES:
        structure = structure_cls(vertices, split(np.zeros(len(quads), dtype=bool)))
        structure.refit(moved, split(flip))
        points = np.random.default_rng(14).uniform([0, 0, -2], [n, n, 5], size=(500, 3))
        _, distances, _ = closest_on_mesh(points, moved, split(flip))
        np.testing.assert_allclose(structure.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)


def test_covariance_tree_exact_box_items_fits_small_nodes_to_their_corners():
    rng = np.random.default_rng(31)
    vertices, triangles = sphere_mesh(40)
    vertices = vertices + rng.normal(scale=0.05, size=vertices.shape)
    structure = core.CovarianceTree(vertices, triangles, exact_box_items=64)
    unions = core.CovarianceTree(vertices, triangles, exact_box_items=0)
    tree = structure.tree
    local = vertices - structure.origin
    exact = 0
    for node in range(tree.node_count):
        items = structure.leaf_order[tree.item_start[node]:tree.item_start[node] + tree.item_count[node]]
        corners = local[triangles[items].ravel()] @ structure.bounds.frames.axes[:, node].reshape(3, 3).T
        if tree.item_count[node] <= 64:  # leaves and small inner nodes touch their corners
            np.testing.assert_allclose(structure.bounds.low[node], corners.min(axis=0), rtol=0, atol=1e-12)
            np.testing.assert_allclose(structure.bounds.high[node], corners.max(axis=0), rtol=0, atol=1e-12)
            exact += tree.child_count[node] > 0
        else:
            assert np.all(corners >= structure.bounds.low[node] - 1e-12) and np.all(corners <= structure.bounds.high[node] + 1e-12)
    assert exact > 10
    # Without the option those inner boxes hold the leaf boxes, and some overshoot.
    assert np.all(unions.bounds.low <= structure.bounds.low + 1e-12) and np.all(unions.bounds.high >= structure.bounds.high - 1e-12)
    assert np.any(unions.bounds.low < structure.bounds.low - 1e-6)
    points = rng.normal(size=(800, 3)) * 1.3
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    np.testing.assert_allclose(structure.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)
    # A refit takes looser boxes; a tight one fits as the build did.
    built = structure.bounds.low.copy(), structure.bounds.high.copy()
    structure.refit(vertices)
    assert np.any(structure.bounds.low < built[0] - 1e-6)
    structure.refit(vertices, tight=True)
    np.testing.assert_array_equal(structure.bounds.low, built[0])
    np.testing.assert_array_equal(structure.bounds.high, built[1])
    # Every inner node exact: no union left.
    every = core.CovarianceTree(vertices, triangles, exact_box_items=len(triangles))
    assert np.all(every.bounds.low >= built[0] - 1e-12) and np.all(every.bounds.high <= built[1] + 1e-12)
    np.testing.assert_allclose(every.closest_points(points).distances, distances, rtol=1e-12, atol=1e-12)


def test_covariance_tree_inner_boxes_are_the_union_of_the_leaf_boxes_beneath():
    # Without exact small boxes every inner box is the smallest box in its frame around
    # the leaf boxes beneath it, whether fitted to them or taken from children that
    # share its axes: against the leaf boxes' own corners, and the leaves against theirs.
    rng = np.random.default_rng(37)
    vertices, triangles = sphere_mesh(30)
    vertices = vertices * [3.0, 1.0, 0.4] + rng.normal(scale=0.03, size=vertices.shape) + 50.0
    structure = core.CovarianceTree(vertices, triangles, exact_box_items=0)
    tree = structure.tree
    local = vertices - structure.origin
    frames = structure.bounds.frames.axes.T.reshape(-1, 3, 3)
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    leaves = np.flatnonzero(tree.child_count == 0)
    leaf_corners = {}
    for leaf in leaves:
        items = structure.leaf_order[tree.item_start[leaf]:tree.item_start[leaf] + tree.item_count[leaf]]
        corners = local[triangles[items].ravel()] @ frames[leaf].T
        np.testing.assert_allclose(structure.bounds.low[leaf], corners.min(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(structure.bounds.high[leaf], corners.max(axis=0), rtol=0, atol=1e-12)
        box = np.where(bits, structure.bounds.high[leaf], structure.bounds.low[leaf])
        leaf_corners[tree.item_start[leaf]] = box @ frames[leaf]
    starts = np.array(sorted(leaf_corners))
    shared = 0
    for node in np.flatnonzero(tree.child_count > 0):
        inside = (starts >= tree.item_start[node]) & (starts < tree.item_start[node] + tree.item_count[node])
        corners = np.concatenate([leaf_corners[s] for s in starts[inside]]) @ frames[node].T
        np.testing.assert_allclose(structure.bounds.low[node], corners.min(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(structure.bounds.high[node], corners.max(axis=0), rtol=0, atol=1e-12)
        children = tree.first_child[node] + np.arange(2)
        shared += all(np.allclose(frames[c], frames[node][[1, 0, 2]] * [[1], [-1], [1]]) for c in children)
    assert shared > 20  # the children's boxes were reused there


def _reference_table_widths(counts, chunk):
    """The table widths rule as its docstring says it, one class at a time."""
    widest = int(counts.max(initial=1))
    if len(counts) * widest <= chunk:
        return np.full(len(counts), widest)
    choices = sorted({w for p in range(2, 40) for w in (1 << p, 3 << (p - 2)) if w >= 4})
    widths = np.array([next(w for w in choices if w >= c) for c in counts.tolist()])
    classes = sorted(set(widths.tolist()))
    for narrow, wide in zip(classes[:-1], classes[1:]):
        if (widths == narrow).sum() * narrow < chunk // 4:
            widths[widths == narrow] = wide
    return widths


@pytest.mark.parametrize("seed", range(6))
def test_table_widths_follow_their_rule(seed):
    from closest_surface.structures.oriented_boxes import _table_widths

    rng = np.random.default_rng(seed)
    counts = np.concatenate([rng.integers(1, int(rng.choice([5, 9, 40, 300, 5000])), int(rng.integers(1, 20000))),
                             rng.integers(1, 3, int(rng.integers(0, 3000)))])
    for chunk in (1024, 32768, 10**6):
        np.testing.assert_array_equal(_table_widths(counts, chunk), _reference_table_widths(counts, chunk))


def test_covariance_tree_small_boxes_are_exact_in_every_table_width():
    # Nodes of up to exact_box_items triangles are fitted to their corners in padded
    # tables of several widths (a mesh large enough for more than one): every such box
    # must be the exact extremes of its corners in its frame, whichever table it was in.
    from closest_surface.structures.oriented_boxes import _table_widths
    from closest_surface.tree.build import BUILD_CHUNK

    rng = np.random.default_rng(41)
    vertices, triangles = sphere_mesh(128)  # 64k triangles: leaves in more than one table
    vertices = vertices * [2.0, 1.0, 0.5] + rng.normal(scale=0.004, size=vertices.shape) - 30.0
    structure = core.CovarianceTree(vertices, triangles)
    tree = structure.tree
    small = np.flatnonzero(tree.item_count <= structure.options["exact_box_items"])
    leaves = tree.leaves_in_item_order
    assert len(np.unique(_table_widths(tree.item_count[leaves], BUILD_CHUNK))) >= 2
    local = vertices - structure.origin
    frames = structure.bounds.frames.axes.T.reshape(-1, 3, 3)
    for node in small:
        items = structure.leaf_order[tree.item_start[node]:tree.item_start[node] + tree.item_count[node]]
        corners = local[triangles[items].ravel()] @ frames[node].T
        np.testing.assert_allclose(structure.bounds.low[node], corners.min(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(structure.bounds.high[node], corners.max(axis=0), rtol=0, atol=1e-12)
    assert len(small) > len(leaves)  # inner nodes were fitted exactly too


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda c: c.__name__)
def test_node_boxes_hold_their_items(structure_cls):
    rng = np.random.default_rng(12)
    vertices, triangles = random_mesh(rng, 300, 500)
    vertices = vertices * [3.0, 1.0, 0.2] + 100.0
    structure = structure_cls(vertices, triangles)
    tree = structure.tree
    total = 0
    for depth in range(tree.depth + 1):
        boxes = structure.node_boxes(depth)
        nodes = tree.level(depth)
        assert boxes.shape == (len(nodes), 8, 3)
        for box, node in zip(boxes, nodes):
            # Box axes from its corners: corner 0 is (low, low, low); 1, 2, 4 step along x, y, z.
            origin = box[0]
            axes = np.stack([box[1] - origin, box[2] - origin, box[4] - origin])
            items = structure.leaf_order[tree.item_start[node]:tree.item_start[node] + tree.item_count[node]]
            corners = vertices[triangles[items].ravel()]
            local = np.linalg.lstsq(axes.T, (corners - origin).T, rcond=None)[0].T if np.linalg.matrix_rank(axes) == 3 else None
            if local is not None:
                assert np.all(local >= -1e-9) and np.all(local <= 1 + 1e-9)
        total += len(nodes)
    assert total == tree.node_count
    assert structure.node_boxes(tree.depth + 1).shape == (0, 8, 3)


def test_covariance_tree_boxes_are_oriented():
    # A long thin slab along (1, 1, 0): the root box must follow it, unlike an axis-aligned box.
    rng = np.random.default_rng(13)
    t = rng.uniform(-5, 5, 400)
    s = rng.uniform(-0.1, 0.1, 400)
    cloud = np.stack([t + s, t - s, rng.uniform(-0.01, 0.01, 400)], axis=1) / np.sqrt(2)
    box = core.CovarianceTree(cloud).node_boxes(0)[0]
    edges = np.linalg.norm(np.stack([box[1] - box[0], box[2] - box[0], box[4] - box[0]]), axis=1)
    assert sorted(edges)[-1] == pytest.approx(np.ptp(t), rel=0.05)
    assert sorted(edges)[1] < 0.3


def test_covariance_tree_splits_along_principal_axes_through_centroids():
    from closest_surface.structures.covariance_tree import FRAME_EVERY

    # Far from the origin and anisotropic, so that a frame or plane off by the origin shows.
    rng = np.random.default_rng(23)
    vertices, triangles = sphere_mesh(40)
    vertices = (vertices + rng.normal(scale=0.03, size=vertices.shape)) * [4.0, 1.5, 0.5] + 1e4
    structure = core.CovarianceTree(vertices, triangles, leaf_size=4)
    tree = structure.tree
    centroids = (vertices[triangles].mean(axis=1) - structure.origin)[structure.leaf_order]
    depth_of = np.repeat(np.arange(tree.depth + 1), np.diff(tree.level_start))
    principal = 0
    for node in np.flatnonzero(tree.child_count > 0):
        frame = structure.bounds.frames.axes[:, node].reshape(3, 3)
        np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(frame) == pytest.approx(1.0)
        own = centroids[tree.item_start[node]:tree.item_start[node] + tree.item_count[node]]
        values, vectors = np.linalg.eigh(np.cov(own.T, bias=True))
        if depth_of[node] % FRAME_EVERY == 0:  # a frame of its own: x along the largest variance
            if values[2] > 1.01 * values[1]:
                assert abs(frame[0] @ vectors[:, 2]) > 1 - 1e-9
                principal += 1
        else:  # its parent's frame, turned so that x is the parent's y axis
            parent = np.flatnonzero((tree.first_child <= node) & (node < tree.first_child + tree.child_count))[0]
            above = structure.bounds.frames.axes[:, parent].reshape(3, 3)
            np.testing.assert_allclose(frame, [above[1], -above[0], above[2]], atol=0)
        # The split plane is normal to x through the centroid (float32 rows), and the
        # children hold the centroids on either side of it.
        axis, offset = structure.bounds.frames.split[:3, node].astype(np.float64), float(structure.bounds.frames.split[3, node])
        np.testing.assert_allclose(axis, frame[0], atol=1e-7)
        assert offset == pytest.approx(float(own.mean(axis=0) @ frame[0]), abs=1e-6 * np.abs(own).max())
        sides = []
        for child in tree.first_child[node] + np.arange(2):
            x = centroids[tree.item_start[child]:tree.item_start[child] + tree.item_count[child]] @ frame[0]
            sides.append((x.min(), x.max()))
        assert sides[0][1] <= sides[1][0]
    assert principal > 20


def test_bucket_grid_cells_are_the_cubes_holding_the_centroids():
    rng = np.random.default_rng(17)
    vertices, triangles = random_mesh(rng, 200, 300)
    grid = core.BucketGrid(vertices + 50.0, triangles)
    for depth in range(grid.tree.depth + 1):
        cells = grid.cells(depth)
        edge = grid.cell_size * 2 ** (grid.tree.depth - depth)
        np.testing.assert_allclose(cells[:, 7] - cells[:, 0], edge, rtol=1e-9)
        nodes = grid.tree.level(depth)
        for cell, node in zip(cells, nodes):
            items = grid.leaf_order[grid.tree.item_start[node]:grid.tree.item_start[node] + grid.tree.item_count[node]]
            centroids = (vertices + 50.0)[triangles[items]].mean(axis=1)
            assert np.all(centroids >= cell[0] - 1e-9 * edge) and np.all(centroids <= cell[7] + 1e-9 * edge)


def test_moment_sums_of_several_point_sets_are_those_of_their_union():
    from closest_surface.kernels.frames import moment_sums

    rng = np.random.default_rng(4)
    counts = np.array([1, 5, 3])
    seg = np.cumsum(counts) - counts
    sets = [rng.normal(size=(counts.sum(), 3)) + 1e3 for _ in range(3)]
    reference, sums = moment_sums([[p[:, j].copy() for j in range(3)] for p in sets], seg, counts)
    for i, (start, count) in enumerate(zip(seg, counts)):
        union = np.concatenate([p[start:start + count] for p in sets])
        origin = sets[0][start]
        np.testing.assert_array_equal([r[i] for r in reference], origin)
        local = union - origin
        expected = list(local.sum(axis=0)) + [(local[:, a] * local[:, b]).sum() for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
        np.testing.assert_allclose([s[i] for s in sums], expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("k", [500, 20])  # the closed form, and LAPACK for few sets
def test_principal_frames_agree_with_eigh_and_survive_degenerate_sets(k):
    from closest_surface.kernels.frames import moment_sums, principal_frames

    rng = np.random.default_rng(3)
    n = 7
    points = rng.normal(size=(k, n, 3)) * rng.random((k, 1, 3)) * 10.0 ** rng.integers(-6, 4, (k, 1, 1))
    rotation = np.linalg.qr(rng.normal(size=(k, 3, 3)))[0]
    points = np.einsum("kij,knj->kni", rotation, points) + rng.normal(size=(k, 1, 3))
    points[0] = 2.0  # one point repeated
    points[1, :, 1:] = 0.0  # a line along x
    points[2, :, 2] = 0.0  # a plane
    points[3, :6] = np.vstack([np.eye(3), -np.eye(3)])  # isotropic: every frame is principal
    points[3, 6] = 0.0
    points[4] = points[3] + rng.normal(size=(n, 3)) * 1e-7  # nearly so: eigenvectors to few digits
    # Lines along y and z: one pair of rows of A - largest I spans its null space.
    points[5:7] = 0.0
    points[5, :, 1], points[6, :, 2] = rng.normal(size=n) + 3.0, rng.normal(size=n) - 1.0
    flat = points.reshape(-1, 3)
    mean, frames = principal_frames(moment_sums([[flat[:, j].copy() for j in range(3)]], np.arange(k) * n, np.full(k, n)), np.full(k, n))
    np.testing.assert_allclose(np.stack(mean, axis=1), points.mean(axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.einsum("kij,klj->kil", frames, frames), np.broadcast_to(np.eye(3), (k, 3, 3)), atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-13)
    centred = points - points.mean(axis=1, keepdims=True)
    cov = np.einsum("kni,knj->kij", centred, centred) / n
    values = np.linalg.eigh(cov)[0]
    variance = np.einsum("kai,kij,kaj->ka", frames, cov, frames)  # along x, y, z
    scale = values[:, 2:] + 1e-300
    np.testing.assert_allclose(variance[:, 0] / scale[:, 0], values[:, 2] / scale[:, 0], atol=1e-8)
    np.testing.assert_allclose(variance[:, 2] / scale[:, 0], values[:, 0] / scale[:, 0], atol=1e-8)
    np.testing.assert_allclose(np.abs(frames[1, 0]), [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.abs(frames[2, 2]), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(np.abs(frames[5, 0]), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.abs(frames[6, 0]), [0.0, 0.0, 1.0], atol=1e-12)


def test_build_tree_calls_split_for_every_node_and_stops_at_max_depth():
    from closest_surface.tree.build import build_tree

    calls = []

    def peel_one(values, seg, counts, depth, first):
        # Every node gives its first item to one child and the rest to the other: a
        # path as deep as there are items, unless max_depth stops it.
        assert first == 0  # one chunk a level
        calls.append(len(counts))
        splits = counts > 1
        labels = np.ones(int(counts[splits].sum()), dtype=np.int64)
        labels[np.cumsum(counts[splits]) - counts[splits]] = 0
        return labels, 2, splits

    steps = build_tree([np.arange(40.0)], peel_one, max_depth=6, expected_depth=6)
    fractions, (tree, order) = run_steps(steps)
    assert tree.depth == 6 and sum(calls) == tree.node_count
    # A fraction after every level that divided (depths 0 to 5), of the 7 expected.
    assert fractions == [k / 7 for k in range(1, 7)]
    assert sorted(order.tolist()) == list(range(40))
    leaves = np.flatnonzero(tree.child_count == 0)
    spans = sorted(zip(tree.item_start[leaves], tree.item_count[leaves]))
    assert spans == [(i, 1) for i in range(6)] + [(6, 34)]


# 9000 nodes of 8 groups: more (node, label) keys than 16 bits hold.
@pytest.mark.parametrize("n_groups, as_bool, nodes", [(2, False, 200), (2, True, 200), (3, False, 200), (8, False, 200),
                                                      (8, False, 9000)])
def test_grouping_within_nodes_is_a_stable_sort_by_node_then_label(n_groups, as_bool, nodes):
    from closest_surface.tree.build import _group_within_nodes

    rng = np.random.default_rng(n_groups)
    node_counts = rng.integers(2, 30, nodes)
    labels = rng.integers(0, n_groups, int(node_counts.sum()))
    starts = np.cumsum(node_counts) - node_counts
    for i in range(0, nodes, 10):  # nodes whose items all share one label
        labels[starts[i]:starts[i] + node_counts[i]] = i % n_groups
    # Those (and any the draw made so) are halved: first half 0, the rest 1.
    expected = labels.copy()
    for start, count in zip(starts, node_counts):
        if len(set(labels[start:start + count])) == 1:
            expected[start:start + count] = np.arange(count) >= count // 2
    node = np.repeat(np.arange(len(node_counts)), node_counts)
    perm, sizes = _group_within_nodes(labels.astype(bool) if as_bool else labels, n_groups, node_counts)
    assert np.array_equal(perm, np.lexsort((expected, node)))
    assert np.array_equal(sizes, [np.bincount(expected[node == i], minlength=n_groups) for i in range(len(node_counts))])


_FAULTS_SCRIPT = """
import resource
import numpy as np
import core_package
core_package.use_source_unless_installed()
import closest_surface as core
from meshes import sphere_mesh
v, t = sphere_mesh(32)  # about 4k triangles
tree = core.CovarianceTree(v, t)
points = np.random.default_rng(0).normal(size=(30000, 3))
tree.closest_points(points)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
tree.closest_points(points)
core.CovarianceTree(v, t)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
# glibc's thresholds held at their defaults: what the settling is there to move.
_FIXED_THRESHOLDS = "glibc.malloc.mmap_threshold=131072:glibc.malloc.trim_threshold=131072"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="counts glibc's page faults")
def test_searches_and_builds_reuse_heap_pages_instead_of_faulting_them_in():
    # A fresh interpreter: the pytest process's allocator has long been settled by
    # the arrays earlier tests freed. With the thresholds fixed at glibc's defaults
    # this search and build fault in some 175k pages; settled, a few dozen. (Skipping
    # the settling instead gave some 10k, but not in every interpreter: under numpy 2,
    # with 3 of 40 hash seeds, something else had settled the allocator before the
    # search, and the test failed now and then.)
    def faults(**env):
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")]), **env}
        run = subprocess.run([sys.executable, "-c", _FAULTS_SCRIPT], capture_output=True, text=True, check=True, env=env)
        return int(run.stdout.split()[-1])

    settled, fixed = faults(), faults(GLIBC_TUNABLES=_FIXED_THRESHOLDS)
    assert settled < 500 < 2000 < fixed, (settled, fixed)


@pytest.mark.parametrize("bits", [5, 10])
def test_morton_codes_interleave_the_cell_bits(bits):
    from closest_surface.kernels.morton import morton_codes

    rng = np.random.default_rng(bits)
    points = rng.random((500, 3)) * 7.0 - 2.0
    low, extent = points.min(axis=0), float(np.ptp(points, axis=0).max())
    cells = np.minimum((points - low) / extent * 2**bits, 2**bits - 1).astype(np.int64)
    expected = [sum(int(cell[axis] >> b & 1) << (3 * b + axis) for b in range(bits) for axis in range(3)) for cell in cells]
    assert morton_codes(list(points.T), list(low), extent, bits).tolist() == expected


def test_spread_bits_put_two_zero_bits_between_the_low_ten():
    # The table morton_codes reads is made at import: the function itself, against the rule.
    from closest_surface.kernels.morton import _spread_bits

    values = np.arange(1 << 12, dtype=np.uint64)  # bits above the tenth are dropped
    expected = [sum(int(v >> b & 1) << (3 * b) for b in range(10)) for v in values.tolist()]
    assert _spread_bits(values).tolist() == expected


def test_traversal_skips_empty_leaves():
    # No builder makes empty leaves, but the FlatTree format allows them: here the
    # root's first child is one, so it is every query's seed leaf and its only leaf
    # at depth 1. With the zero lower bound every node is visited.
    from closest_surface.tree.flat_tree import FlatTree
    from closest_surface.tree.items import PointItems
    from closest_surface.tree.nearest import nearest
    from closest_surface.tree.queries import QueryBlock, SearchedTree

    tree = FlatTree(
        first_child=np.array([1, -1, 3, -1, -1]),
        child_count=np.array([2, 0, 2, 0, 0]),
        item_start=np.array([0, 0, 0, 0, 2]),
        item_count=np.array([5, 0, 5, 2, 3]),
        level_start=np.array([0, 1, 3, 5]),
    )
    rng = np.random.default_rng(5)
    cloud = rng.normal(size=(5, 3))
    queries = rng.normal(size=(20, 3))
    searched = SearchedTree(tree, PointItems(cloud), np.arange(5), lambda px, py, pz, nodes, slack: np.zeros(len(nodes)),
                            extent=float(np.abs(cloud).max()))
    best_sq, best_id = nearest(searched, QueryBlock.of(searched, *queries.T.copy(), np.full(20, np.inf)))
    squared = ((queries[:, None] - cloud[None]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(best_id, squared.argmin(axis=1))
    np.testing.assert_allclose(best_sq, squared.min(axis=1), rtol=1e-15)
    # An empty leaf beside a full one at the same depth: the leaves of one level mix them.
    mixed = FlatTree(first_child=np.array([1, -1, -1]), child_count=np.array([2, 0, 0]),
                     item_start=np.array([0, 0, 0]), item_count=np.array([5, 0, 5]), level_start=np.array([0, 1, 3]))
    searched = SearchedTree(mixed, PointItems(cloud), np.arange(5), lambda px, py, pz, nodes, slack: np.zeros(len(nodes)),
                            extent=float(np.abs(cloud).max()))
    best_sq, best_id = nearest(searched, QueryBlock.of(searched, *queries.T.copy(), np.full(20, np.inf)))
    np.testing.assert_array_equal(best_id, squared.argmin(axis=1))


@pytest.mark.parametrize("slack", [0.0, 0.05])
def test_squared_box_distance_is_the_distance_to_each_box_less_the_slack(slack):
    # Against the point-to-box distance by hand: per axis the gap outside [low, high].
    from closest_surface.kernels.boxes import box_table, squared_box_distance

    rng = np.random.default_rng(41)
    low = rng.uniform(-2, 1, (300, 3))
    high = low + rng.uniform(0, 2, (300, 3)) * (rng.random((300, 1)) > 0.1)  # some flat boxes
    table = box_table(low, high)
    nodes = rng.integers(0, 300, 5000)
    points = rng.uniform(-4, 4, (5000, 3)).astype(np.float32)
    got = squared_box_distance(*points.T, table, nodes, slack)
    lo, hi = table[:3, nodes].T.astype(np.float64), table[3:, nodes].T.astype(np.float64)
    gaps = np.maximum(np.maximum(lo - points, points - hi) - slack, 0.0)
    np.testing.assert_allclose(got, (gaps ** 2).sum(axis=1), rtol=1e-5, atol=1e-6)
    assert got.dtype == np.float32 and got.shape == (5000,)


def test_outward_float32_bounds_enclose_their_float64_values():
    from closest_surface.kernels.boxes import outward_float32

    rng = np.random.default_rng(23)
    powers = 2.0 ** rng.integers(-149, 60, 5000)
    values = np.concatenate([
        rng.normal(size=20000) * 10.0 ** rng.integers(-45, 19, 20000),
        rng.normal(size=5000).astype(np.float32),  # exactly representable
        powers, np.nextafter(powers, 0), np.nextafter(powers, np.inf), -powers,
        [0.0, -0.0, 1e-46, -1e-46, 1e18, -1e18],
    ])
    low, high = outward_float32(values, values)
    assert low.dtype == high.dtype == np.float32
    assert np.all(low.astype(np.float64) < values) and np.all(high.astype(np.float64) > values)
    # At most a few float32 steps out.
    assert np.all(np.abs(high.astype(np.float64) - values) <= 4 * np.spacing(np.abs(values).astype(np.float32)) + 3e-45)
    assert np.all(np.abs(low.astype(np.float64) - values) <= 4 * np.spacing(np.abs(values).astype(np.float32)) + 3e-45)


def test_seed_side_descent_needs_a_binary_tree():
    # The descent takes the child it passed by as the other of two: an octree would lose subtrees.
    from closest_surface.tree.nearest import nearest
    from closest_surface.tree.queries import QueryBlock, SearchedTree

    vertices, triangles = sphere_mesh(12)
    octree = core.SphereOctree(vertices, triangles, min_count=2)
    assert octree.tree.depth > 0 and octree.tree.fanout != 2
    points = np.zeros(4)
    searched = SearchedTree(octree.tree, octree.items, octree.leaf_order, octree._lower_bound, 1.0,
                            seed_side=lambda *args: None)
    with pytest.raises(ValueError, match="seed_side needs a binary tree"):
        nearest(searched, QueryBlock.of(searched, points, points, points, points))


@pytest.mark.parametrize("count", [2, 3, 50, 5000])
def test_query_order_sorts_by_morton_code_keeping_ties_in_order(count):
    # 32 cells a side over the points' cube, codes interleaved x, y, z by hand; equal
    # codes (many points share a cell) keep their input order.
    rng = np.random.default_rng(count)
    points = np.round(rng.uniform(-1, 1, (count, 3)) * 8) / 8  # on a coarse lattice: ties
    low, extent = points.min(axis=0), float(np.ptp(points, axis=0).max())
    cells = np.minimum((points - low) / extent * 32, 31).astype(np.int64)
    codes = [sum(int(c[axis] >> b & 1) << (3 * b + axis) for b in range(5) for axis in range(3)) for c in cells]
    expected = sorted(range(count), key=lambda i: (codes[i], i))
    assert core.query_order(points).tolist() == expected


def test_query_order_is_a_permutation_in_compact_slices():
    points = np.random.default_rng(4).uniform(-3.0, 5.0, size=(20000, 3)) + [1e6, 0.0, -2e6]
    order = core.query_order(points)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(points)))

    def mean_step(p):
        return np.linalg.norm(np.diff(p, axis=0), axis=1).mean()

    # Along the curve each point is near the one before (in the given order, anywhere).
    assert mean_step(points[order]) < 0.15 * mean_step(points)
    assert len(core.query_order(np.empty((0, 3)))) == 0 and list(core.query_order([[1.0, 2.0, 3.0]])) == [0]
    with pytest.raises(ValueError, match="points must have shape"):
        core.query_order(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="points"):
        core.query_order([[0.0, np.nan, 0.0]])


def test_distance_statistics_std_and_bands_against_plain_python():
    rng = np.random.default_rng(12)
    distances = np.concatenate([rng.normal(scale=0.4, size=300), [np.inf, -np.inf]])
    summary = core.distance_statistics(distances, max_distance=1.0, bands=[0.1, 0.5, 2.0])
    kept = [d for d in distances.tolist() if abs(d) <= 1.0]
    mean = sum(kept) / len(kept)
    assert summary["std"] == pytest.approx((sum((d - mean) ** 2 for d in kept) / len(kept)) ** 0.5, rel=1e-12)
    for band, tolerance in zip(summary["bands"], (0.1, 0.5, 2.0)):
        count = sum(abs(d) <= tolerance for d in distances.tolist())
        assert band == {"tolerance": tolerance, "count": count, "fraction": count / len(distances)}
    with pytest.raises(ValueError, match="bands must be finite tolerances >= 0"):
        core.distance_statistics(distances, bands=[0.1, -1.0])
    assert "bands" not in core.distance_statistics(distances)


@pytest.mark.parametrize("radius", [0.0, 0.05, 0.3, 10.0])
def test_worst_spots_name_different_places_as_greedy_suppression_does(radius):
    rng = np.random.default_rng(4)
    points = rng.uniform(-1, 1, (400, 3))
    distances = rng.normal(size=400)
    distances[::37] = np.inf  # no match: never a spot
    distances[5] = distances[9] = 7.0  # a tie: the lower index first
    for count in (0, 1, 8, 500):
        spots = core.worst_spots(points, distances, count, radius)
        assert spots.tolist() == oracle_worst_spots(points, distances, count, radius)


def test_worst_spots_refuse_bad_input():
    with pytest.raises(ValueError, match="one value per point"):
        core.worst_spots(np.zeros((3, 3)), np.zeros(2), 1, 0.1)
    with pytest.raises(ValueError, match="count must be a whole number >= 0"):
        core.worst_spots(np.zeros((3, 3)), np.zeros(3), -1, 0.1)
    with pytest.raises(ValueError, match="radius must be a finite number >= 0"):
        core.worst_spots(np.zeros((3, 3)), np.zeros(3), 1, float("nan"))


def test_the_covariance_trees_bound_is_the_squared_distance_to_each_node_box():
    # Points just off each face of every node's box (along the box's own axes): the bound
    # the search prunes by is the squared gap, in float32.
    vertices, triangles = sphere_mesh(16)
    tree = core.CovarianceTree(vertices, triangles, leaf_size=4)
    for depth in range(tree.tree.depth + 1):
        rotation, low, high = tree._node_box_frames(depth)
        nodes = tree.tree.level(depth)
        for axis in range(3):
            for side, gap in ((high, 0.3), (low, -0.2)):
                box_point = (low + high) / 2
                box_point[:, axis] = side[:, axis] + gap
                point = np.einsum("kij,ki->kj", rotation, box_point)  # as node_boxes maps corners
                bound = tree._lower_bound(*(point[:, k].astype(np.float32) for k in range(3)), nodes, 0.0)
                np.testing.assert_allclose(bound, gap * gap, rtol=1e-4)


def test_linear_search_over_several_leaves_is_the_brute_force_answer():
    # Past 4096 triangles the exhaustive search holds them in several leaves under one root.
    from oracle import closest_on_mesh

    rng = np.random.default_rng(21)
    vertices = rng.normal(size=(3000, 3))
    triangles = rng.integers(0, 3000, (9000, 3))
    search = core.LinearSearch(vertices, triangles)
    tree = search.tree
    assert tree.level_start.tolist() == [0, 1, 4] and tree.child_count.tolist() == [3, 0, 0, 0]
    assert tree.first_child.tolist() == [1, -1, -1, -1] and tree.item_count.tolist() == [9000, 4096, 4096, 808]
    # The flat tree's format: every index array int64.
    assert {a.dtype for a in (tree.first_child, tree.child_count, tree.item_start, tree.item_count,
                              tree.level_start)} == {np.dtype(np.int64)}
    points = rng.normal(size=(150, 3)) * 1.5
    result = search.closest_points(points)
    _, distances, _ = closest_on_mesh(points, vertices, triangles)
    np.testing.assert_allclose(result.distances, distances, rtol=1e-12, atol=1e-12)
    # And the search for everything within reach runs over every leaf.
    from oracle import all_pairs

    pairs = search.within_distance(points, 0.1)
    distances, closest = all_pairs(points, vertices, triangles)
    near = distances <= 0.1
    for i in range(len(points)):
        found = slice(pairs.offsets[i], pairs.offsets[i + 1])
        assert sorted(pairs.indices[found]) == np.flatnonzero(near[i]).tolist()
        np.testing.assert_allclose(pairs.points[found], closest[i, pairs.indices[found]], atol=1e-12)
        np.testing.assert_allclose(pairs.distances[found], distances[i, pairs.indices[found]], rtol=1e-12, atol=1e-12)
    assert near[:, 8192:].any()  # the last leaf's triangles among them
    ordered = search.within_distance(points, 0.1, nearest_first=True)
    for i in range(len(points)):
        found = slice(ordered.offsets[i], ordered.offsets[i + 1])
        order = list(zip(ordered.distances[found].tolist(), ordered.indices[found].tolist()))
        assert order == sorted(order) and sorted(ordered.indices[found]) == np.flatnonzero(near[i]).tolist()


def test_building_in_steps_reports_rising_fractions_between_0_and_1():
    vertices, triangles = sphere_mesh(16)
    for cls in (core.CovarianceTree, core.SphereOctree, core.LinearSearch):
        steps = cls.build_in_steps(vertices, triangles)
        fractions = []
        while True:
            try:
                fractions.append(next(steps))
            except StopIteration as built:
                structure = built.value
                break
        assert fractions == sorted(fractions) and 0 < fractions[0] and fractions[-1] <= 1.0, (cls, fractions)
        assert isinstance(structure, cls)


def test_surface_samples_are_the_centroids_weighted_by_area_or_the_cloud_points():
    vertices, triangles = sphere_mesh(8)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    for cls in (core.CovarianceTree, core.BucketGrid):
        samples, weights = cls(vertices, triangles).surface_samples()
        order = np.lexsort(samples.T)
        expected = (a + b + c) / 3
        np.testing.assert_allclose(samples[order], expected[np.lexsort(expected.T)], atol=1e-12)
        areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        np.testing.assert_allclose(np.sort(weights), np.sort(areas), rtol=1e-12)
        cloud, ones = cls(vertices).surface_samples()
        np.testing.assert_array_equal(cloud, vertices)
        assert (ones == 1).all()


def test_the_spheres_of_sphere_structures_hold_their_triangles_smallest():
    from oracle import minimal_sphere_radius

    vertices, triangles = sphere_mesh(8)
    vertices = vertices + [3.0, -2.0, 5.0]  # away from the origin: world space is asked for
    corners = vertices[triangles]
    for cls in (core.SphereSearch, core.SphereOctree):
        centres, radii = cls(vertices, triangles).spheres()
        reach = np.linalg.norm(corners - centres[:, None], axis=2).max(axis=1)
        assert np.all(reach <= radii * (1 + 1e-12))
        np.testing.assert_allclose(radii, [minimal_sphere_radius(*t) for t in corners], rtol=1e-9)


@pytest.mark.parametrize("structure_cls", list(core.STRUCTURES.values()), ids=lambda cls: cls.__name__)
def test_every_structures_bound_is_a_float32_array_below_the_true_squared_distances(structure_cls):
    # The traversal's contract: one float32 squared lower bound per (query, node) pair.
    vertices, triangles = sphere_mesh(8)
    structure = structure_cls(vertices, triangles)
    rng = np.random.default_rng(4)
    nodes = rng.integers(0, structure.tree.node_count, 300)
    points = (rng.normal(size=(300, 3)) * 2.0).astype(np.float32)
    bound = structure._lower_bound(*(points[:, k] for k in range(3)), nodes, 0.0)
    assert bound.dtype == np.float32 and bound.shape == (300,)
    tree = structure.tree
    for p, node, b in zip(points.astype(np.float64), nodes, bound):
        items = structure.leaf_order[tree.item_start[node]:tree.item_start[node] + tree.item_count[node]]
        nearest = closest_on_mesh(p[None] + structure.origin, vertices, triangles[items])[1][0]
        assert b <= nearest ** 2 * (1 + 1e-5) + 1e-6


@pytest.mark.parametrize("size", [1, 7, 50, 1000])
def test_segment_chunks_cover_the_segments_in_greedy_runs_of_at_most_size(size):
    from closest_surface.tree.flat_tree import segment_chunks

    counts = np.random.default_rng(size).integers(0, 30, 200)
    counts[17] = 3 * size + 5  # one segment larger than a chunk on its own
    chunks = segment_chunks(counts, size)
    assert [first for first, _ in chunks] == [0] + [last for _, last in chunks[:-1]] and chunks[-1][1] == len(counts)
    for first, last in chunks:
        total = counts[first:last].sum()
        assert last > first and (total <= size or last == first + 1)
        assert last == len(counts) or total + counts[last] > size  # greedy: the next one would not fit
    assert segment_chunks(counts[:0], size) == []


def test_the_normals_filter_keeps_the_facing_triangles_only():
    rng = np.random.default_rng(31)
    vertices, triangles = sphere_mesh(8)
    triangles = np.vstack([triangles, [[0, 0, 1]]])  # and a degenerate one, which faces every way
    points = rng.normal(size=(60, 3)) * 1.3
    normals = rng.normal(size=(60, 3))
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    faces = np.cross(b - a, c - a)
    for cls in (core.CovarianceTree, core.LinearSearch):
        result = cls(vertices, triangles).closest_points(points, normals=normals)
        for i in range(len(points)):
            keep = (faces @ normals[i] > 0) | (np.linalg.norm(faces, axis=1) == 0)
            _, expected, _ = closest_on_mesh(points[i:i + 1], vertices, triangles[keep])
            assert result.distances[i] == pytest.approx(expected[0], rel=1e-12, abs=1e-12)
            assert keep[result.indices[i]]


def test_centroids_a_rounding_outside_a_subnormal_box_get_the_edge_cells():
    # Three corners 1e-308 apart at x = y = 48 (the mesh's centre at 0, so the local
    # coordinates keep them): their centroid rounds to 48 - 7e-15, some 1e293 cells
    # outside the cube the cells span. Unclipped, the cell index converted to
    # INT_MIN and numpy's take(mode="wrap") looped for hours; in a child process, so a
    # hang fails the test instead of stopping the run.
    x = 47.99954109406666
    script = f"""
import sys; sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})
import core_package; core_package.use_source_unless_installed()
import numpy as np, closest_surface as core
vertices = np.array([[-{x!r}, -{x!r}, 0], [{x!r}, {x!r}, 0], [{x!r}, {x!r}, 1.1125369292536007e-308], [{x!r}, {x!r}, 0]])
for structure_cls in core.STRUCTURES.values():
    print(float(structure_cls(vertices, [[1, 2, 3]]).closest_points([{x!r}, {x!r}, 1.0]).distances))
codes = core.kernels.morton.morton_codes([np.array([-1e300, 0.5, 1e300, np.inf])] * 3, np.zeros(3), 1.0)
print(codes.tolist())
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    lines = run.stdout.splitlines()
    assert lines[:5] == ["1.0"] * 5
    middle = int(core.kernels.morton.morton_codes([np.array([0.5])] * 3, np.zeros(3), 1.0)[0])
    assert lines[5] == str([0, middle, 2**30 - 1, 2**30 - 1])  # outside: the first and the last cells
