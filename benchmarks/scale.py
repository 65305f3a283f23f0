"""Time per query and memory from 1k to 10M queries against the 1M-triangle Suzanne.

The default structure is built once per process on the mesh ``run.py --export`` wrote
(``suzanne5.npz``, 1,007,616 triangles); each count of queries (the benchmark's "near"
and "spread" sets, drawn anew at each count) is answered by ``closest_points(points,
workers=...)`` in a fresh child process, which reports the seconds (best of
``--repeat`` runs below 10M, one run at 10M), the time per query, its resident memory
before the search (mesh, structure and points) and the peak during it (the high-water
mark is reset first), against the answers' own bytes (64 a point). Then, in one more
child, 100k queries of each set with 1 to ``--max-workers`` threads and processes taking turns: the
speed-up over one thread, the serial fraction it implies on this machine's cores
(Karp-Flatt: ``e = (1/S - 1/p) / (1 - 1/p)`` for ``S`` on ``p`` cores) and what Amdahl's
law then predicts on more cores, to be checked on a larger machine. Prints a table and
writes ``benchmarks/results/scale.json`` and ``scale.png``.

Usage: python benchmarks/scale.py --mesh DIR/suzanne5.npz [--counts 1000 ... 10000000] [--workers 2]
(``make bench-scale`` exports the mesh and runs this in ``.venv-bench``.)
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
import core_package  # noqa: E402

core_package.use_source_unless_installed()
import closest_surface  # noqa: E402
from timing import best_of, finish_plot, query_sets, taking_turns, write_results  # noqa: E402

COUNTS = (1_000, 10_000, 100_000, 1_000_000, 10_000_000)
# The bytes of a ClosestPoints answer per point: points, barycentric (3 float64 each),
# distance and index.
ANSWER_BYTES = 64


def status_mb(field):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/self/status has no {field}")


def child(mesh_path, count, query_set, workers, repeat):
    with np.load(mesh_path) as mesh:
        vertices, triangles = mesh["vertices"].astype(np.float64), mesh["triangles"]
    structure = closest_surface.DEFAULT_STRUCTURE(vertices, triangles)
    points = query_sets(vertices, triangles, count, np.random.default_rng(count))[0][query_set]
    structure.closest_points(points[:1000], workers=workers)  # first-call costs (thread pool, imports)
    before = status_mb("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # resets the high-water mark to the resident size
    runs = 1 if count >= 10_000_000 else repeat
    seconds, result = best_of(runs, lambda: structure.closest_points(points, workers=workers))
    peak = status_mb("VmHWM")
    assert np.isfinite(result.distances).all()
    return {"count": count, "query_set": query_set, "seconds": seconds, "us_per_query": seconds / count * 1e6,
            "resident_before_mb": before, "peak_mb": peak, "answers_mb": count * ANSWER_BYTES / 2**20,
            "triangles": int(len(triangles)), "runs": runs}


def threads_child(mesh_path, max_workers, repeat):
    """Seconds of 100k near and spread queries with 1..max_workers threads and
    processes, taking turns."""
    with np.load(mesh_path) as mesh:
        vertices, triangles = mesh["vertices"].astype(np.float64), mesh["triangles"]
    structure = closest_surface.DEFAULT_STRUCTURE(vertices, triangles)
    sets = query_sets(vertices, triangles, 100_000, np.random.default_rng(1))[0]
    rows = []
    for query_set, points in sets.items():
        runs = {(1, "threads"): partial(structure.closest_points, points)}
        runs.update({(w, parallel): partial(structure.closest_points, points, workers=w, parallel=parallel)
                     for parallel in ("threads", "processes") for w in range(2, max_workers + 1)})
        timed = taking_turns(repeat, runs)
        one, answer = timed[1, "threads"]
        for (w, parallel), (seconds, result) in timed.items():
            assert np.array_equal(result.distances, answer.distances), f"{w} {parallel} changed the answers"
            rows.append({"query_set": query_set, "workers": w, "parallel": parallel, "seconds": seconds,
                         "speedup": one / seconds})
    return rows


def serial_fraction(speedup, cores):
    """Karp-Flatt's experimentally determined serial fraction."""
    return (1 / speedup - 1 / cores) / (1 - 1 / cores)


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for query_set in ("near", "spread"):
        own = [r for r in rows if r["query_set"] == query_set]
        xs = [r["count"] for r in own]
        axes[0].semilogx(xs, [r["us_per_query"] for r in own], marker="o", label=query_set)
        axes[1].loglog(xs, [r["peak_mb"] - r["resident_before_mb"] for r in own], marker="o", label=f"{query_set}: search peak")
    axes[1].loglog(xs, [r["answers_mb"] for r in own], linestyle="--", color="gray", label="the answers' own bytes")
    axes[0].set_title("time per query, 1M triangles")
    axes[0].set_ylabel("microseconds")
    axes[1].set_title("memory above the points and the structure")
    axes[1].set_ylabel("MB")
    finish_plot(fig, axes, "queries", path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mesh", type=Path, required=True, help="suzanne5.npz from run.py --export")
    parser.add_argument("--counts", type=int, nargs="+", default=list(COUNTS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--max-workers", type=int, default=4, help="threads measured: 1 to this many")
    parser.add_argument("--output", type=Path, default=HERE / "results")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        if args.child[0] == "threads":
            print(json.dumps(threads_child(args.mesh, args.max_workers, args.repeat)))
        else:
            print(json.dumps(child(args.mesh, int(args.child[0]), args.child[1], args.workers, args.repeat)))
        return
    if not args.mesh.exists():
        sys.exit(f"{args.mesh} is missing: run benchmarks/run.py --levels 5 --export {args.mesh.parent} --export-only")
    rows = []
    for query_set in ("near", "spread"):
        for count in args.counts:
            start = time.perf_counter()
            out = subprocess.run([sys.executable, __file__, "--mesh", str(args.mesh), "--workers", str(args.workers),
                                  "--repeat", str(args.repeat), "--child", str(count), query_set],
                                 check=True, capture_output=True, text=True).stdout
            row = json.loads(out.strip().splitlines()[-1])
            rows.append(row)
            print(f"{query_set:>6} {count:>9} queries: {row['seconds']:8.3f} s, {row['us_per_query']:6.2f} us a query; "
                  f"resident {row['resident_before_mb']:6.0f} MB before, peak {row['peak_mb']:6.0f} MB "
                  f"(answers {row['answers_mb']:5.0f} MB)  [{time.perf_counter() - start:.0f} s]", flush=True)
    out = subprocess.run([sys.executable, __file__, "--mesh", str(args.mesh), "--max-workers", str(args.max_workers),
                          "--repeat", str(args.repeat), "--child", "threads", "-"],
                         check=True, capture_output=True, text=True).stdout
    threads = json.loads(out.strip().splitlines()[-1])
    cores = len(os.sched_getaffinity(0))
    fractions = {}
    for row in threads:
        print(f"{row['query_set']:>6} 100000 queries, workers={row['workers']} ({row['parallel']}): {row['seconds']:.3f} s, "
              f"{row['speedup']:.2f}x one worker")
        if row["workers"] == cores:
            fractions[f"{row['query_set']}, {row['parallel']}"] = serial_fraction(row["speedup"], cores)
    for label, e in fractions.items():
        predicted = ", ".join(f"{p} cores {1 / (e + (1 - e) / p):.1f}x" for p in (4, 8, 16))
        print(f"{label}: serial fraction {e:.3f} on {cores} cores; Amdahl predicts {predicted}")
    results = {"machine": platform.platform(), "numpy": np.__version__, "workers": args.workers, "cores": cores,
               "structure": closest_surface.DEFAULT_STRUCTURE.__name__, "rows": rows, "threads": threads,
               "serial_fraction": fractions}
    write_results(args.output, "scale", results, plot, rows)


if __name__ == "__main__":
    main()
