"""Dask arrays of points in, dask arrays out: on dask's local scheduler and on a
``LocalCluster`` of two worker processes, the answers equal the in-process ones bit for
bit, and the structure goes to the workers once per call, not with every block."""

import os
import pickle
from pathlib import Path

import dask
import dask.array as da
import numpy as np
import pytest
from distributed import Client, LocalCluster

import closest_surface as core
from meshes import sphere_mesh

SETUP = Path(__file__).resolve().parents[1] / "dask_worker_setup.py"


@pytest.fixture(scope="module")
def client():
    # distributed sets MALLOC_TRIM_THRESHOLD_, PYTHONHASHSEED and thread counts in this
    # process's environment for its workers, which the processes later tests start
    # would inherit: put it back as it was.
    environment = dict(os.environ)
    try:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                          preload=[str(SETUP)]) as cluster, Client(cluster) as client:
            yield client
    finally:
        os.environ.clear()
        os.environ.update(environment)


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(7)
    vertices, triangles = sphere_mesh(40)
    points = np.vstack([rng.normal(size=(3000, 3)), vertices[:50], rng.normal(size=(50, 3)) * 1e-9])
    return core.CovarianceTree(vertices, triangles), core.CovarianceTree(vertices), points


def equal(found, expected):
    for name in ("points", "distances", "indices", "barycentric"):
        a, b = getattr(found, name), getattr(expected, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert isinstance(a, np.ndarray) and np.array_equal(a, b, equal_nan=True), name


def every_query(mesh, cloud, points, lazy):
    """(computed dask answers, in-process answers) of every query the dask arrays take."""
    limits = np.linspace(0.0, 0.4, len(points))
    lazy_limits = da.from_array(limits, chunks=500)
    asked = {
        "closest": (lambda s, p, m: s.closest_points(p, max_distance=m), mesh),
        "cloud": (lambda s, p, m: s.closest_points(p, max_distance=m), cloud),
        "pseudonormal": (lambda s, p, m: s.signed_distances(p, max_distance=m), mesh),
        "winding_number": (lambda s, p, m: s.signed_distances(p, "winding_number", max_distance=m), mesh),
        "k": (lambda s, p, m: s.k_closest(p, 4, max_distance=m), mesh),
        "k_cloud": (lambda s, p, m: s.k_closest(p, 16), cloud),
        "counts": (lambda s, p, m: s.count_within(p, m), mesh),
        "winding": (lambda s, p, m: s.winding_numbers(p, 1e-2), mesh),
        "contains": (lambda s, p, m: s.contains(p), mesh),
    }
    found = {name: query(structure, lazy, lazy_limits) for name, (query, structure) in asked.items()}
    expected = {name: query(structure, points, limits) for name, (query, structure) in asked.items()}
    computed, = dask.compute(found)
    return computed, expected


def check(computed, expected):
    for name, value in expected.items():
        if isinstance(value, core.ClosestPoints):
            equal(computed[name], value)
        else:
            assert isinstance(computed[name], np.ndarray) and computed[name].dtype == value.dtype, name
            np.testing.assert_array_equal(computed[name], value)


def test_every_query_on_the_local_scheduler_equals_the_in_process_one(case):
    mesh, cloud, points = case
    check(*every_query(mesh, cloud, points, da.from_array(points, chunks=(700, 3))))


def test_every_query_on_two_worker_processes_equals_the_in_process_one(case, client):
    mesh, cloud, points = case
    pids = client.run(os.getpid)
    assert len(pids) == 2 and len(set(pids.values())) == 2 and os.getpid() not in pids.values()  # two processes
    lazy = da.from_array(points, chunks=(500, 3))
    computed, expected = every_query(mesh, cloud, points, lazy)
    check(computed, expected)
    # Shapes (..., 3) with chunks along every leading axis.
    grid = points[:3000].reshape(30, 100, 3)
    answer = mesh.closest_points(da.from_array(grid, chunks=(7, 40, 3)))
    equal(core.ClosestPoints(*dask.compute(answer.points, answer.distances, answer.indices, answer.barycentric)),
          mesh.closest_points(grid))


def test_the_structure_goes_to_each_worker_once_per_call_not_with_the_blocks(client, monkeypatch):
    rng = np.random.default_rng(8)
    structure = core.CovarianceTree(*sphere_mesh(100))  # 39k triangles
    points = da.from_array(rng.normal(size=(20000, 3)), chunks=(1000, 3))
    scattered = []
    original = Client.scatter

    def scatter(self, data, *args, **kwargs):
        scattered.append((data, kwargs.get("broadcast")))
        return original(self, data, *args, **kwargs)

    monkeypatch.setattr(Client, "scatter", scatter)
    result = structure.closest_points(points)
    assert scattered == [(structure, True)]
    # The graph of 20 blocks names the scattered structure; it does not hold it.
    graph = pickle.dumps(dict(result.distances.__dask_graph__()))
    assert len(graph) < len(pickle.dumps(structure)) / 20
    np.testing.assert_array_equal(result.distances.compute(), structure.closest_points(points.compute()).distances)


def test_dask_inputs_are_checked():
    structure = core.CovarianceTree(*sphere_mesh(6))
    with pytest.raises(ValueError, match=r"points must have shape \(\.\.\., 3\)"):
        structure.closest_points(da.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"max_distance must be one value per point, shape \(10,\)"):
        structure.closest_points(da.zeros((10, 3)), max_distance=np.ones(4))
    with pytest.raises(TypeError, match="count_within gives their counts"):
        structure.within_distance(da.zeros((10, 3)), 0.5)
    # Options are refused when the query is made, as for numpy points.
    with pytest.raises(ValueError, match="method must be one of"):
        structure.signed_distances(da.zeros((10, 3)), method="sideways")
    with pytest.raises(ValueError, match="tolerance must be a number >= 0"):
        structure.winding_numbers(da.zeros((10, 3)), -1.0)
    with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
        structure.closest_points(da.zeros((10, 3)), workers=0)
    with pytest.raises(ValueError, match="parallel must be 'threads' or 'processes'"):
        structure.closest_points(da.zeros((10, 3)), parallel="gpu")
    with pytest.raises(ValueError, match="k must be a whole number >= 1"):
        structure.k_closest(da.zeros((10, 3)), 0)
    cloud = core.CovarianceTree(np.eye(3))
    with pytest.raises(TypeError, match="a point cloud has no inside"):
        cloud.signed_distances(da.zeros((10, 3)))
    with pytest.raises(TypeError, match="winding numbers need a mesh"):
        cloud.winding_numbers(da.zeros((10, 3)))
    with pytest.raises(TypeError, match="a point cloud has none"):
        cloud.closest_points(da.zeros((10, 3)), normals=np.ones((10, 3)))
    with pytest.raises(ValueError, match="row 3"):  # the block's own checks, when computed
        points = np.zeros((10, 3))
        points[3, 1] = np.nan
        structure.closest_points(da.from_array(points, chunks=(5, 3))).distances.compute()


def test_the_core_imports_without_dask():
    import subprocess
    import sys

    script = ("import sys; sys.modules['dask'] = None; sys.modules['distributed'] = None; "
              "sys.path.insert(0, sys.argv[1]); import core_package; core_package.use_source_unless_installed(); "
              "import closest_surface as c; print(c.CovarianceTree([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])"
              ".closest_points([0, 0, 1]).distances)")
    run = subprocess.run([sys.executable, "-c", script, str(Path(__file__).resolve().parents[1])],
                         capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "1.0"
