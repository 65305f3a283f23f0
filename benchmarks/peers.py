"""Closest Surface against the compiled libraries a Python user can install instead.

Open3D's ``RaycastingScene`` (Embree, float32), libigl's ``AABB`` (float64) and fcpw's
``scene_3D`` (a SIMD BVH, float32), all from their PyPI wheels, every one using every
core it finds, against the default structure with ``workers=1`` and ``workers=2`` (threads
and processes), in
one process (the numpy-2 environment: the peers' wheels need numpy 2), the runs taking
turns. On the meshes and query sets ``run.py --export DIR`` wrote from Blender (its
subdivided Suzannes and its "near" and "spread" sets), build and queries are timed
apart:

- Open3D builds its BVH at the first query: its build is ``add_triangles`` and a query
  of one point; its query is ``compute_closest_points`` (points and triangle ids) and
  the distances from the points.
- fcpw's build is ``set_object_*`` and ``build(bvh_surface_area, vectorize=True)``; its
  query is ``find_closest_points`` alone (its answers are Python objects; reading their
  distances into an array costs more again, timed apart as ``fcpw_read``).
- libigl's build is ``AABB.init``; its query ``AABB.squared_distance`` (squared
  distances, triangle ids, points).
- Ours: the structure's constructor (``workers`` 1 or 2 threads) and
  ``closest_points(points, workers=..., parallel=...)``.

Every peer's distances are checked against ours: libigl to 1e-12 of the mesh size, the
float32 peers to 1e-5. Prints a table of seconds and of ratios to the fastest peer, and
writes ``benchmarks/results/peers.json`` and ``peers.png``.

Usage: python benchmarks/peers.py --meshes DIR [--levels 1 3 5] [--repeat 3]
(``make bench PEERS=1`` exports the meshes and runs this in ``.venv-bench``.)
"""

import argparse
import platform
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
import core_package  # noqa: E402

core_package.use_source_unless_installed()
import closest_surface  # noqa: E402
from timing import finish_plot, taking_turns, write_results  # noqa: E402

PEERS = ("Open3D", "libigl", "fcpw")
# Ours: (workers, parallel) of closest_points, and the build each counts (the build's
# workers are threads).
OURS = {"ours, 1 worker": (1, "threads"), "ours, 2 threads": (2, "threads"), "ours, 2 processes": (2, "processes")}
BUILD_OF = {"ours, 1 worker": "ours, 1 worker", "ours, 2 threads": "ours, 2 threads", "ours, 2 processes": "ours, 2 threads"}
# Largest distance difference from ours, relative to the mesh size.
TOLERANCE = {"Open3D": 1e-5, "fcpw": 1e-5, "libigl": 1e-12}


class Open3D:
    """Each peer: built from float32 vertices and triangles; ``search(points)`` is what
    is timed, ``read(found)`` gives its distances as an array."""

    def __init__(self, vertices, triangles):
        import open3d

        self.o3d = open3d
        self.scene = open3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(open3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                                 open3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)))
        self.scene.compute_distance(open3d.core.Tensor(np.zeros((1, 3), dtype=np.float32)))  # builds the BVH

    def search(self, points):
        points32 = np.ascontiguousarray(points, dtype=np.float32)
        found = self.scene.compute_closest_points(self.o3d.core.Tensor(points32))["points"].numpy()
        return np.linalg.norm(found - points32, axis=1)

    read = staticmethod(np.asarray)


class Libigl:
    def __init__(self, vertices, triangles):
        import igl

        self.vertices, self.triangles = np.ascontiguousarray(vertices, dtype=np.float64), triangles.astype(np.int64)
        self.tree = igl.AABB()
        self.tree.init(self.vertices, self.triangles)

    def search(self, points):
        squared, _, _ = self.tree.squared_distance(self.vertices, self.triangles, points)
        return np.sqrt(squared)

    read = staticmethod(np.asarray)


class Fcpw:
    def __init__(self, vertices, triangles):
        import fcpw

        self.fcpw = fcpw
        self.scene = fcpw.scene_3D()
        self.scene.set_object_count(1)
        self.scene.set_object_vertices(np.ascontiguousarray(vertices, dtype=np.float32), 0)
        self.scene.set_object_triangles(np.ascontiguousarray(triangles, dtype=np.int32), 0)
        self.scene.build(fcpw.aggregate_type.bvh_surface_area, True)

    def search(self, points):
        found = self.fcpw.interaction_3D_list()
        self.scene.find_closest_points(np.asfortranarray(points, dtype=np.float32),
                                       np.full(len(points), np.inf, dtype=np.float32), found)
        return found

    @staticmethod
    def read(found):
        return np.array([hit.d for hit in found])


BUILDERS = {"Open3D": Open3D, "libigl": Libigl, "fcpw": Fcpw}
MODULES = {"Open3D": "open3d", "libigl": "libigl", "fcpw": "fcpw"}


def level_row(mesh, repeat, peers):
    """Build and query seconds of ours and each peer on one exported mesh, and how far
    each peer's distances lie from ours."""
    vertices, triangles, size = mesh["vertices"], mesh["triangles"], float(mesh["size"])
    v64 = vertices.astype(np.float64)
    structure = closest_surface.DEFAULT_STRUCTURE
    builds = {label: (lambda w=OURS[label][0]: structure(v64, triangles, workers=w)) for label in set(BUILD_OF.values())}
    builds.update({name: (lambda b=BUILDERS[name]: b(vertices, triangles)) for name in peers})
    timed = taking_turns(repeat, builds)
    row = {"triangles": int(len(triangles)), "build": {name: timed[name][0] for name in builds}}
    ours = timed["ours, 1 worker"][1]
    built = {name: timed[name][1] for name in peers}
    for query_set in ("near", "spread"):
        points = mesh[query_set]
        searches = {label: (lambda w=workers, p=parallel: ours.closest_points(points, workers=w, parallel=p))
                    for label, (workers, parallel) in OURS.items()}
        searches.update({name: (lambda b=built[name]: b.search(points)) for name in peers})
        found = taking_turns(repeat, searches)
        row[query_set] = {label: found[label][0] for label in searches}
        reference = found["ours, 1 worker"][1].distances
        for label in OURS:
            assert np.array_equal(reference, found[label][1].distances), f"{label} changed the answers"
        errors = {}
        for name in peers:
            read_seconds, distances = taking_turns(1, {"read": lambda: built[name].read(found[name][1])})["read"]
            if name == "fcpw":
                row[f"{query_set}_fcpw_read"] = read_seconds
            errors[name] = float(np.abs(distances - reference).max() / size)
            assert errors[name] < TOLERANCE[name], f"{name}'s {query_set} distances differ from ours by {errors[name]:.3g} of the size"
        row[f"{query_set}_error"] = errors
    return row


def totals(row, query_set):
    """Build plus queries of every contestant: ours (each worker count) and each peer."""
    return {label: row["build"][BUILD_OF.get(label, label)] + row[query_set][label] for label in row[query_set]}


def print_table(results):
    peers = results["peers"]
    print(f"{'triangles':>9} {'':<15} {'build s':>8} {'near s':>7} {'spread s':>8} {'build+near':>10} {'build+spread':>12}")
    for row in results["levels"]:
        near, spread = totals(row, "near"), totals(row, "spread")
        for label in list(OURS) + peers:
            build = row["build"][BUILD_OF.get(label, label)]
            print(f"{row['triangles']:>9} {label:<15} {build:8.3f} {row['near'][label]:7.3f} {row['spread'][label]:8.3f} "
                  f"{near[label]:10.3f} {spread[label]:12.3f}")
        for query_set, total in (("near", near), ("spread", spread)):
            fastest = min(peers, key=total.get)
            ours = min(("ours, 2 threads", "ours, 2 processes"), key=total.get)
            print(f"{'':>9} build+{query_set}: {ours} {total[ours] / total[fastest]:.2f}x the fastest peer ({fastest}); "
                  f"build {row['build'][BUILD_OF[ours]] / min(row['build'][p] for p in peers):.2f}x the fastest peer's; "
                  f"queries alone {row[query_set][ours] / min(row[query_set][p] for p in peers):.2f}x")
    print("ratios above 1: ours takes longer. Peers use every core.")


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    xs = [row["triangles"] for row in results["levels"]]
    labels = list(OURS) + results["peers"]
    for ax, key in zip(axes, ("build", "near", "spread")):
        for label in labels:
            if key == "build":
                if label == "ours, 2 processes":  # its build is the threads'
                    continue
                ys = [row["build"][label] for row in results["levels"]]
                name = label
            else:
                ys = [totals(row, key)[label] for row in results["levels"]]
                name = label
            ax.loglog(xs, ys, marker="o", label=name, linestyle="-" if label in OURS else "--",
                      color=f"C{labels.index(label)}")  # one colour a contestant in every panel
        ax.set_title({"build": "build", "near": "build + 100k queries near the surface",
                      "spread": "build + 100k queries spread in the box"}[key])
        ax.set_ylabel("seconds")
    finish_plot(fig, axes, "triangles", path)


def available_peers():
    found = []
    for name in PEERS:
        try:
            BUILDERS[name](np.eye(3), np.array([[0, 1, 2]]))
        except ImportError:
            print(f"{name} is not installed ({MODULES[name]}): left out (make bench PEERS=1 installs it)", file=sys.stderr)
            continue
        found.append(name)
    return found


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--meshes", type=Path, required=True, help="the folder run.py --export wrote")
    parser.add_argument("--levels", type=int, nargs="+", help="subdivision levels (default: every exported one)")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    parser.add_argument("--output", type=Path, default=HERE / "results")
    args = parser.parse_args()
    files = sorted(args.meshes.glob("suzanne*.npz"), key=lambda p: int(p.stem[len("suzanne"):]))
    if args.levels:
        files = [f for f in files if int(f.stem[len("suzanne"):]) in args.levels]
    if not files:
        sys.exit(f"no meshes in {args.meshes}: run benchmarks/run.py --export {args.meshes} first (in Blender's wheel)")
    peers = available_peers()
    results = {"machine": platform.platform(), "python": platform.python_version(), "numpy": np.__version__,
               "versions": {name: metadata.version(MODULES[name]) for name in peers},
               "structure": closest_surface.DEFAULT_STRUCTURE.__name__, "repeat": args.repeat, "peers": peers, "levels": []}
    for path in files:
        with np.load(path) as mesh:
            results["levels"].append(level_row(dict(mesh), args.repeat, peers))
        print(f"  {path.name} done", file=sys.stderr)
    print_table(results)
    write_results(args.output, "peers", results, plot, results)


if __name__ == "__main__":
    main()
