"""Headless use: ``blender -b scene.blend -c closest_surface COMMAND [options]``.

The same arguments work through ``python tools/blender.py`` with the bpy wheel. Each
command runs the matching operator, so results, reports and errors are the ones the
UI gives; ``--json`` writes the details, ``--save`` the changed scene.
"""

import argparse
import json
import os
import sys
from pathlib import Path

import bpy

from .. import core
from . import operator_base, progress

COMMAND_ID = "closest_surface"
_handle = None


def _parser():
    parser = argparse.ArgumentParser(
        prog=f"blender -b scene.blend -c {COMMAND_ID}",
        description="Exact closest points on mesh surfaces: build, snap, measure, align.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name, help_text):
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.add_argument("--target", default="", help="target object: a mesh, curve, surface, text, metaball or point cloud (default: the scene's panel setting)")
        sub.add_argument("--target-collection", default="", help="use every object that can be a target in this collection")
        sub.add_argument("--element", choices=["faces", "edges", "points"],
                         help="what of the target to search (default: the panel setting, faces in a new scene)")
        sub.add_argument("--structure", default="PANEL", choices=["PANEL", *core.STRUCTURES], help="search structure")
        sub.add_argument("--leaf-size", type=_positive_int, default=0, help="items per leaf (default: panel setting)")
        sub.add_argument("--threads", type=_positive_int, help="threads searching blocks of points at once")
        sub.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")
        sub.add_argument("--save", metavar="FILE", help="save the scene to FILE afterwards")
        return sub

    command("build", "build the search structure over the target and report it")
    snap = command("snap", "move the source's vertices onto the target surface")
    snap.add_argument("--source", default="", help="mesh, point cloud or curves object to move (default: the selected objects)")
    snap.add_argument("--vertex-group", default="", help="only move this vertex group, weighted")
    snap.add_argument("--offset", type=float, default=0.0, help="distance to keep along the surface normal")
    snap.add_argument("--max-distance", type=_non_negative, help="leave vertices farther than this")
    snap.add_argument("--influence", type=_fraction, default=1.0, help="fraction of the way to move, 0 to 1")
    snap.add_argument("--facing", action="store_true", help="ignore target faces pointing away from the vertex normal")
    measure = command("measure", "measure distances from the source's vertices to the target")
    measure.add_argument("--source", default="", help="mesh, point cloud or curves object to measure (default: the selected objects)")
    measure.add_argument("--max-distance", type=_non_negative, help="count vertices beyond this separately")
    measure.add_argument("--signed", action="store_true", help="signed distances: negative inside the target")
    measure.add_argument("--winding-number", action="store_true",
                         help="decide inside by the winding number (open meshes, holes); implies --signed")
    measure.add_argument("--hausdorff", action="store_true", help="also the two-way Hausdorff distance")
    measure.add_argument("--hausdorff-subdivisions", type=_positive_int, default=1, metavar="N",
                         help="samples for --hausdorff: vertices, centroids and a lattice cutting each triangle "
                         "into N*N (default 1: none); the JSON gives the surfaces' own distance's upper bound")
    measure.add_argument("--heatmap", action="store_true", help="colour the source's vertices by distance")
    measure.add_argument("--range", nargs=2, type=float, metavar=("LOW", "HIGH"), help="fixed heatmap range")
    measure.add_argument("--tolerance", type=_non_negative, help="select the vertices farther than this")
    measure.add_argument("--store-closest", action="store_true",
                         help="also store each vertex's closest point (object space) in the 'surface_closest' attribute")
    measure.add_argument("--csv", metavar="FILE", help="write per-vertex distances as CSV (and a JSON summary beside it)")
    measure.add_argument("--legend", metavar="FILE", help="write the heatmap legend and histogram as PNG")
    cursor = command("cursor", "move the 3D cursor onto the target surface")
    cursor.add_argument("--offset", type=float, default=0.0, help="distance to keep along the surface normal")
    cursor.add_argument("--align-normal", action="store_true", help="also turn the cursor's Z axis along the surface normal")
    origins = command("origins", "move the selected objects' origins onto the target surface")
    origins.add_argument("--offset", type=float, default=0.0, help="distance to keep along the surface normal")
    origins.add_argument("--max-distance", type=_non_negative, help="leave objects farther than this")
    origins.add_argument("--align-normal", action="store_true", help="also turn each object's Z axis along the surface normal")
    align = command("align", "move the source object onto the target surface by ICP (its transform)")
    align.add_argument("--source", default="", help="object to move (default: the active object)")
    align.add_argument("--method", default="point_to_plane", choices=["point_to_plane", "point_to_point"])
    align.add_argument("--scale", action="store_true", help="also fit a uniform scale (point_to_point)")
    align.add_argument("--max-distance", type=_non_negative, help="ignore pairs farther apart than this")
    align.add_argument("--overlap", type=_fraction, default=1.0, help="use this fraction of the closest pairs (trimming)")
    align.add_argument("--iterations", type=_positive_int, default=100)
    align.add_argument("--coarse", action="store_true", help="start from principal axes (large misalignments)")
    return parser


def _positive_int(text):
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text}")
    return value


def _non_negative(text):
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def _fraction(text):
    value = float(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1, got {text}")
    return value


def _operator_call(args):
    common = {"target": args.target, "target_collection": args.target_collection,
              "target_element": args.element.upper() if args.element else 'PANEL',
              "structure": args.structure, "leaf_size": args.leaf_size}
    limit = getattr(args, "max_distance", None)
    if limit is not None:
        common.update(use_max_distance=True, max_distance=limit)
    if args.command == "build":
        return bpy.ops.closest_surface.build_tree, common
    if args.command == "snap":
        return bpy.ops.closest_surface.snap, dict(
            common, source=args.source, vertex_group=args.vertex_group, offset=args.offset,
            influence=args.influence, use_facing=args.facing,
        )
    if args.command == "measure":
        options = dict(common, source=args.source, use_signed=args.signed or args.winding_number,
                       sign_method='winding_number' if args.winding_number else 'pseudonormal',
                       use_hausdorff=args.hausdorff, hausdorff_subdivisions=args.hausdorff_subdivisions,
                       use_heatmap=args.heatmap or bool(args.legend),
                       use_store_closest=args.store_closest)
        if args.range:
            options.update(heatmap_range='FIXED', heatmap_min=args.range[0], heatmap_max=args.range[1])
        if args.tolerance is not None:
            options.update(use_select_beyond=True, tolerance=args.tolerance)
        return bpy.ops.closest_surface.measure, options
    if args.command == "align":
        return bpy.ops.closest_surface.align, dict(
            common, source=args.source, method=args.method, use_scale=args.scale, overlap=args.overlap,
            iterations=args.iterations, use_principal_axes=args.coarse,
        )
    if args.command == "cursor":
        return bpy.ops.closest_surface.snap_cursor, dict(common, offset=args.offset, use_align_normal=args.align_normal)
    return bpy.ops.closest_surface.snap_origins, dict(common, offset=args.offset, use_align_normal=args.align_normal)


def run(argv):
    """Run one command; returns the process exit status (0 success, 1 failure, 2 bad arguments)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as stop:
        return int(stop.code or 0)
    problem = _unwritable_output(args)
    if problem:  # before the work, which may take minutes, not after it
        print(f"closest_surface {args.command}: {problem}", file=sys.stderr)
        return 2
    operator, options = _operator_call(args)
    if args.threads:
        bpy.context.scene.closest_surface.threads = args.threads
    progress.command_line = True
    try:
        operator(**options)
    except RuntimeError as error:
        print(f"closest_surface {args.command}: {str(error).removeprefix('Error: ').strip()}", file=sys.stderr)
        return 1
    finally:
        progress.command_line = False
    result = dict(operator_base.last_result, command=args.command)
    print(result["message"])
    if args.json:
        try:
            with open(bpy.path.abspath(args.json), "w", encoding="utf-8") as f:
                json.dump(result, f, indent=2)
        except OSError as error:
            print(f"closest_surface: cannot write --json {args.json}: {error.strerror}", file=sys.stderr)
            return 1
    for write in (_write_csv, _write_legend):
        status = write(args)
        if status:
            return status
    if args.save:
        try:
            bpy.ops.wm.save_as_mainfile(filepath=bpy.path.abspath(args.save))
        except RuntimeError as error:
            print(f"closest_surface: cannot --save {args.save}: {error}", file=sys.stderr)
            return 1
    return 0


def _unwritable_output(args):
    """Why one of the output files cannot be written (its folder is missing or read-only), or None."""
    for option in ("json", "csv", "legend", "save"):
        path = getattr(args, option, None)
        if not path:
            continue
        folder = Path(bpy.path.abspath(path)).parent
        if not folder.is_dir():
            return f"cannot write --{option} {path}: the folder {folder} does not exist"
        if not os.access(folder, os.W_OK):
            return f"cannot write --{option} {path}: the folder {folder} is not writable"
    return None


def _write_csv(args):
    if not getattr(args, "csv", None):
        return 0
    from .measure import write_measurement

    try:
        for path in write_measurement(bpy.path.abspath(args.csv)):
            print(f"wrote {path}")
    except OSError as error:
        print(f"closest_surface: cannot write --csv {args.csv}: {error.strerror}", file=sys.stderr)
        return 1
    return 0


def _write_legend(args):
    if not getattr(args, "legend", None):
        return 0
    from . import legend

    from .offscreen import enable_gpu

    try:
        enable_gpu(bpy.context.scene)
        pixels = legend.render_offscreen(legend.current())
    except Exception as error:  # noqa: BLE001 - no GPU: say so and fail
        print(f"closest_surface: cannot draw --legend without (software) OpenGL: {error}", file=sys.stderr)
        return 1
    image = bpy.data.images.new("closest_surface_legend", pixels.shape[1], pixels.shape[0], alpha=True)
    try:
        image.pixels.foreach_set(pixels.ravel())
        image.filepath_raw = bpy.path.abspath(args.legend)
        image.file_format = 'PNG'
        image.save()
    except RuntimeError as error:
        print(f"closest_surface: cannot write --legend {args.legend}: {error}", file=sys.stderr)
        return 1
    finally:
        bpy.data.images.remove(image)
    print(f"wrote {args.legend}")
    return 0


def register():
    global _handle
    _handle = bpy.utils.register_cli_command(COMMAND_ID, run)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
