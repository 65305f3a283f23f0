"""Regenerate tests/data/suzanne_level2.npz: Blender's Suzanne with two Subdivision levels,
evaluated by the bpy wheel (the core tests use it without needing Blender).

Usage: python tools/make_test_data.py
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    blender_env.isolate_profile()
    import bpy
    import numpy as np

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    obj = bpy.context.object
    obj.modifiers.new("Subdivision", 'SUBSURF').levels = 2
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    evaluated.to_mesh_clear()
    out = ROOT / "tests" / "data" / "suzanne_level2.npz"
    np.savez_compressed(out, vertices=co.reshape(-1, 3), triangles=tris.reshape(-1, 3))
    print(out)


if __name__ == "__main__":
    main()
