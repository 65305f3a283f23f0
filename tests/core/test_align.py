"""ICP against the exact surface: recovery of known transforms, partial scans, validation."""

import numpy as np
import pytest

import closest_surface as core
from closest_surface.measures.align import POOR_FIT, _rodrigues
from meshes import sphere_mesh


@pytest.fixture(scope="module")
def suzanne():
    """Suzanne subdivided twice, as Blender makes it (tools/make_test_data.py)."""
    from pathlib import Path

    data = np.load(Path(__file__).with_name("data") / "suzanne_level2.npz")
    vertices, triangles = data["vertices"].astype(np.float64), data["triangles"].astype(np.int64)
    return vertices, triangles, core.CovarianceTree(vertices, triangles)


def rigid(rng, degrees, shift, axis=None):
    if axis is None:
        axis = rng.normal(size=3)
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    m = np.eye(4)
    m[:3, :3] = _rodrigues(axis * np.radians(degrees))
    direction = rng.normal(size=3)
    m[:3, 3] = shift * direction / np.linalg.norm(direction)
    return m


def apply(m, points):
    return points @ m[:3, :3].T + m[:3, 3]


def relative_error(found, truth):
    return np.abs(found - truth).max() / max(np.abs(truth).max(), 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("method", ["point_to_plane", "point_to_point"])
def test_recovers_a_random_rigid_transform(suzanne, method, seed):
    vertices, _, tree = suzanne
    rng = np.random.default_rng(seed)
    size = np.ptp(vertices, axis=0).max()
    truth = rigid(rng, rng.uniform(5, 30), rng.uniform(0.05, 0.2) * size)
    source = apply(np.linalg.inv(truth), vertices[::2])
    result = core.align(source, tree, method=method, max_iterations=300)
    assert result.converged and not result.warnings
    assert relative_error(result.transform, truth) < 1e-6
    assert result.rms_after < 1e-6 * size < result.rms_before
    assert result.inlier_fraction == 1.0
    assert np.linalg.det(result.transform[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize("degrees", [90, 150, 180])
def test_principal_axes_start_recovers_large_rotations(suzanne, degrees):
    vertices, _, tree = suzanne
    rng = np.random.default_rng(degrees)
    truth = rigid(rng, degrees, 0.15 * np.ptp(vertices, axis=0).max(), axis=[0.3, 1.0, 0.2])
    source = apply(np.linalg.inv(truth), vertices[::2])
    result = core.align(source, tree, principal_axes=True)
    assert relative_error(result.transform, truth) < 1e-6


def test_point_to_plane_needs_fewer_iterations(suzanne):
    vertices, _, tree = suzanne
    rng = np.random.default_rng(5)
    truth = rigid(rng, 20, 0.1 * np.ptp(vertices, axis=0).max())
    source = apply(np.linalg.inv(truth), vertices[::2])
    plane = core.align(source, tree, method="point_to_plane", max_iterations=500)
    point = core.align(source, tree, method="point_to_point", max_iterations=500)
    assert plane.converged and point.converged
    assert plane.iterations < point.iterations / 2


def partial_scan(vertices, rng, noise):
    """60% of the surface (a slab cut away), 5% outliers, Gaussian noise."""
    size = np.ptp(vertices, axis=0).max()
    keep = vertices[:, 0] < np.quantile(vertices[:, 0], 0.6)
    scan = vertices[keep] + rng.normal(scale=noise * size, size=(keep.sum(), 3))
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    outliers = low + rng.random((int(0.05 * len(scan)), 3)) * (high - low) * 1.5
    return np.vstack([scan, outliers]), keep.sum()


def test_partial_scan_aligns_with_trimming_and_warns_without(suzanne):
    vertices, _, tree = suzanne
    rng = np.random.default_rng(11)
    size = np.ptp(vertices, axis=0).max()
    noise = 0.002
    scan, inliers = partial_scan(vertices, rng, noise)
    truth = rigid(rng, 15, 0.1 * size)
    source = apply(np.linalg.inv(truth), scan)
    trimmed = core.align(source, tree, overlap=0.9)
    # Within the noise: the scan's true points land within a few noise levels of where they belong.
    error = np.linalg.norm(apply(trimmed.transform, source[:inliers]) - apply(truth, source[:inliers]), axis=1)
    assert error.max() < 3 * noise * size
    assert trimmed.inlier_fraction == pytest.approx(0.9, abs=0.01)
    assert not trimmed.warnings
    plain = core.align(source, tree)
    plain_error = np.linalg.norm(apply(plain.transform, source[:inliers]) - apply(truth, source[:inliers]), axis=1)
    assert plain_error.max() > error.max()
    assert any("heavy-tailed" in w for w in plain.warnings)


def test_max_iterations_reached_is_reported(suzanne):
    vertices, _, tree = suzanne
    rng = np.random.default_rng(6)
    source = apply(np.linalg.inv(rigid(rng, 25, 0.2)), vertices[::4])
    result = core.align(source, tree, method="point_to_point", max_iterations=3)
    assert not result.converged and result.iterations == 3
    assert any("did not converge in 3 iterations" in w for w in result.warnings)


def test_uniform_scale_is_recovered_and_never_a_reflection(suzanne):
    vertices, _, tree = suzanne
    rng = np.random.default_rng(8)
    truth = rigid(rng, 10, 0.1)
    truth[:3, :3] *= 1.3
    source = apply(np.linalg.inv(truth), vertices[::2])
    result = core.align(source, tree, method="point_to_point", scale=True, max_iterations=500)
    assert relative_error(result.transform, truth) < 1e-6
    mirrored = vertices[::2] * [-1.0, 1.0, 1.0]
    flipped = core.align(mirrored, tree, method="point_to_point", max_iterations=50)
    assert np.linalg.det(flipped.transform[:3, :3]) > 0


def test_point_cloud_target_with_point_to_point():
    vertices, triangles = sphere_mesh(12)
    stretched = vertices * [2.0, 1.0, 0.5]
    cloud = core.CovarianceTree(stretched)
    rng = np.random.default_rng(9)
    truth = rigid(rng, 12, 0.2)
    result = core.align(apply(np.linalg.inv(truth), stretched), cloud, method="point_to_point", max_iterations=300)
    assert relative_error(result.transform, truth) < 1e-6


@pytest.mark.parametrize(
    "options, error, message",
    [
        ({"method": "point_to_line"}, ValueError, "method must be one of"),
        ({"scale": True}, ValueError, "scale=True needs method='point_to_point'"),
        ({"overlap": 0.0}, ValueError, r"overlap must be in \(0, 1\]"),
        ({"max_distance": -1.0}, ValueError, "max_distance must be > 0"),
        ({"max_iterations": 0}, ValueError, "max_iterations must be a whole number >= 1"),
        ({"initial": np.eye(3)}, ValueError, r"initial must be a finite \(4, 4\) transform"),
        ({"max_distance": 1e-9}, ValueError, "fewer than 3 point pairs within max_distance"),
        ({"tolerance": -1e-3}, ValueError, r"tolerance must be >= 0; got -0.001"),
    ],
)
def test_bad_options(suzanne, options, error, message):
    vertices, _, tree = suzanne
    with pytest.raises(error, match=message):
        core.align(vertices[::10] + 0.5, tree, **options)


def test_bad_structure_and_cloud_with_plane():
    with pytest.raises(TypeError, match="structure must be a core search structure"):
        core.align(np.zeros((5, 3)), object())
    with pytest.raises(ValueError, match="point_to_plane needs a mesh"):
        core.align(np.zeros((5, 3)), core.LinearSearch(np.eye(3)))


def test_cycling_between_two_fits_stops_and_returns_the_better(suzanne, monkeypatch):
    # A step that alternates between two transforms forever: the RMS change never falls
    # below the tolerance, so only the stall rule ends it, with the better fit.
    import importlib
    from itertools import cycle

    align_module = importlib.import_module("closest_surface.measures.align")
    vertices, _, tree = suzanne
    signs = cycle([1.0, -1.0])

    def alternating_step(p, q, normals):
        step = np.eye(4)
        step[0, 3] = 1e-3 * next(signs)
        return step

    monkeypatch.setattr(align_module, "_point_to_plane", alternating_step)
    result = core.align(vertices[::4], tree, max_iterations=100)
    assert result.converged and result.iterations == align_module.STALL_ITERATIONS + 1
    np.testing.assert_array_equal(result.transform, np.eye(4))
    assert result.rms_after < 1e-12


def test_a_scale_fit_that_shrinks_the_source_to_a_point_is_reported_not_converged(suzanne):
    # Far from the target, every point's closest point lies on one patch: with a free
    # scale the least-squares step shrinks the source onto it, an RMS of 0 that fits nothing.
    vertices, _, tree = suzanne
    size = np.ptp(vertices, axis=0).max()
    result = core.align(vertices[::4] + 100 * size, tree, method="point_to_point", scale=True)
    assert not result.converged
    # The scale of a similarity transform, as the length its matrix gives a unit vector.
    scale = np.linalg.norm(result.transform[:3, 0])
    assert result.warnings[0].startswith(f"the fit shrank the source to a point (scale {scale:.3g}): ")
    assert np.all(np.isfinite(result.transform))


def test_principal_axes_never_start_from_a_start_that_shrank_the_source(suzanne, monkeypatch):
    import importlib

    align_module = importlib.import_module("closest_surface.measures.align")
    vertices, _, tree = suzanne
    rng = np.random.default_rng(11)
    truth = rigid(rng, 20, 0.1)
    truth[:3, :3] *= 1.2
    source = apply(np.linalg.inv(truth), vertices[::2])
    # The first candidate start puts every point on one spot of the surface (RMS 0).
    collapsed = np.zeros((4, 4))
    collapsed[:3, 3], collapsed[3, 3] = vertices[0], 1.0
    monkeypatch.setattr(align_module, "_principal_axes_starts", lambda points, structure: [collapsed, np.eye(4)])
    result = core.align(source, tree, method="point_to_point", scale=True, principal_axes=True, max_iterations=500)
    assert result.converged
    assert relative_error(result.transform, truth) < 1e-6


def test_coincident_source_points_are_refused(suzanne):
    _, _, tree = suzanne
    with pytest.raises(ValueError, match="source_points all coincide: a fit needs points spread over the shape"):
        core.align(np.tile([0.1, 0.2, 0.3], (20, 1)), tree)


def chiral(vertices):
    """Suzanne twisted about z and sheared: no mirror of it is a turn of it."""
    a = 0.8 * vertices[:, 2]
    c, s = np.cos(a), np.sin(a)
    x, y, z = vertices.T
    return np.column_stack([c * x - s * y + 0.3 * y * z, s * x + c * y, z + 0.2 * x ** 2])


@pytest.mark.parametrize("method", ["point_to_plane", "point_to_point"])
@pytest.mark.parametrize("coarse", [False, True])
def test_a_mirrored_chiral_shape_gets_a_proper_rotation_and_is_called_poor(suzanne, coarse, method):
    vertices, triangles, _ = suzanne
    shape = chiral(vertices)
    tree = core.CovarianceTree(shape, triangles)
    result = core.align(shape * [-1.0, 1.0, 1.0], tree, method=method, principal_axes=coarse)
    assert np.linalg.det(result.transform[:3, :3]) == pytest.approx(1.0, abs=1e-9)
    assert result.poor and result.relative_rms > POOR_FIT
    assert any(warning.startswith("the fit is poor") for warning in result.warnings)  # after "did not converge", if so


def test_rms_before_is_where_the_source_starts_even_with_a_coarse_start(suzanne):
    from oracle import closest_on_mesh

    vertices, triangles, tree = suzanne
    turned = apply(rigid(np.random.default_rng(4), 170, 0.3), vertices[::16])
    result = core.align(turned, tree, principal_axes=True)
    before = np.sqrt(np.mean(closest_on_mesh(turned, vertices, triangles)[1] ** 2))
    assert result.rms_before == pytest.approx(before, rel=1e-9)
    assert result.rms_after < 1e-9 and not result.poor


def test_a_rotation_vector_of_zero_turns_nothing():
    assert _rodrigues(np.zeros(3)).tolist() == np.eye(3).tolist()
    np.testing.assert_allclose(_rodrigues(np.array([0.0, 0.0, 1e-20])), np.eye(3), rtol=0, atol=1e-19)


@pytest.mark.parametrize("factor", [1e-9, 0.5, 1.0, 3.0])
def test_the_scale_read_from_a_similarity_transform_is_its_factor(factor):
    # What the shrink test and its warning read from a fitted transform.
    from closest_surface.measures.align import _scale_of

    transform = rigid(np.random.default_rng(8), 70, 2.0)
    transform[:3, :3] *= factor
    assert _scale_of(transform) == pytest.approx(factor, rel=1e-12)


def test_rms_before_is_where_the_initial_transform_puts_the_source_within_max_distance(suzanne):
    from oracle import closest_on_mesh

    vertices, triangles, tree = suzanne
    initial = rigid(np.random.default_rng(5), 150, 0.4)
    source = apply(np.linalg.inv(initial), vertices[::15] + np.random.default_rng(6).normal(scale=0.05, size=(1, 3)))
    result = core.align(source, tree, principal_axes=True, initial=initial, max_distance=0.1)
    distances = closest_on_mesh(apply(initial, source), vertices, triangles)[1]
    kept = distances[distances <= 0.1]
    assert 3 <= len(kept) < len(distances)  # some pairs lie beyond max_distance
    assert result.rms_before == pytest.approx(np.sqrt(np.mean(kept ** 2)), rel=1e-9)


def test_a_wrong_local_minimum_is_called_poor_and_a_noisy_right_fit_is_not(suzanne):
    vertices, triangles, tree = suzanne
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    wrong = core.align(apply(rigid(np.random.default_rng(0), np.degrees(3.0), 0.2, axis=[0.3, 1, 0.2]), vertices), tree)
    assert wrong.poor and wrong.warnings[0].startswith("the fit is poor")
    noisy = vertices + np.random.default_rng(1).normal(scale=0.004 * size, size=vertices.shape)
    right = core.align(apply(rigid(np.random.default_rng(2), 10, 0.05), noisy), tree)
    assert not right.poor and right.relative_rms < POOR_FIT


def test_a_nearly_symmetric_shape_is_warned_about():
    vertices, triangles = sphere_mesh(3)
    tree = core.CovarianceTree(vertices, triangles)
    result = core.align(apply(rigid(np.random.default_rng(3), 20, 0.05), vertices), tree)
    assert not result.poor
    assert any("nearly symmetric" in w for w in result.warnings)
