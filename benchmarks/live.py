"""Live measurement's update cost: what one update takes after an edit, against a
million-triangle target (Suzanne subdivided to 991k triangles), for sources of 10k and
100k vertices.

Each update is what Live's timer runs after Blender's depsgraph update (``run_pending``),
timed from the edit's depsgraph evaluation to the distances written, for: a few source
vertices moved; the source object moved; 1% of the target's vertices moved (a sculpt
stroke: the tree is refitted); the target object moved (the queries move, no refit);
and the update the tool's own write causes (the points are read and found unchanged).
The median of ``--repeats`` is given for each.

Usage: python benchmarks/live.py [--repeats 5] [--output benchmarks/results/live.json]
"""

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tools"))
import blender_env  # noqa: E402

blender_env.isolate_profile()
import bpy  # noqa: E402
import numpy as np  # noqa: E402


def scene(source_vertices):
    target = blender_env.subdivided_suzanne(5)
    side = int(round(np.sqrt(source_vertices))) - 1
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=side, y_subdivisions=side, size=2.4, location=(0.0, 0.0, 0.1))
    source = bpy.context.object
    source.name = "Source"
    return target, source


def timed_update(live, edit):
    """Seconds from an edit through the depsgraph's evaluation to the live update's end."""
    start = time.perf_counter()
    edit()
    bpy.context.view_layer.update()
    assert live.pending()
    measured = live.run_pending()
    return time.perf_counter() - start, measured


def run(source_vertices, repeats):
    addon = sys.modules[blender_env.MODULE].addon
    live = addon.ui.live
    addon.scene.surface.clear_cache()
    target, source = scene(source_vertices)
    assert bpy.ops.closest_surface.measure(target="Target", source="Source") == {'FINISHED'}
    bpy.context.scene.closest_surface.live_measure = True
    live.run_pending()
    rng = np.random.default_rng(1)
    count = len(target.data.vertices)
    chosen = rng.choice(count, count // 100, replace=False)

    def move_source_vertices():
        for index in range(0, 50, 5):
            source.data.vertices[index].co.z += 0.01
        source.data.update()

    def move_source():
        source.location.x += 0.01

    def stroke():
        co = np.empty(count * 3, dtype=np.float32)
        target.data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
        co[chosen] += 0.002
        target.data.vertices.foreach_set("co", co.ravel())
        target.data.update()

    def move_target():
        target.location.y += 0.01

    results = {"source_vertices": len(source.data.vertices), "target_triangles": _triangles(target)}
    surface = addon.scene.surface
    for name, edit, expected in (("source_vertices_moved", move_source_vertices, True),
                                 ("source_moved", move_source, True),
                                 ("target_stroke_1pct", stroke, True),
                                 ("target_moved", move_target, True),
                                 ("own_write", lambda: None, False)):
        times = []
        for _ in range(repeats):
            if name == "own_write":  # the write an update makes is an update in its turn
                move_source()
                bpy.context.view_layer.update()
                live.run_pending()
            seconds, measured = timed_update(live, edit)
            assert measured == expected, name
            times.append(seconds)
        results[name] = {"median_ms": 1000 * float(np.median(times)), "updates": surface.cached_surface("Target").update}
        print(f"{results['source_vertices']:>7} vertices, {results['target_triangles']} triangles: {name:>22} "
              f"{results[name]['median_ms']:7.1f} ms (target {results[name]['updates']})", flush=True)
    bpy.context.scene.closest_surface.live_measure = False
    return results


def _triangles(obj):
    mesh = obj.data
    mesh.calc_loop_triangles()
    return len(mesh.loop_triangles)


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", type=Path, default=HERE / "results" / "live.json")
    args = parser.parse_args(argv)
    blender_env.enable_from_source()
    results = [run(vertices, args.repeats) for vertices in (10_000, 100_000)]
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
