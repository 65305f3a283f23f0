"""Build dist/closest_surface-<version>.zip with Blender's own extension builder.

Usage: python tools/build_dist.py [--output DIR]   (with the bpy wheel installed)
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build(output):
    import bpy  # noqa: F401  (makes Blender's bundled modules importable)
    from bl_pkg import bl_extension_cli

    output = Path(output).resolve()
    output.mkdir(parents=True, exist_ok=True)
    if bl_extension_cli.cli_extension_handler(["validate", str(ROOT)]) != 0:
        raise SystemExit("blender_manifest.toml did not validate (see the message above)")
    status = bl_extension_cli.cli_extension_handler(["build", "--source-dir", str(ROOT), "--output-dir", str(output)])
    if status != 0:
        raise SystemExit(f"Blender's extension builder failed with status {status}")
    version = _manifest_version()
    zip_path = output / f"closest_surface-{version}.zip"
    if not zip_path.exists():
        raise SystemExit(f"expected {zip_path} after the build")
    return zip_path


def _manifest_version():
    import tomllib

    with open(ROOT / "blender_manifest.toml", "rb") as f:
        return tomllib.load(f)["version"]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--output", default=str(ROOT / "dist"))
    print(build(parser.parse_args().output))
    sys.exit(0)
