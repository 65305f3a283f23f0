"""Closest Surface against Blender's BVHTree, side by side in one process.

Meshes are made by Blender (Suzanne with a Subdivision modifier, levels 0-5: about 1k to
991k triangles). Two query sets of 100k points: "near" (within 2% of the mesh size from
the surface) and "spread" (uniform in the bounding box enlarged by 20%). For every core
structure and for ``mathutils.bvhtree.BVHTree`` (``FromPolygons`` from the numpy
arrays, list conversion counted; ``find_nearest`` in a Python loop) build and query are
timed separately (best of ``--repeat`` runs, more for calls under 0.5 s, every
structure's runs taking turns with BVHTree's), distances are
checked against BVHTree to float32 precision and against each other, and a table with
ratios to BVHTree is printed and written to ``benchmarks/results/`` as JSON and a
log-log PNG.

Usage: python benchmarks/run.py [--levels 0 1 2 3 4 5] [--structures CovarianceTree ...]
                                [--queries 100000] [--quick] [--operator] [--workers] [--range] [--export DIR [--export-only]]
"""

import argparse
import json
import platform
import resource
import subprocess
import sys
from functools import partial
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))
import blender_env  # noqa: E402

blender_env.isolate_profile()
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from mathutils.bvhtree import BVHTree  # noqa: E402

import core  # noqa: E402
from timing import best_of, query_sets, taking_turns  # noqa: E402

# Structures whose query cost grows with triangles times points run on a subset of the
# queries so that no row takes minutes (--pair-budget (point, triangle) pairs at most).
QUADRATIC = {"LinearSearch", "SphereSearch"}


def held_bytes(obj, seen=None):
    """Bytes of every numpy array reachable from ``obj``'s attributes."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return obj.nbytes if obj.base is None or id(obj.base) not in seen else 0
    if isinstance(obj, (list, tuple)):
        return sum(held_bytes(x, seen) for x in obj)
    if isinstance(obj, dict):
        return sum(held_bytes(x, seen) for x in obj.values())
    if hasattr(obj, "__dict__"):
        return sum(held_bytes(x, seen) for x in vars(obj).values())
    return 0


def bvh_distances(find_nearest, points):
    """What a script does with BVHTree: one ``find_nearest`` call per point."""
    return np.array([find_nearest(p)[3] for p in points])


def level_rows(classes, vertices, triangles, queries, repeat, size, pair_budget):
    """BVHTree's row and one row per structure class for one mesh. Builds and refits
    take turns with BVHTree's build, and each query set's searches with BVHTree's loop
    (the linear searches, run once on a subset, apart). Returns the rows, BVHTree first."""
    v64 = vertices.astype(np.float64)
    moved = v64 + np.random.default_rng(1).normal(scale=1e-3 * size, size=v64.shape)
    names = [cls.__name__ for cls in classes]
    refitted = {cls.__name__: cls(v64, triangles) for cls in classes}  # the refits' own instances
    jobs = {("build", "BVHTree"): lambda: BVHTree.FromPolygons(vertices.tolist(), triangles.tolist())}
    for cls in classes:
        jobs[("build", cls.__name__)] = partial(cls, v64, triangles)
        jobs[("refit", cls.__name__)] = partial(refitted[cls.__name__].refit, moved)
    timed = taking_turns(repeat, jobs)
    rows = {"BVHTree": {"structure": "BVHTree", "build": timed[("build", "BVHTree")][0]}}
    for name in names:
        structure = timed[("build", name)][1]
        rows[name] = {"structure": name, "build": timed[("build", name)][0], "refit": timed[("refit", name)][0],
                      "bytes_per_triangle": held_bytes(structure) / len(triangles),
                      # What a structure keeps from a refit for the next (the covariance tree's fit plan).
                      "bytes_per_triangle_after_refit": held_bytes(refitted[name]) / len(triangles), "instance": structure}
    del jobs, refitted
    find = timed[("build", "BVHTree")][1].find_nearest
    for query_set, points in queries.items():
        n = len(points)
        listed = points.tolist()  # a script's points, as BVHTree takes them
        searches = {"BVHTree": partial(bvh_distances, find, listed)}
        subsets = {name: (n if name not in QUADRATIC else int(min(n, max(100, pair_budget / len(triangles))))) for name in names}
        for name in names:
            if subsets[name] == n:
                searches[name] = partial(rows[name]["instance"].closest_points, points)
        found = taking_turns(repeat, searches)
        for name in names:
            if subsets[name] < n:
                found[name] = best_of(1, partial(rows[name]["instance"].closest_points, points[:subsets[name]]))
        reference = found["BVHTree"][1]
        rows["BVHTree"][query_set] = found["BVHTree"][0]
        for name in names:
            seconds, result = found[name]
            row, subset = rows[name], subsets[name]
            row[query_set] = seconds * n / subset
            row[f"{query_set}_subset"] = subset
            # float32 precision: Blender's tree works on float32 coordinates.
            row[f"{query_set}_error_vs_bvh"] = float(np.abs(result.distances - reference[:subset]).max() / size)
            row[f"{query_set}_distances"] = result.distances
    for name in names:
        del rows[name]["instance"]
    return [rows["BVHTree"]] + [rows[name] for name in names]


def workers_rows(cls, vertices, triangles, points, repeat):
    """closest_points(workers=2) against one worker: how far numpy's released GIL lets threads overlap."""
    structure = cls(vertices.astype(np.float64), triangles)
    timed = taking_turns(repeat, {workers: partial(structure.closest_points, points, workers=workers) for workers in (1, 2)})
    one, two = timed[1][0], timed[2][0]
    return {"one_thread": one, "two_threads": two, "speedup": one / two}


# within_distance against BVHTree.find_nearest_range: this many near queries, with the
# reach in mean edge lengths (pairs per query then stay alike across the sizes).
RANGE_QUERIES = 10_000
RANGE_EDGES = (1.0, 4.0)


def bvh_range(find_range, listed, reach):
    """What a script does with BVHTree to collect every pair within reach: one
    ``find_nearest_range`` call per point, keeping each pair's index and distance.
    Returns the pairs per point."""
    counts, indices, distances = [], [], []
    for p in listed:
        found = find_range(p, reach)
        counts.append(len(found))
        for _, _, index, distance in found:
            indices.append(index)
            distances.append(distance)
    return np.array(counts)


def range_rows(cls, vertices, triangles, points, repeat):
    """Every triangle within a reach: ``within_distance`` (in no particular order, as
    BVHTree gives them, and nearest first) against a ``find_nearest_range`` loop, both
    building nothing (their trees are made first), and the pair counts compared."""
    v64 = vertices.astype(np.float64)
    edges = np.linalg.norm(v64[triangles] - v64[np.roll(triangles, 1, axis=1)], axis=2)
    structure = cls(v64, triangles)
    find_range = BVHTree.FromPolygons(vertices.tolist(), triangles.tolist()).find_nearest_range
    points = points[:RANGE_QUERIES]
    listed = points.tolist()
    rows = []
    for edge_lengths in RANGE_EDGES:
        reach = edge_lengths * float(edges.mean())
        timed = taking_turns(repeat, {
            "BVHTree": partial(bvh_range, find_range, listed, reach),
            "ours": partial(structure.within_distance, points, reach),
            "nearest first": partial(structure.within_distance, points, reach, nearest_first=True),
        })
        (bvh, bvh_counts), (ours, result), (sorted_ours, _) = timed["BVHTree"], timed["ours"], timed["nearest first"]
        # float32 against float64: only pairs at the reach itself may differ.
        differ = int(np.count_nonzero(bvh_counts != result.counts))
        assert differ <= max(1, len(points) // 1000), f"{differ} queries found other counts than BVHTree's"
        rows.append({"reach_edges": edge_lengths, "pairs": int(result.offsets[-1]), "bvh": bvh, "ours": ours,
                     "ratio": bvh / ours, "nearest_first": sorted_ours, "nearest_first_ratio": bvh / sorted_ours,
                     "queries_differing": differ})
    return rows


def operator_row(repeat):
    """End to end: bpy.ops.closest_surface.snap of 100k vertices onto the 991k-triangle Suzanne."""
    blender_env.enable_from_source()
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    target = bpy.context.object
    target.name = "Target"
    target.modifiers.new("Subdivision", 'SUBSURF').levels = 5
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=316, y_subdivisions=316, size=2.5)
    source = bpy.context.object
    source.name = "Source"
    co = np.empty(len(source.data.vertices) * 3, dtype=np.float32)
    source.data.vertices.foreach_get("co", co)
    bpy.ops.ed.undo_push(message="benchmark start")
    vertices, triangles = blender_env.evaluated_arrays(target)
    world = co.reshape(-1, 3).astype(np.float64)
    tree = core.DEFAULT_STRUCTURE(vertices.astype(np.float64), triangles)

    def fresh_source():
        source.data.vertices.foreach_set("co", co)
        source.data.update()
        sys.modules[blender_env.MODULE].addon.scene.surface.clear_cache()
        bpy.ops.object.select_all(action='DESELECT')
        source.select_set(True)

    # The same runs for both sides, taking turns: one slow spell would otherwise decide the ratio.
    timed = taking_turns(repeat, {
        "build": lambda: core.DEFAULT_STRUCTURE(vertices.astype(np.float64), triangles),
        "query": lambda: tree.closest_points(world),
        "operator": lambda: bpy.ops.closest_surface.snap('EXEC_DEFAULT', True, target="Target"),
    }, prepare={"operator": fresh_source})
    (core_build, _), (core_query, _), (total, finished) = timed["build"], timed["query"], timed["operator"]
    assert finished == {'FINISHED'}, finished
    return {"source_vertices": len(world), "target_triangles": len(triangles), "operator_total": total,
            "core_build": core_build, "core_query": core_query, "ratio": total / (core_build + core_query)}


def overlay_row(repeat):
    """Per-frame cost of drawing the overlay offscreen for the 991k-triangle target."""
    blender_env.enable_from_source()
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x = scene.render.resolution_y = 4
    bpy.ops.object.camera_add(location=(0.0, -6.0, 0.0), rotation=(1.5708, 0.0, 0.0))
    camera = bpy.context.object
    scene.camera = camera
    bpy.ops.render.render()  # switches the GPU on in background mode
    bpy.ops.mesh.primitive_monkey_add()
    target = bpy.context.object
    target.modifiers.new("Subdivision", 'SUBSURF').levels = 5
    scene.closest_surface.target = target
    bpy.ops.closest_surface.build_tree()
    scene.closest_surface.show_overlay = True
    overlay = sys.modules[blender_env.MODULE].addon.ui.overlay
    first, _ = best_of(1, lambda: overlay.render_offscreen(scene, camera, 1280, 720))
    frame, _ = best_of(max(repeat, 5), lambda: overlay.render_offscreen(scene, camera, 1280, 720))
    return {"first_frame": first, "frame": frame, "note": overlay.note(),
            "settings": {"depth": scene.closest_surface.overlay_depth, "node_limit": scene.closest_surface.overlay_max_nodes}}


def memory_row(level, queries):
    """Peak memory of a fresh process that makes the mesh, builds the default structure,
    answers both query sets and refits: what one user job at this size costs."""
    child = subprocess.run([sys.executable, __file__, "--memory-child", str(level), "--queries", str(queries)],
                           check=True, capture_output=True, text=True)
    return json.loads(child.stdout.strip().splitlines()[-1])


def high_water_mb():
    """This process's peak resident memory. Not ru_maxrss: across fork and exec that
    keeps the parent's peak, /proc's VmHWM belongs to the new program alone."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_child(level, queries):
    before = high_water_mb()
    vertices, triangles = blender_env.suzanne(level)
    bpy.ops.wm.read_homefile(use_empty=True)  # Blender's copy of the mesh is not ours to count
    sets, _ = query_sets(vertices, triangles, queries, np.random.default_rng(0))
    structure = core.DEFAULT_STRUCTURE(vertices.astype(np.float64), triangles)
    for points in sets.values():
        structure.closest_points(points)
    structure.refit(vertices.astype(np.float64))
    peak = high_water_mb()
    print(json.dumps({"level": level, "triangles": int(len(triangles)), "structure": core.DEFAULT_STRUCTURE.__name__,
                      "peak_mb": peak, "after_import_mb": before}))


def agreement(rows, size):
    """Largest distance difference between structures, relative to the mesh size."""
    worst = 0.0
    for name in ("near", "spread"):
        arrays = [r[f"{name}_distances"] for r in rows]
        n = min(len(a) for a in arrays)
        for a in arrays[1:]:
            worst = max(worst, float(np.abs(a[:n] - arrays[0][:n]).max() / size))
    return worst


def print_table(results):
    header = (f"{'triangles':>9} {'structure':<15} {'build s':>8} {'x BVH':>6} {'near s':>7} {'x BVH':>6} {'spread s':>8} "
              f"{'x BVH':>6} {'refit/build':>11} {'B/tri (refit)':>13}")
    print(header)
    print("-" * len(header))
    for level in results["levels"]:
        bvh = level["rows"][0]
        for row in level["rows"]:
            def ratio(key):
                return f"{bvh[key] / row[key]:6.2f}" if row is not bvh else "      "
            subset = row.get("near_subset", results["queries"])
            note = "" if subset == results["queries"] else f"  (timed on {subset} queries, scaled to {results['queries']})"
            refit = f"{row['refit'] / row['build']:11.2f}" if "refit" in row else " " * 11
            memory = (f"{row['bytes_per_triangle']:7.0f} ({row['bytes_per_triangle_after_refit']:3.0f})"
                      if "bytes_per_triangle" in row else " " * 13)
            print(f"{level['triangles']:>9} {row['structure']:<15} {row['build']:8.3f} {ratio('build')} "
                  f"{row['near']:7.3f} {ratio('near')} {row['spread']:8.3f} {ratio('spread')} {refit} {memory}{note}")
    print("x BVH: how many times faster than BVHTree (above 1 is faster). B/tri: bytes per triangle held by the "
          "structure, and (in brackets) after a refit.")


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    names = [r["structure"] for r in results["levels"][0]["rows"]]
    for ax, key in zip(axes, ("build", "near", "spread")):
        for name in names:
            xs = [lv["triangles"] for lv in results["levels"] for r in lv["rows"] if r["structure"] == name]
            ys = [r[key] for lv in results["levels"] for r in lv["rows"] if r["structure"] == name]
            ax.loglog(xs, ys, marker="o", label=name, linestyle="--" if name == "BVHTree" else "-")
        ax.set_title({"build": "build", "near": "100k queries near the surface", "spread": "100k queries spread in the box"}[key])
        ax.set_xlabel("triangles")
        ax.set_ylabel("seconds")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def print_extras(results):
    """The threads, range, operator, overlay and memory figures, a line each."""
    for entry in results["levels"]:
        if "workers" in entry:
            w = entry["workers"]
            print(f"{entry['triangles']:>9} triangles: 2 threads {w['speedup']:.2f}x one thread (near queries)")
        for r in entry.get("range", []):
            print(f"{entry['triangles']:>9} triangles: within {r['reach_edges']:g} mean edge(s), {r['pairs'] / RANGE_QUERIES:.1f} "
                  f"pairs per query: {r['ours']:.3f} s ({r['nearest_first']:.3f} s nearest first) against "
                  f"BVHTree.find_nearest_range's {r['bvh']:.3f} s = {r['ratio']:.2f}x ({r['nearest_first_ratio']:.2f}x)")
    if "operator" in results:
        op = results["operator"]
        print(f"snap operator end to end: {op['operator_total']:.2f} s for {op['source_vertices']} vertices onto "
              f"{op['target_triangles']} triangles = {op['ratio']:.2f}x the core's build plus query")
    if "overlay" in results:
        ov = results["overlay"]
        print(f"overlay at 991k triangles, 1280x720 offscreen: first frame {ov['first_frame'] * 1000:.0f} ms "
              f"(builds the batches), then {ov['frame'] * 1000:.1f} ms per frame; {ov['note'] or 'all nodes shown'}")
    job = results["job_memory"]
    print(f"peak process memory: {results['peak_memory_mb']:.0f} MB for the whole benchmark; "
          f"{job['peak_mb']:.0f} MB for one job at {job['triangles']} triangles in its own process "
          f"(mesh from Blender, {job['structure']} build, both query sets, refit; {job['after_import_mb']:.0f} MB of it is bpy and numpy)")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5], help="Subdivision levels (0: 968 triangles, 5: 1M)")
    parser.add_argument("--structures", nargs="+", default=list(core.STRUCTURES), choices=list(core.STRUCTURES))
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    parser.add_argument("--quick", action="store_true", help="levels 0-3, 20k queries, one run: under a minute")
    parser.add_argument("--operator", action="store_true", help="also time bpy.ops.closest_surface.snap end to end at 991k")
    parser.add_argument("--workers", action="store_true", help="also measure two threads against one")
    parser.add_argument("--overlay", action="store_true", help="also time drawing the overlay at 991k triangles")
    parser.add_argument("--range", action="store_true",
                        help=f"also time within_distance against BVHTree.find_nearest_range ({RANGE_QUERIES} near queries)")
    parser.add_argument("--pair-budget", type=float, default=2e8,
                        help="(point, triangle) pairs the linear searches may test per row; they run on fewer queries")
    parser.add_argument("--output", type=Path, default=HERE / "results")
    parser.add_argument("--export", type=Path, metavar="DIR",
                        help="also write each level's mesh and query sets to DIR/suzanneN.npz (for peers.py, scale.py)")
    parser.add_argument("--export-only", action="store_true", help="with --export: write the meshes and stop")
    parser.add_argument("--memory-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child is not None:
        return memory_child(args.memory_child, args.queries)
    if args.quick:
        args.levels, args.queries, args.repeat = [lv for lv in args.levels if lv <= 3], 20_000, 1
        args.pair_budget = min(args.pair_budget, 5e6)
    rng = np.random.default_rng(0)
    results = {"machine": platform.platform(), "python": platform.python_version(), "numpy": np.__version__,
               "blender": bpy.app.version_string, "queries": args.queries, "repeat": args.repeat, "levels": []}
    for level in args.levels:
        vertices, triangles = blender_env.suzanne(level)
        queries, size = query_sets(vertices, triangles, args.queries, rng)
        if args.export:
            args.export.mkdir(parents=True, exist_ok=True)
            np.savez(args.export / f"suzanne{level}.npz", vertices=vertices, triangles=triangles, size=size, **queries)
            if args.export_only:
                continue
        rows = level_rows([core.STRUCTURES[name] for name in args.structures], vertices, triangles, queries,
                          args.repeat, size, args.pair_budget)
        print(f"  level {level} ({len(triangles)} triangles) done", file=sys.stderr)
        entry = {"level": level, "triangles": int(len(triangles)), "mesh_size": size,
                 "agreement_between_structures": agreement(rows[1:], size), "rows": rows}
        if args.workers:
            entry["workers"] = workers_rows(core.DEFAULT_STRUCTURE, vertices, triangles, queries["near"], args.repeat)
        if args.range:
            entry["range"] = range_rows(core.DEFAULT_STRUCTURE, vertices, triangles, queries["near"], args.repeat)
        for row in rows[1:]:
            for key in ("near", "spread"):
                assert row[f"{key}_error_vs_bvh"] < 1e-5, f"{row['structure']} disagrees with BVHTree on {key}"
                row.pop(f"{key}_distances")
        assert entry["agreement_between_structures"] < 1e-12, "structures disagree with each other"
        results["levels"].append(entry)
    if args.export_only:
        return
    if args.operator:
        results["operator"] = operator_row(max(1, min(args.repeat, 3)))
    if args.overlay:
        results["overlay"] = overlay_row(args.repeat)
    results["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    results["job_memory"] = memory_row(max(args.levels), args.queries)
    print_table(results)
    print_extras(results)
    args.output.mkdir(parents=True, exist_ok=True)
    stem = "quick" if args.quick else "full"
    (args.output / f"{stem}.json").write_text(json.dumps(results, indent=2))
    plot(results, args.output / f"{stem}.png")
    print(f"wrote {args.output / (stem + '.json')} and {args.output / (stem + '.png')}")


if __name__ == "__main__":
    main()
