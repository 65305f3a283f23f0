"""10M points against a 1M-triangle mesh: one process against a dask LocalCluster.

The mesh is the Stanford bunny (tests/core/data) split four ways twice (each triangle
into four at its edges' midpoints: 1.1M triangles). The points are made block by block
(``--chunk`` points a block, uniform in the bounding box enlarged by 20%, each block from
its own seed), as a pipeline's workers load their parts of a scan: on the cluster each
worker makes its blocks; in this process the same blocks are made and joined. Both sides
run ``CovarianceTree.closest_points``: in this process (``workers=1`` and ``workers=2``
threads), and on a ``LocalCluster`` of ``--workers`` worker processes (one thread each),
the structure scattered to them once, in two ways: reduced on the cluster (the largest
and mean distance, as a report needs) and with every answer gathered into this process
(which then checks them equal to its own bit for bit). Prints the times, the structure's
size as pickled (what each worker holds) and each worker's peak memory; writes
``benchmarks/results/dask.json``.

The workers start without the ``MALLOC_TRIM_THRESHOLD_`` that dask's nannies set by
default (``--dask-malloc`` keeps it): it made every search several times slower.

Usage: python benchmarks/dask_cluster.py [--points 10000000] [--chunk 500000] [--workers 2] [--dask-malloc]
(``make bench-dask`` runs it in the numpy-2 environment, which has dask pinned.)
"""

import argparse
import json
import pickle
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
import core_package  # noqa: E402

core_package.use_source_unless_installed()
import closest_surface  # noqa: E402


def split_in_four(vertices, triangles):
    """Each triangle into four at its edges' midpoints (shared midpoints made once)."""
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    middle = len(vertices) + inverse.reshape(3, -1)  # the midpoint of edges ab, bc, ca of each triangle
    vertices = np.vstack([vertices, (vertices[unique[:, 0]] + vertices[unique[:, 1]]) / 2])
    a, b, c = triangles.T
    ab, bc, ca = middle
    return vertices, np.concatenate([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])


def peak_megabytes():
    """This process's peak resident memory (Linux's VmHWM, which a forked child starts afresh)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def block_points(low, high, count, seed):
    """One block of points: uniform in the box, from its own seed."""
    return np.random.default_rng(seed).uniform(low, high, size=(count, 3))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--chunk", type=int, default=500_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--dask-malloc", action="store_true",
                        help="keep the MALLOC_TRIM_THRESHOLD_ dask's nannies give their workers")
    args = parser.parse_args()
    import dask
    import dask.array as da
    from distributed import Client, LocalCluster

    data = np.load(ROOT / "tests" / "core" / "data" / "stanford_bunny.npz")
    vertices, triangles = split_in_four(*split_in_four(data["vertices"], data["triangles"]))
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    low, high = low - 0.1 * (high - low), high + 0.1 * (high - low)
    counts = [min(args.chunk, args.points - start) for start in range(0, args.points, args.chunk)]
    start = time.perf_counter()
    structure = closest_surface.CovarianceTree(vertices, triangles)
    build = time.perf_counter() - start
    pickled = len(pickle.dumps(structure)) / 2**20
    points = np.concatenate([block_points(low, high, count, seed) for seed, count in enumerate(counts)])
    times, answers = {}, {}
    for threads in (1, 2):
        start = time.perf_counter()
        answers[threads] = structure.closest_points(points, workers=threads)
        times[f"one process, workers={threads}"] = time.perf_counter() - start
    reduced = (answers[1].distances.max(), answers[1].distances.mean())
    setup = Path(ROOT / "tests" / "dask_worker_setup.py")
    if not args.dask_malloc:
        # The nannies start their workers with MALLOC_TRIM_THRESHOLD_=65536, which fixes
        # glibc's thresholds: the searches' temporaries of some hundred kB are then
        # mapped and faulted in anew every time (see core/memory.py).
        dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None})
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      preload=[str(setup)], memory_limit=0) as cluster, Client(cluster) as client:
        blocks = [da.from_delayed(dask.delayed(block_points)(low, high, count, seed), (count, 3), dtype=np.float64)
                  for seed, count in enumerate(counts)]
        lazy_points = da.concatenate(blocks)
        start = time.perf_counter()
        lazy = structure.closest_points(lazy_points)
        on_cluster = dask.compute(lazy.distances.max(), lazy.distances.mean())
        times[f"LocalCluster, {args.workers} worker processes, reduced there"] = time.perf_counter() - start
        assert on_cluster[0] == reduced[0] and abs(on_cluster[1] - reduced[1]) <= 1e-12 * reduced[1], (on_cluster, reduced)
        start = time.perf_counter()
        lazy = structure.closest_points(lazy_points)
        found = closest_surface.ClosestPoints(*client.compute(
            [lazy.points, lazy.distances, lazy.indices, lazy.barycentric], sync=True))
        times[f"LocalCluster, {args.workers} worker processes, every answer gathered"] = time.perf_counter() - start
        worker_peaks = sorted(client.run(peak_megabytes).values())
    for name in ("points", "distances", "indices", "barycentric"):
        assert np.array_equal(getattr(found, name), getattr(answers[1], name), equal_nan=True), name
        assert np.array_equal(getattr(answers[2], name), getattr(answers[1], name), equal_nan=True), name
    print(f"{len(triangles)} triangles (built in {build:.2f} s, {pickled:.0f} MB pickled), "
          f"{len(points)} points in blocks of {args.chunk}; answers equal bit for bit")
    print("| run | seconds | us a point | against one process |")
    print("|---|---|---|---|")
    single = times["one process, workers=1"]
    for name, seconds in times.items():
        print(f"| {name} | {seconds:.1f} | {seconds / len(points) * 1e6:.2f} | {single / seconds:.2f}x |")
    print(f"peak memory: this process {peak_megabytes():.0f} MB, each worker "
          + ", ".join(f"{peak:.0f}" for peak in worker_peaks) + " MB")
    out = HERE / "results" / "dask.json"
    out.write_text(json.dumps({"machine": platform.platform(), "triangles": len(triangles), "points": len(points),
                               "chunk": args.chunk, "build_seconds": build, "pickled_megabytes": pickled,
                               "seconds": times, "worker_peak_megabytes": worker_peaks}, indent=2) + "\n")
    print(f"written {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
