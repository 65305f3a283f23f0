"""Work on several threads or processes, and queries in chunks: every answer equals
one worker's (and brute force), bit for bit, and cancelling or a failing worker leaves
no thread or process behind."""

import os
import pickle
import signal

import numpy as np
import pytest

from meshes import STRUCTURES, mesh_or_cloud, random_mesh, run_steps
from oracle import assert_brute_force_distances, closest_on_mesh


@pytest.fixture(params=STRUCTURES, ids=lambda c: c.__name__)
def structure_cls(request):
    return request.param


def test_workers_give_identical_results(structure_cls):
    from closest_surface.tree.queries import QUERY_BLOCK

    rng = np.random.default_rng(15)
    vertices, triangles = random_mesh(rng, 300, 500)
    # Enough points for several of the (doubled) blocks the threads take, and a short last one.
    points = rng.normal(size=(4 * QUERY_BLOCK + 123, 3))
    structure = structure_cls(vertices, triangles)
    one = structure.closest_points(points)
    two = structure.closest_points(points, workers=2)
    for field in ("distances", "indices", "points", "barycentric"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))
    # Each block's answers landed at its own points: against brute force, across blocks.
    sample = rng.choice(len(points), 300, replace=False)
    expected_points, distances, _ = closest_on_mesh(points[sample], vertices, triangles)
    np.testing.assert_allclose(two.distances[sample], distances, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(two.points[sample], expected_points, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
        structure.closest_points(points[:3], workers=0)


@pytest.mark.parametrize("workers", [1, 2])
def test_queries_in_chunks_answer_every_point(structure_cls, workers, monkeypatch):
    import threading

    from closest_surface.structures import search_structure

    # Chunks of 1000 points: three whole ones and a short one, each with its own order.
    monkeypatch.setattr(search_structure, "SEARCH_CHUNK", 1000)
    rng = np.random.default_rng(16)
    vertices, triangles = random_mesh(rng, 200, 300)
    points = rng.normal(size=(3500, 3)) * 1.5
    limits = np.where(rng.random(len(points)) < 0.2, 0.05, np.inf)  # per point, some finding nothing
    structure = structure_cls(vertices, triangles)
    calls = []
    result = structure.closest_points(points, max_distance=limits, progress=lambda done, total: calls.append((done, total)),
                                      workers=workers)
    expected_points, distances, _ = closest_on_mesh(points, vertices, triangles)
    within = distances <= limits
    np.testing.assert_allclose(result.distances[within], distances[within], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(result.points[within], expected_points[within], rtol=0, atol=1e-9)
    assert np.isinf(result.distances[~within]).all() and (result.indices[~within] == -1).all() and (~within).any()
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[-1] == len(points) and {t for _, t in calls} == {len(points)}
    # A progress that raises in the second chunk stops the search there, its threads with it.
    threads = threading.active_count()

    def cancel(done, total):
        if done > 1000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        structure.closest_points(points, progress=cancel, workers=workers)
    assert threading.active_count() == threads


def test_builds_on_threads_give_the_same_structure(structure_cls, monkeypatch):
    from closest_surface.kernels import triangles as triangle_kernels
    from closest_surface.structures import covariance_tree, oriented_boxes
    from closest_surface.tree import build

    # Small chunks: every stage the threads share (levels, leaf frames, triangle
    # tables, box fits) comes in many parts.
    for module in (build, covariance_tree, oriented_boxes):
        monkeypatch.setattr(module, "BUILD_CHUNK", 256)
    monkeypatch.setattr(triangle_kernels, "_CHUNK", 256)
    rng = np.random.default_rng(19)
    vertices, triangles = random_mesh(rng, 1500, 3000)
    one, two = structure_cls(vertices, triangles), structure_cls(vertices, triangles, workers=2)
    for field in ("first_child", "child_count", "item_start", "item_count"):
        np.testing.assert_array_equal(getattr(one.tree, field), getattr(two.tree, field))
    np.testing.assert_array_equal(one._order, two._order)
    np.testing.assert_array_equal(one._items.frames.table, two._items.frames.table)
    assert pickle.dumps(one.bounds) == pickle.dumps(two.bounds)
    assert "_workers" not in vars(two)  # nothing of the build's threads is kept
    points = rng.normal(size=(3000, 3))
    answer = two.closest_points(points)
    np.testing.assert_array_equal(one.closest_points(points).distances, answer.distances)
    assert_brute_force_distances(answer, points, vertices, triangles)
    with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
        structure_cls(vertices, triangles, workers=0)
    # Refits on threads too: the same bounds, loose and tight, and answers on the moved mesh.
    moved = vertices + rng.normal(scale=0.02, size=vertices.shape)
    for tight in (False, True):
        one.refit(moved, tight=tight)
        two.refit(moved, tight=tight, workers=2)
        assert pickle.dumps(one.bounds) == pickle.dumps(two.bounds)
        np.testing.assert_array_equal(one._items.frames.table, two._items.frames.table)
        assert "_workers" not in vars(two)
    assert_brute_force_distances(two.closest_points(points), points, moved, triangles)
    with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
        two.refit(moved, workers=0)


def child_processes():
    """Pids of this process's children, from /proc (other tests' may live on: dask's
    LocalCluster leaves multiprocessing's resource tracker, so compare with before)."""
    own = os.getpid()
    children = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == own:
                children.append(int(entry))
    return children


@pytest.mark.parametrize("cloud", [False, True], ids=["mesh", "cloud"])
def test_worker_processes_give_identical_results(structure_cls, cloud, monkeypatch):
    from closest_surface.structures import search_structure
    from closest_surface.tree.queries import QUERY_BLOCK

    before = set(child_processes())
    rng, vertices, triangles, points = mesh_or_cloud(17, cloud, 300, 500, 3 * QUERY_BLOCK + 77)
    structure = structure_cls(vertices, triangles)
    limits = np.where(rng.random(len(points)) < 0.2, 0.05, np.inf)
    normals = None if cloud else rng.normal(size=points.shape)
    one = structure.closest_points(points, max_distance=limits, normals=normals)
    calls = []
    forked = structure.closest_points(points, max_distance=limits, normals=normals, workers=3, parallel="processes",
                                      progress=lambda done, total: calls.append(done))
    for field in ("distances", "indices", "points", "barycentric"):
        np.testing.assert_array_equal(getattr(one, field), getattr(forked, field))
    assert calls == sorted(calls) and calls[-1] == len(points)
    sample = rng.choice(len(points), 200, replace=False)
    assert_brute_force_distances(structure.closest_points(points[sample], workers=2, parallel="processes"),
                                 points[sample], vertices, triangles)
    # Over several chunks, the children's answers land at their own rows.
    monkeypatch.setattr(search_structure, "SEARCH_CHUNK", 5000)
    chunked = structure.closest_points(points, max_distance=limits, normals=normals, workers=2, parallel="processes")
    np.testing.assert_array_equal(one.distances, chunked.distances)
    np.testing.assert_array_equal(one.indices, chunked.indices)
    assert set(child_processes()) <= before


def test_worker_processes_stop_on_cancel_and_report_failures(structure_cls, monkeypatch):
    from closest_surface import parallel
    from closest_surface.structures import search_structure
    from closest_surface.tree.queries import QUERY_BLOCK

    before = set(child_processes())
    rng, vertices, triangles, points = mesh_or_cloud(18, False, 300, 500, 4 * QUERY_BLOCK)
    structure = structure_cls(vertices, triangles)

    def cancel(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        structure.closest_points(points, progress=cancel, workers=2, parallel="processes")
    assert set(child_processes()) <= before
    parent = os.getpid()
    answer = search_structure.SearchStructure._answer_block

    def failing_in_children(self, *args, **kwargs):
        if os.getpid() != parent:
            raise MemoryError("a child ran out of memory")
        return answer(self, *args, **kwargs)

    monkeypatch.setattr(search_structure.SearchStructure, "_answer_block", failing_in_children)
    with pytest.raises(RuntimeError, match="worker process failed(.|\n)*MemoryError: a child ran out of memory"):
        structure.closest_points(points, workers=2, parallel="processes")
    assert set(child_processes()) <= before
    with pytest.raises(ValueError, match="parallel must be 'threads' or 'processes'; got 'fork'"):
        structure.closest_points(points, workers=2, parallel="fork")
    monkeypatch.setattr(parallel, "CAN_FORK", False)
    with pytest.raises(ValueError, match="needs os.fork, which this platform lacks"):
        structure.closest_points(points, workers=2, parallel="processes")


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_build_tree_on_threads_calls_split_once_per_node_and_builds_the_same_tree(workers, monkeypatch):
    import threading

    from closest_surface.tree import build

    # Chunks of about 64 items: each level's nodes come in many calls, on the threads at once.
    monkeypatch.setattr(build, "BUILD_CHUNK", 64)
    calls, lock = [], threading.Lock()

    def halve_by_value(values, seg, counts, depth, first):
        with lock:
            calls.append((depth, first, len(counts)))
        splits = counts > 3
        coords = values[1][np.repeat(splits, counts)]
        owned = counts[splits]
        middle = np.repeat(np.add.reduceat(coords, np.cumsum(owned) - owned) / owned, owned) if owned.size else coords
        return coords > middle, 2, splits

    values = np.random.default_rng(5).random(5000)
    tree, order = run_steps(build.build_tree([values], halve_by_value, workers=workers))[1]
    # The calls of each level cover its nodes once, consecutively from node 0.
    for depth in range(tree.depth + 1):
        level = sorted((first, count) for d, first, count in calls if d == depth)
        assert [first for first, _ in level] == np.cumsum([0] + [count for _, count in level[:-1]]).tolist()
        assert sum(count for _, count in level) == len(tree.level(depth))
    assert len({first for d, first, _ in calls if d == tree.depth - 1}) > 1  # several chunks a level
    # The tree a single thread builds, node for node, and its leaves hold values in order.
    monkeypatch.setattr(build, "BUILD_CHUNK", 1 << 16)
    one_tree, one_order = run_steps(build.build_tree([values], halve_by_value))[1]
    np.testing.assert_array_equal(order, one_order)
    for field in ("first_child", "child_count", "item_start", "item_count"):
        np.testing.assert_array_equal(getattr(tree, field), getattr(one_tree, field))
    leaves = np.flatnonzero(tree.child_count == 0)
    assert sorted(order.tolist()) == list(range(len(values)))
    assert all(tree.item_count[leaves] <= 3)


def test_thread_map_keeps_order_raises_and_runs_nested_calls_inline():
    import threading

    from closest_surface.parallel import thread_map

    assert thread_map(lambda x: x * x, range(10), 3) == [x * x for x in range(10)]
    # A task mapping again runs its items in its own thread: the pool cannot wait on itself.
    inner_threads = thread_map(lambda _: thread_map(lambda _: threading.current_thread().name, range(4), 2), range(4), 2)
    assert all(len(set(names)) == 1 for names in inner_threads)

    def fail(x):
        if x == 3:
            raise ZeroDivisionError("item 3")
        return x

    with pytest.raises(ZeroDivisionError, match="item 3"):
        thread_map(fail, range(6), 2)
    assert thread_map(fail, [1], 4) == [1] and thread_map(fail, [], 4) == []


def test_thread_map_in_a_forked_child_starts_threads_of_its_own():
    from closest_surface.parallel import SharedArrays, forked_map, thread_map

    thread_map(abs, range(-4, 4), 2)  # the parent's pool of two, with its threads
    shared = SharedArrays({"sums": ((2,), np.int64)})

    def task(k):
        signal.alarm(30)  # a child waiting for ever on the parent's pool dies of it: the call fails
        shared.arrays["sums"][k] = sum(thread_map(abs, range(-4, 4), 2))
        signal.alarm(0)
        return 1

    assert sum(forked_map(task, [0, 1], 2)) == 2
    assert shared.arrays["sums"].tolist() == [16, 16]
