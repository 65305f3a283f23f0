"""Bad input raises a clear TypeError or ValueError that says what to fix."""

import numpy as np
import pytest

import closest_surface as core
from meshes import STRUCTURES

TRIANGLE = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))


@pytest.fixture(params=STRUCTURES, ids=lambda c: c.__name__)
def structure_cls(request):
    return request.param


@pytest.mark.parametrize(
    "vertices, triangles, error, message",
    [
        (np.zeros((3, 2)), None, ValueError, r"vertices must have shape \(n, 3\).*got shape \(3, 2\)"),
        (np.zeros((0, 3)), None, ValueError, "vertices is empty"),
        ([["a", "b", "c"]], None, TypeError, "vertices must hold real numbers"),
        ([[0, 0], [1, 2, 3]], None, TypeError, "vertices must be a numeric array"),
        (np.array([[0, 0, 0], [np.nan, 1, 2], [np.inf, 0, 0]]), None, ValueError, r"vertices row 1 .* finite.*2 such row"),
        (np.eye(3) * 1e19, None, ValueError, r"vertices row 0 .* beyond \+-1e\+18 are not supported"),
        (np.eye(3), np.array([[0, 1, 3]]), ValueError, r"triangles row 0 \[0, 1, 3\] indexes a vertex outside 0..2"),
        (np.eye(3), np.array([[0, 1, -1]]), ValueError, "triangles row 0"),
        (np.eye(3), np.array([[0, 1]]), ValueError, r"triangles must have shape \(m, 3\)"),
        (np.eye(3), np.zeros((0, 3), dtype=int), ValueError, "triangles is empty"),
        (np.eye(3), np.array([[0.0, 1.5, 2.0]]), TypeError, "whole-number vertex indices"),
        (np.eye(3), np.array([["0", "1", "2"]]), TypeError, "triangles must be an integer array"),
    ],
)
def test_bad_build_input(structure_cls, vertices, triangles, error, message):
    with pytest.raises(error, match=message):
        structure_cls(vertices, triangles)


@pytest.mark.parametrize(
    "points, max_distance, error, message",
    [
        (np.zeros((2, 4)), None, ValueError, r"points must have shape \(\.\.\., 3\).*got shape \(2, 4\)"),
        ([[0, 0, np.nan]], None, ValueError, r"points row 0 .* finite"),
        ([[0, 0, 0], [1, 1, np.inf]], None, ValueError, r"points row 1"),
        ([[0, 0, 0], [1, 1, 1], [-np.inf, 0, 0]], None, ValueError, r"points row 2 .* finite"),
        ([[0, 0, 0], [3e18, 0, 0]], None, ValueError, r"points row 1 .* beyond \+-1e\+18"),
        ([[0, 0, 0], [0, -2e18, 0]], None, ValueError, r"points row 1 .* beyond \+-1e\+18"),
        ([[True, False, True]], None, TypeError, "points must hold real numbers"),
        ([[0, 0, 0]], -1.0, ValueError, r"max_distance must be >= 0.*entry 0 is -1.0"),
        ([[0, 0, 0], [1, 1, 1]], [1.0, np.nan], ValueError, "entry 1 is nan"),
        ([[0, 0, 0], [1, 1, 1]], [1.0, 2.0, 3.0], ValueError, r"max_distance must be a scalar or have shape \(2,\)"),
        ([[0, 0, 0]], "far", TypeError, "max_distance must hold real numbers"),
    ],
)
def test_bad_query_input(structure_cls, points, max_distance, error, message):
    structure = structure_cls(*TRIANGLE)
    with pytest.raises(error, match=message):
        structure.closest_points(points, max_distance=max_distance)


def test_a_single_point_is_accepted(structure_cls):
    result = structure_cls(*TRIANGLE).closest_points([0.2, 0.2, 1.0])
    assert result.distances.shape == () and float(result.distances) == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize(
    "cls, options, message",
    [
        (core.CovarianceTree, {"leaf_size": 0}, "leaf_size must be a whole number >= 1"),
        (core.CovarianceTree, {"leaf_size": 2.5}, "leaf_size must be a whole number"),
        (core.CovarianceTree, {"exact_box_items": -1}, "exact_box_items must be a whole number >= 0"),
        (core.CovarianceTree, {"exact_box_items": True}, "exact_box_items must be a whole number >= 0"),
        (core.CovarianceTree, {"min_diagonal": -1}, "min_diagonal must be a number >= 0"),
        (core.SphereOctree, {"min_count": True}, "min_count must be a whole number"),
        (core.BucketGrid, {"bucket_size": 0}, "bucket_size must be a number > 0"),
        (core.BucketGrid, {"resolution": 5000}, "resolution must be a whole number from 1 to 1024"),
    ],
)
def test_bad_options(cls, options, message):
    with pytest.raises(ValueError, match=message):
        cls(*TRIANGLE, **options)


def test_unknown_option_is_named(structure_cls):
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['leafsize'\]"):
        structure_cls(*TRIANGLE, leafsize=4)


def test_normals_are_validated(structure_cls):
    with pytest.raises(TypeError, match="a point cloud has none"):
        structure_cls(np.eye(3)).closest_points(np.zeros((1, 3)), normals=np.ones((1, 3)))
    with pytest.raises(ValueError, match=r"normals must have the points' shape \(2, 3\); got \(1, 3\)"):
        structure_cls(*TRIANGLE).closest_points(np.zeros((2, 3)), normals=np.ones((1, 3)))
    with pytest.raises(ValueError, match="normals row 0"):
        structure_cls(*TRIANGLE).closest_points(np.zeros((1, 3)), normals=[[np.nan, 0, 0]])


@pytest.mark.parametrize("which", ["samples_a", "samples_b"])
@pytest.mark.parametrize("bad, message", [(np.zeros((0, 3)), "is empty"), (np.zeros((2, 2)), r"must have shape \(n, 3\)"),
                                          ([[0.0, np.nan, 0.0]], "finite")])
def test_hausdorff_names_the_samples_it_refuses(which, bad, message):
    mesh = core.CovarianceTree(*TRIANGLE)
    good = np.array([[0.2, 0.2, 0.1]])
    given = {"samples_a": good, "samples_b": good, which: bad}
    with pytest.raises(ValueError, match=f"^{which} {message}|^{which} row 0"):
        core.hausdorff(mesh, mesh, **given)
    with pytest.raises(ValueError, match=f"^{which} {message}|^{which} row 0"):
        core.HausdorffResult.from_distances(given["samples_a"], [0.0] * len(given["samples_a"]),
                                            given["samples_b"], [0.0] * len(given["samples_b"]))


@pytest.mark.parametrize("given", [TRIANGLE[0], "mesh", None], ids=["an array", "a string", "None"])
def test_hausdorff_samples_needs_a_mesh_structure(given):
    with pytest.raises(TypeError, match="hausdorff_samples needs a mesh search structure"):
        core.hausdorff_samples(given)
    with pytest.raises(TypeError, match="hausdorff_samples needs a mesh search structure"):
        core.hausdorff_samples(core.CovarianceTree(TRIANGLE[0]))
