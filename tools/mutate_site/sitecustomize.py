"""Imported at start-up by the Blender processes tests launch during ``make
mutate-addon``'s first pass (``tools/mutate_children.py`` puts this folder on their
path): at exit, write the functions mutmut saw this process reach to the parent's folder."""

import atexit
import os
import sys


def _write_hits():
    folder = os.environ.get("MUTATE_CHILD_HITS")
    if folder and "mutmut.state" in sys.modules:
        names = sys.modules["mutmut.state"].state()._stats
        with open(os.path.join(folder, f"{os.getpid()}.hits"), "w") as f:
            f.write("\n".join(sorted(names)))


atexit.register(_write_hits)
