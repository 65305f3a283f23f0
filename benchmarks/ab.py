"""Two versions of the core against each other, taking turns in one process.

The base's ``core/`` is taken from git (``git archive REV core``) into a temporary
folder and imported as a second package beside this checkout's; both build the same
structure over Blender's Suzanne (Subdivision levels as ``benchmarks/run.py``), answer
the same near and spread queries and refit, their runs taking turns (see
``timing.taking_turns``), and every answer is asserted bit for bit equal (with
``--changed``, for a change meant to alter answers: how many differ and by how much is
printed instead). Prints the time of each step in both and their ratio (this checkout
over the base: below 1 is faster).

Usage: python benchmarks/ab.py --base REV [--levels 1 2 3 4] [--queries 100000]
                               [--repeat 3] [--structure CovarianceTree] [--changed]
"""

import argparse
import importlib
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

import numpy as np

import run  # noqa: E402  (sets up the profile, bpy and the path to this checkout's core)
import timing  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def base_core(rev, folder):
    """The ``core`` package of git revision ``rev``, imported as ``core_base``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "core"], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    (Path(folder) / "core").rename(Path(folder) / "core_base")
    sys.path.insert(0, str(folder))
    return importlib.import_module("core_base")


def compare(level, name, cores, queries, repeat, changed=False):
    """Times and answers of both cores' build, queries and refit at one level."""
    vertices, triangles = run.blender_env.suzanne(level)
    moved = vertices * 1.01 + 0.01
    built = {}
    builds = timing.taking_turns(repeat, {k: (lambda c=c: c.STRUCTURES[name](vertices, triangles)) for k, c in cores.items()})
    rows = [("build", builds)]
    for k in cores:
        built[k] = builds[k][1]
    for key, points in queries(vertices, triangles).items():
        answers = timing.taking_turns(repeat, {k: (lambda s=s: s.closest_points(points)) for k, s in built.items()})
        first, second = (answers[k][1] for k in cores)
        for field in ("distances", "indices", "points", "barycentric"):
            mine, theirs = getattr(first, field), getattr(second, field)
            if changed:
                differ = ~((mine == theirs) | (np.isnan(mine) & np.isnan(theirs)))
                if differ.any():
                    print(f"  {key} {field}: {int(differ.any(axis=-1).sum() if differ.ndim > 1 else differ.sum())} "
                          f"answers differ, by up to {float(np.nanmax(np.abs(mine - theirs))):.3g}")
            else:
                assert np.array_equal(mine, theirs, equal_nan=True), (level, key, field)
        rows.append((key, answers))
    refits = timing.taking_turns(repeat, {k: (lambda s=s: s.refit(moved)) for k, s in built.items()})
    rows.append(("refit", refits))
    return len(triangles), rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", required=True, help="git revision to compare against")
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--structure", default="CovarianceTree")
    parser.add_argument("--changed", action="store_true", help="report differing answers instead of failing on them")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as folder:
        cores = {"this": run.core, "base": base_core(args.base, folder)}
        print(f"{'triangles':>9} {'step':>7} {'this s':>8} {'base s':>8} {'this/base':>9}")
        for level in args.levels:
            count, rows = compare(level, args.structure, cores,
                                  lambda v, t: timing.query_sets(v, t, args.queries, rng)[0], args.repeat, args.changed)
            for step, times in rows:
                this, base = times["this"][0], times["base"][0]
                print(f"{count:>9} {step:>7} {this:8.4f} {base:8.4f} {this / base:9.3f}")


if __name__ == "__main__":
    main()
