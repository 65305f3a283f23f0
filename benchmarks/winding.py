"""Winding numbers within a tolerance, against the exact sum and libigl's fast winding number.

On the Stanford bunny (69k triangles, holes in its base; tests/core/data), 10k points:
half uniform in its bounding box, half within about 1e-3 of its surface (a hundredth of
its size). Times per point, best of ``--repeat`` runs taking turns: ours at several
tolerances (the tables the expansion needs are built once per structure, timed apart),
the exact sum of every triangle's solid angle, and ``igl.fast_winding_number`` (libigl's
Barill et al. 2018, its default accuracy, precompute included; every core) where libigl
is installed. The largest error of each against the exact sum is measured on the first
``--exact`` points. Prints a table and writes ``benchmarks/results/winding.json``.

Usage: python benchmarks/winding.py [--points 10000] [--exact 1000] [--repeat 3]
(``make bench-winding`` runs it in the numpy-2 environment with libigl pinned.)
"""

import argparse
import json
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
import core_package  # noqa: E402

core_package.use_source_unless_installed()
import closest_surface  # noqa: E402
from closest_surface.measures import winding  # noqa: E402

TOLERANCES = (0.25, 1e-2, 1e-3, 1e-4)


def exact_winding(points, vertices, triangles, step=20):
    """Every triangle's signed solid angle, summed (the oracle of the tests)."""
    from oracle import solid_angle_winding

    return np.concatenate([solid_angle_winding(points[i:i + step], vertices, triangles)
                           for i in range(0, len(points), step)])


def best_of(repeat, call):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        value = call()
        times.append(time.perf_counter() - start)
    return min(times), value


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=10000)
    parser.add_argument("--exact", type=int, default=1000, help="points whose exact sum is computed for the errors")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    data = np.load(ROOT / "tests" / "core" / "data" / "stanford_bunny.npz")
    vertices, triangles = data["vertices"], data["triangles"]
    rng = np.random.default_rng(0)
    half = args.points // 2
    points = np.vstack([rng.uniform(vertices.min(axis=0), vertices.max(axis=0), size=(half, 3)),
                        vertices[rng.integers(0, len(vertices), args.points - half)]
                        + rng.normal(size=(args.points - half, 3)) * 1e-3])
    rng.shuffle(points)
    checked = min(args.exact, len(points))
    start = time.perf_counter()
    exact = exact_winding(points[:checked], vertices, triangles)
    rows = [{"method": "exact sum", "us_per_point": (time.perf_counter() - start) / checked * 1e6, "max_error": 0.0}]
    structure = closest_surface.CovarianceTree(vertices, triangles)
    tables, _ = best_of(1, lambda: winding._expansions(structure))
    for tolerance in TOLERANCES:
        seconds, found = best_of(args.repeat, lambda: structure.winding_numbers(points, tolerance))
        rows.append({"method": f"ours, tolerance {tolerance:g}", "tolerance": tolerance,
                     "us_per_point": seconds / len(points) * 1e6,
                     "max_error": float(np.abs(found[:checked] - exact).max())})
    try:
        import igl
    except ImportError:
        igl = None
        print("libigl is not installed: its row is left out (make bench-winding installs it)")
    if igl is not None:
        faces = np.ascontiguousarray(triangles, dtype=np.int64)
        seconds, found = best_of(args.repeat, lambda: igl.fast_winding_number(vertices, faces, points))
        rows.append({"method": f"libigl {metadata.version('libigl')} fast_winding_number",
                     "us_per_point": seconds / len(points) * 1e6,
                     "max_error": float(np.abs(found[:checked] - exact).max())})
    print(f"Stanford bunny, {len(triangles)} triangles, {len(points)} points "
          f"(errors over {checked}); the tables of the expansion built in {tables:.2f} s")
    print("| method | us a point | largest error |")
    print("|---|---|---|")
    for row in rows:
        print(f"| {row['method']} | {row['us_per_point']:.1f} | {row['max_error']:.2g} |")
    out = HERE / "results" / "winding.json"
    out.write_text(json.dumps({"machine": platform.platform(), "triangles": len(triangles), "points": len(points),
                               "checked": checked, "tables_seconds": tables, "rows": rows}, indent=2) + "\n")
    print(f"written {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
