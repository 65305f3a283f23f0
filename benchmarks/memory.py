"""Memory over repeated calls: a script measures a large source many times.

A grid of about 500k vertices is measured against subdivided Suzanne (62k triangles)
``--calls`` times, from a script (no undo steps) and then as undo steps
(``'EXEC_DEFAULT', True``, as a click in the UI records them). The process's resident
memory (``VmRSS``) is read before and after each call; the script prints where it
started, its highest and where it ended per mode, and every 25 calls what the add-on
keeps for undo (the rest of the growth with undo steps is Blender's own undo memory,
bounded by its Undo Steps preference), and writes them as JSON.

Usage: python benchmarks/memory.py [--calls 100] [--subdivisions 706] [--output FILE]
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


def resident_mb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def scene(subdivisions):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.ed.undo_push(message="start")  # undo on, as in the UI
    bpy.ops.mesh.primitive_monkey_add()
    target = bpy.context.object
    target.name = "Target"
    target.modifiers.new("Subdivision", 'SUBSURF').levels = 3
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=subdivisions, y_subdivisions=subdivisions, size=2.5)
    source = bpy.context.object
    source.name = "Source"
    return len(source.data.vertices)


def run(calls, undo):
    undo_state = sys.modules[blender_env.MODULE].addon.state.undo_state
    figures = [resident_mb()]
    checkpoints = {}
    start = time.perf_counter()
    for number in range(1, calls + 1):
        call = (('EXEC_DEFAULT', True) if undo else ())
        assert bpy.ops.closest_surface.measure(*call, target="Target", source="Source", use_heatmap=True) == {'FINISHED'}
        figures.append(resident_mb())
        if number % 25 == 0 or number == 1:
            # What the add-on keeps for undo; the rest is Blender's own undo steps.
            checkpoints[number] = {"resident_mb": figures[-1], "kept_for_undo_mb": undo_state.history_bytes() / 2**20}
    return {"start_mb": figures[0], "peak_mb": max(figures), "end_mb": figures[-1], "checkpoints": checkpoints,
            "seconds_per_call": (time.perf_counter() - start) / calls}


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100)
    parser.add_argument("--subdivisions", type=int, default=706, help="grid subdivisions per side (706: 500k vertices)")
    parser.add_argument("--output", type=Path, default=HERE / "results" / "memory.json")
    args = parser.parse_args(argv)
    blender_env.enable_from_source()
    vertices = scene(args.subdivisions)
    results = {"vertices": vertices, "calls": args.calls}
    for name, undo in (("script", False), ("undo_steps", True)):
        results[name] = run(args.calls, undo)
        figures = results[name]
        print(f"{name:>10}: {vertices} vertices x {args.calls} calls: start {figures['start_mb']:.0f} MB, "
              f"peak {figures['peak_mb']:.0f} MB, end {figures['end_mb']:.0f} MB, "
              f"{figures['seconds_per_call']:.2f} s a call", flush=True)
        for number, point in figures["checkpoints"].items():
            print(f"{'':>12}after {number:3d} calls: {point['resident_mb']:.0f} MB resident, "
                  f"{point['kept_for_undo_mb']:.0f} MB kept by the add-on for undo", flush=True)
    args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
