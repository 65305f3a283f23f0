"""Regenerate tests/core/data/suzanne_level2.npz: Blender's Suzanne with two Subdivision levels,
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
    import bpy  # noqa: F401  (Blender first)
    import numpy as np

    co, tris = blender_env.suzanne(2)
    out = ROOT / "tests" / "core" / "data" / "suzanne_level2.npz"
    np.savez_compressed(out, vertices=co, triangles=tris)
    print(out)


if __name__ == "__main__":
    main()
