"""Run Closest Surface's command line with the bpy wheel, for users without a Blender binary.

    python tools/blender.py -b scene.blend -c closest_surface COMMAND [options]

takes the same arguments as ``blender -b scene.blend -c closest_surface ...``: it opens
the scene in the wheel's Blender with the extension enabled from this source tree (in a
temporary user profile) and runs the same command handler.
"""

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_env  # noqa: E402

USAGE = "usage: python tools/blender.py [-b] [scene.blend] -c closest_surface COMMAND [options]"


def main(argv):
    if "-c" not in argv and "--command" not in argv:
        print(USAGE, file=sys.stderr)
        return 2
    at = argv.index("-c") if "-c" in argv else argv.index("--command")
    before, command = argv[:at], argv[at + 1:]
    files = [a for a in before if a not in ("-b", "--background")]
    if any(f.startswith("-") for f in files) or len(files) > 1:
        print(f"{USAGE}\nunknown arguments before -c: {' '.join(files)}", file=sys.stderr)
        return 2
    if not command or command[0] != "closest_surface":
        print(f"{USAGE}\nthe only command here is closest_surface", file=sys.stderr)
        return 2
    if files and not os.path.isfile(files[0]):
        print(f"no such .blend file: {files[0]}", file=sys.stderr)
        return 2
    blender_env.isolate_profile()
    import bpy

    blender_env.enable_from_source()
    if files:
        try:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(files[0]))
        except RuntimeError as error:  # not a .blend, or damaged: Blender's own words
            print(f"cannot open {files[0]}: {str(error).removeprefix('Error: ').strip()}", file=sys.stderr)
            return 2
    addon = sys.modules[blender_env.MODULE].addon
    return addon.ui.command_line.run(command[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
