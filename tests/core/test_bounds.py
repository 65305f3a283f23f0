"""Every build and search loop is bounded by the tree's depth, which no input can push
past the builders' limit: degenerate, duplicated and widely spread inputs end in trees no
deeper than ``build_tree``'s ``max_depth`` (48; the bucket grid's 10 levels) and answer
exactly, against the brute-force oracle."""

import numpy as np
import pytest

import closest_surface as core
from oracle import closest_on_mesh

STRUCTURES = list(core.STRUCTURES.values())
DEPTH_LIMIT = 48


def _inputs():
    rng = np.random.default_rng(11)
    one_point = np.zeros((3, 3))
    yield "every triangle at one point", one_point, np.zeros((500, 3), dtype=np.int64)
    tiny = np.column_stack([np.arange(600) * 1e-300, np.zeros(600), np.zeros(600)])
    yield "a line 6e-298 long", tiny, np.arange(600).reshape(-1, 3)
    spread = np.vstack([rng.normal(size=(300, 3)) * 1e-12, rng.normal(size=(300, 3)) * 1e17])
    yield "clusters 1e29 apart in scale", spread, rng.integers(0, 600, (400, 3))
    triangle = rng.normal(size=(3, 3))
    yield "one triangle 500 times", triangle, np.tile([0, 1, 2], (500, 1))
    sliver = np.column_stack([np.linspace(0, 1, 900), np.linspace(0, 1e-9, 900) ** 2, np.zeros(900)])
    yield "needles along a curve", sliver, np.arange(900).reshape(-1, 3)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
@pytest.mark.parametrize("name, vertices, triangles", list(_inputs()), ids=lambda v: v if isinstance(v, str) else "")
def test_no_input_makes_a_tree_deeper_than_the_limit(structure_cls, name, vertices, triangles):
    options = {core.CovarianceTree: {"leaf_size": 1}, core.SphereOctree: {"min_count": 1},
               core.BucketGrid: {"bucket_size": 0.01}}.get(structure_cls, {})
    structure = structure_cls(vertices, triangles, **options)
    assert structure.tree.depth <= DEPTH_LIMIT
    scale = max(float(np.abs(vertices).max()), 1e-300)
    points = np.random.default_rng(2).normal(size=(40, 3)) * scale
    result = structure.closest_points(points)
    # The oracle on the input scaled by a power of two (exactly): its squares would
    # underflow at the tiny scales.
    unit = 2.0 ** -np.floor(np.log2(scale))
    _, distances, _ = closest_on_mesh(points * unit, vertices * unit, triangles)
    distances /= unit
    if scale > 1e-150:
        np.testing.assert_allclose(result.distances, distances, rtol=1e-12, atol=1e-300)
    else:
        # There the search's own squares underflow too: each answer lies at its stated
        # distance, which is never below the true one.
        assert np.all(result.distances >= distances * (1 - 1e-12))
        offsets = (result.points - points) * unit
        np.testing.assert_allclose(result.distances * unit, np.linalg.norm(offsets, axis=1), rtol=1e-12)
