"""Headless use: ``blender -b scene.blend -c closest_surface COMMAND [options]``.

The same arguments work through ``python tools/blender.py`` with the bpy wheel. Each
command runs the matching operator, so results, reports and errors are the ones the
UI gives; ``--json`` writes the details, ``--save`` the changed scene.
"""

import argparse
import glob
import math
import sys
from pathlib import Path

import bpy
import numpy as np

from ... import core
from ..common import UserError
from ..scene import file_inputs, output_files
from ..state import results
from . import report

COMMAND_ID = "closest_surface"
_handle = None


def _parser():
    parser = argparse.ArgumentParser(
        prog=f"blender -b scene.blend -c {COMMAND_ID}",
        description="Exact closest points on mesh surfaces: build, snap, measure, align.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _command(commands, "build", "build the search structure over the target and report it")
    _snap_arguments(_command(commands, "snap", "move the source's vertices onto the target surface"))
    _measure_arguments(_command(commands, "measure", "measure distances from the source's vertices to the target"))
    _placing_arguments(_command(commands, "cursor", "move the 3D cursor onto the target surface"),
                       _command(commands, "origins", "move the selected objects' origins onto the target surface"))
    _align_arguments(_command(commands, "align", "move the source object onto the target surface by ICP (its transform)"))
    return parser


def _command(commands, name, help_text):
    """A subcommand with the options every command takes."""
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
    sub.add_argument("--overwrite-newer", action="store_true",
                     help="let --save overwrite a scene saved by a newer Blender (refused otherwise)")
    return sub


def _file_arguments(sub, sources=True):
    """Options reading the target (and sources) from files."""
    sub.add_argument("--target-file", metavar="FILE", help="read the target from FILE (PLY, OBJ, STL, glTF)")
    if sources:
        sub.add_argument("--source-file", action="append", default=[], metavar="FILE",
                         help="read a source from FILE (PLY, OBJ, STL, glTF; repeat it, or give a glob)")
    sub.add_argument("--import-scale", type=_positive_float, default=1.0, metavar="S",
                     help="scale what the files hold by S (say 0.001 for millimetres in a metre scene)")
    sub.add_argument("--forward", choices=file_inputs.AXES, help="the files' forward axis (PLY, OBJ, STL)")
    sub.add_argument("--up", choices=file_inputs.AXES, help="the files' up axis (PLY, OBJ, STL)")


def _snap_arguments(snap):
    snap.add_argument("--source", default="", help="mesh, point cloud or curves object to move (default: the selected objects)")
    snap.add_argument("--objects", nargs="+", metavar="NAME",
                      help="select these objects first and move their vertices (instead of the selection saved in the file)")
    snap.add_argument("--vertex-group", default="", help="only move this vertex group, weighted")
    snap.add_argument("--offset", type=_finite, default=0.0, help="distance to keep along the surface normal")
    snap.add_argument("--max-distance", type=_non_negative, help="leave vertices farther than this")
    snap.add_argument("--influence", type=_fraction, default=1.0, help="fraction of the way to move, 0 to 1")
    snap.add_argument("--facing", action="store_true", help="ignore target faces pointing away from the vertex normal")
    _file_arguments(snap)


def _measure_arguments(measure):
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
    measure.add_argument("--range", nargs=2, type=_finite, metavar=("LOW", "HIGH"), help="fixed heatmap range")
    measure.add_argument("--tolerance", type=_non_negative, help="select the vertices farther than this")
    measure.add_argument("--store-offset", action="store_true",
                         help="also store each vertex's offset from its closest point, X, Y, Z in world axes (the "
                         "CSV's dx, dy, dz), in the 'surface_offset' attribute")
    measure.add_argument("--store-closest", action="store_true",
                         help="also store each vertex's closest point (object space) in the 'surface_closest' attribute")
    measure.add_argument("--csv", metavar="FILE", help="write per-vertex distances as CSV (and a JSON summary beside it)")
    measure.add_argument("--legend", metavar="FILE", help="write the heatmap legend and histogram as PNG")
    measure.add_argument("--report", metavar="FILE", help="write one self-contained HTML page: the heatmap from the front, "
                         "side and top with the worst spots marked, the legend, statistics, worst spots, inputs and check")
    _file_arguments(measure)
    measure.add_argument("--worst", type=_non_negative_int, default=0, metavar="N",
                         help="list the N largest deviations, one per place, with where they are")
    measure.add_argument("--worst-radius", type=_non_negative, default=0.0, metavar="R",
                         help="the neighbourhood one worst spot stands for (default: 2%% of the points' extent)")
    measure.add_argument("--bands", default="", metavar="TOL,TOL,...",
                         help="count the points within each of these distances (scene units, as 0.1,0.5,1 or 1mm,5mm)")
    measure.add_argument("--fail-above", type=_non_negative, metavar="TOL",
                         help=f"exit with status {FAILED_CHECK} when a distance is above TOL (after every report is written)")
    measure.add_argument("--fail-below", type=_finite, metavar="VALUE",
                         help=f"with --signed: exit with status {FAILED_CHECK} when a signed distance is below VALUE "
                         "(inside by more than -VALUE)")
    measure.add_argument("--fail-fraction", type=_fraction, default=0.0, metavar="F",
                         help="fail only when more than this fraction of the points is beyond the tolerance (default 0)")
    measure.add_argument("--frames", type=_frame_range, metavar="START:END[:STEP]",
                         help="measure at every frame from START to END (included) by STEP: each frame's statistics "
                         "go to the JSON and, with --csv, to FILE_frames.csv; the stored distances, CSV rows, gates "
                         "and report take each point's worst over the frames (signed: its smallest)")
    measure.add_argument("--store-frames", metavar="FILE",
                         help="with --frames: write every frame's per-vertex distances to FILE (numpy .npz: frames, "
                         "distances (frames x points), sources, source, index)")


def _placing_arguments(cursor, origins):
    cursor.add_argument("--offset", type=_finite, default=0.0, help="distance to keep along the surface normal")
    cursor.add_argument("--align-normal", action="store_true", help="also turn the cursor's Z axis along the surface normal")
    origins.add_argument("--objects", nargs="+", metavar="NAME",
                         help="the objects to move (instead of the selection saved in the file)")
    origins.add_argument("--offset", type=_finite, default=0.0, help="distance to keep along the surface normal")
    origins.add_argument("--max-distance", type=_non_negative, help="leave objects farther than this")
    origins.add_argument("--align-normal", action="store_true", help="also turn each object's Z axis along the surface normal")


def _align_arguments(align):
    align.add_argument("--source", default="", help="object to move (default: the active object)")
    align.add_argument("--method", default="point_to_plane", choices=["point_to_plane", "point_to_point"])
    align.add_argument("--scale", action="store_true", help="also fit a uniform scale (point_to_point)")
    align.add_argument("--max-distance", type=_non_negative, help="ignore pairs farther apart than this")
    align.add_argument("--overlap", type=_fraction, default=1.0, help="use this fraction of the closest pairs (trimming)")
    align.add_argument("--iterations", type=_positive_int, default=100)
    align.add_argument("--coarse", action="store_true", help="start from principal axes (large misalignments)")
    _file_arguments(align)


def _ranged(convert, check, words):
    """An argparse type: ``convert`` the text, then refuse NaN, infinity and values that
    fail ``check``, saying what is wanted (``words``)."""
    def parse(text):
        value = convert(text)
        if not (math.isfinite(value) and check(value)):
            raise argparse.ArgumentTypeError(f"must be {words}, got {text}")
        return value

    parse.__name__ = convert.__name__  # argparse's "invalid float value: 'x'"
    return parse


_positive_int = _ranged(int, lambda v: v >= 1, "a whole number >= 1")
_non_negative_int = _ranged(int, lambda v: v >= 0, "a whole number >= 0")
_finite = _ranged(float, lambda v: True, "a finite number")
_non_negative = _ranged(float, lambda v: v >= 0, "a number >= 0")
_positive_float = _ranged(float, lambda v: v > 0, "a number > 0")
_fraction = _ranged(float, lambda v: 0 <= v <= 1, "between 0 and 1")


def _frame_range(text):
    """``START:END[:STEP]`` as (start, end, step), whole numbers, END >= START, STEP >= 1."""
    parts = text.split(":")
    try:
        numbers = [int(part) for part in parts]
    except ValueError:
        numbers = []
    if len(numbers) not in (2, 3) or numbers[1] < numbers[0] or (len(numbers) == 3 and numbers[2] < 1):
        raise argparse.ArgumentTypeError(f"must be START:END or START:END:STEP, whole numbers with END >= START and "
                                         f"STEP >= 1, as 1:250 or 1:250:5; got {text}")
    return numbers[0], numbers[1], numbers[2] if len(numbers) == 3 else 1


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
        options = dict(common, source=args.source, use_signed=args.signed or args.winding_number, bands=args.bands,
                       worst_count=args.worst, worst_radius=args.worst_radius,
                       sign_method='winding_number' if args.winding_number else 'pseudonormal',
                       use_hausdorff=args.hausdorff, hausdorff_subdivisions=args.hausdorff_subdivisions,
                       use_heatmap=args.heatmap or bool(args.legend) or bool(args.report),
                       use_store_closest=args.store_closest, use_store_offset=args.store_offset)
        if args.range:
            options.update(heatmap_range='FIXED', heatmap_min=args.range[0], heatmap_max=args.range[1])
        if args.tolerance is not None:
            options.update(use_select_beyond=True, tolerance=args.tolerance)
        if args.frames:
            options.update(use_frame_range=True, frame_start=args.frames[0], frame_end=args.frames[1],
                           frame_step=args.frames[2], use_keep_frames=bool(args.store_frames))
        return bpy.ops.closest_surface.measure, options
    if args.command == "align":
        return bpy.ops.closest_surface.align, dict(
            common, source=args.source, method=args.method, use_scale=args.scale, overlap=args.overlap,
            iterations=args.iterations, use_principal_axes=args.coarse,
        )
    if args.command == "cursor":
        return bpy.ops.closest_surface.snap_cursor, dict(common, offset=args.offset, use_align_normal=args.align_normal)
    return bpy.ops.closest_surface.snap_origins, dict(common, offset=args.offset, use_align_normal=args.align_normal)


# Exit statuses: success, a failure during the work, bad arguments or inputs, and a
# measurement beyond --fail-above or --fail-below.
OK, FAILED, BAD_INPUT, FAILED_CHECK = 0, 1, 2, 3
_OUTPUTS = ("json", "csv", "store_frames", "legend", "report", "save")


class _Stop(Exception):
    """Ends a command early with ``status`` and its message (for stderr and the --json record)."""

    def __init__(self, status, message):
        super().__init__(message)
        self.status = status


def run(argv):
    """Run one command; returns the process exit status (0 success, 1 a failure during the
    work, 2 bad arguments or inputs, 3 a measurement beyond --fail-above or --fail-below,
    after every report is written). Errors go to stderr and, with --json, into an error record."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as stop:
        return int(stop.code or 0)
    args.argv = [str(a) for a in argv]
    paths = {}
    try:
        paths = _output_paths(args)
        if getattr(args, "fail_below", None) is not None and not args.signed and not args.winding_number:
            raise _Stop(BAD_INPUT, "--fail-below needs --signed (or --winding-number): unsigned distances are never negative")
        if getattr(args, "store_frames", None) and not args.frames:
            raise _Stop(BAD_INPUT, "--store-frames needs --frames START:END: it keeps each frame's distances")
        check = _run_checked(args, paths)
    except _Stop as stop:
        print(f"closest_surface {args.command}: {stop}", file=sys.stderr)
        if "json" in paths:
            record = output_files.summary_record({"status": "error", "exit_status": stop.status, "error": str(stop)},
                                                 command=args.command)
            try:
                output_files.write_summary(paths["json"], record)
            except OSError as error:
                print(f"closest_surface: cannot write --json {args.json}: {error.strerror}", file=sys.stderr)
        return stop.status
    if check is not None and not check["passed"]:  # every report is written, the gate closed
        print(f"closest_surface {args.command}: {check['message']}", file=sys.stderr)
        return FAILED_CHECK
    return OK


def _gate(args):
    """The pass/fail check of ``--fail-above`` / ``--fail-below``, or None without them:
    ``{"passed", "message", "above", "below"}``, failed when more than ``--fail-fraction``
    of the measured points lie beyond a tolerance (and at least one does)."""
    above, below = getattr(args, "fail_above", None), getattr(args, "fail_below", None)
    if above is None and below is None:
        return None
    from ..operators.measure import last_measurement

    distances = np.concatenate([row.distances for row in last_measurement["rows"]])
    check = {"passed": True, "message": "check passed", "fail_fraction": args.fail_fraction}
    for key, limit, beyond in (("above", above, distances > above if above is not None else None),
                               ("below", below, distances < below if below is not None else None)):
        if beyond is None:
            continue
        share = float(beyond.mean()) if len(beyond) else 0.0
        check[key] = {"limit": limit, "count": int(beyond.sum()), "fraction": share}
        if beyond.any() and share > args.fail_fraction and check["passed"]:
            check.update(passed=False, message=f"check failed: {int(beyond.sum())} of {len(beyond)} points "
                         f"({share:.2%}) are {key} {limit:g}, more than --fail-fraction {args.fail_fraction:g} allows")
    return check


def _flag(option):
    """The command-line flag of an ``args`` attribute: ``store_frames`` is ``--store-frames``."""
    return "--" + option.replace("_", "-")


def _output_paths(args):
    """Each output option's absolute path, checked (folder there and writable, no two the
    same file) before the work, which may take minutes."""
    paths = {}
    for option in _OUTPUTS:
        path = getattr(args, option, None)
        if not path:
            continue
        try:
            paths[option] = output_files.output_path(path, _flag(option))
        except UserError as error:
            raise _Stop(BAD_INPUT, str(error)) from None
    named = {}
    for option, path in paths.items():
        if path in named:
            raise _Stop(BAD_INPUT, f"{_flag(named[path])} and {_flag(option)} name the same file {path}: give each its own")
        named[path] = option
    return paths


def _input_files(args):
    """The --target-file and --source-file files (globs expanded), checked before any import."""
    try:
        target = getattr(args, "target_file", None)
        target = None if target is None else file_inputs.checked_file(target, "--target-file")
        sources = []
        for given in getattr(args, "source_file", []):
            matched = sorted(glob.glob(given)) if glob.has_magic(given) else [given]
            if not matched:
                raise UserError(f"--source-file {given}: no file matches it")
            sources += [file_inputs.checked_file(path, "--source-file") for path in matched]
    except UserError as error:
        raise _Stop(BAD_INPUT, str(error)) from None
    if (target is not None and args.target) or (sources and getattr(args, "source", "")):
        raise _Stop(BAD_INPUT, "give a file or a name for each of the target and the source, not both")
    return target, sources


def _import_inputs(args, target, sources):
    """Import the files: the target's objects become the target (a collection of them if
    several), the sources' the objects worked on."""
    if target is None and not sources:
        return None
    read = dict(scale=args.import_scale, forward=args.forward, up=args.up)
    try:
        if target is not None:
            made, group = file_inputs.import_objects(target, "--target-file", **read)
            if len(made) == 1:
                args.target = made[0].name
            else:
                args.target_collection = group.name
        chosen = []
        for number, path in enumerate(sources, 1):
            print(f"reading source {number}/{len(sources)}: {path}", file=sys.stderr)
            chosen += file_inputs.import_objects(path, "--source-file", **read)[0]
    except UserError as error:
        raise _Stop(BAD_INPUT, str(error)) from None
    return chosen or None


def _run_checked(args, paths):
    target_file, source_files = _input_files(args)
    imported = _import_inputs(args, target_file, source_files)
    operator, options = _operator_call(args)
    settings = bpy.context.scene.closest_surface
    if not (args.target or args.target_collection or settings.target or settings.target_collection):
        raise _Stop(BAD_INPUT, "no target: give --target NAME or --target-collection NAME")
    if "save" in paths:
        _check_save(paths["save"], args)
    objects = imported or _chosen_objects(args)
    view_layer = bpy.context.view_layer
    # What the command sets up is put back if the tool refuses: a refusal changes nothing.
    before = settings.threads, [o for o in view_layer.objects if o.select_get()], view_layer.objects.active
    if args.threads:
        settings.threads = args.threads
    if objects is not None:
        _select(objects)
    results.clear()
    try:
        operator(**options)
    except RuntimeError as error:
        settings.threads, selected, view_layer.objects.active = before
        for obj in view_layer.objects:
            obj.select_set(obj in selected)
        message = str(error).removeprefix("Error: ").strip()
        raise _Stop(BAD_INPUT if results.last().get("bad_input") else FAILED, message) from None
    result = results.last()
    print(result["message"])
    check = _gate(args)
    record = output_files.summary_record(dict(result, status="ok" if check is None or check["passed"] else "failed check",
                                              **({} if check is None else {"check": check})), command=args.command)
    _write("json", paths, lambda path: output_files.write_summary(path, record))
    # The summary beside the CSV is left to --json when both name one file (one schema).
    _write("csv", paths, lambda path: _write_csv(path, path.with_suffix(".json") != paths.get("json")))
    _write("store_frames", paths, _write_frame_distances)
    _write("legend", paths, _write_legend)
    _write("report", paths, lambda path: _write_report(path, record, args))
    _write("save", paths, lambda path: bpy.ops.wm.save_as_mainfile(filepath=str(path)))
    return check


def _write(option, paths, write):
    if option not in paths:
        return
    try:
        write(paths[option])
    except (OSError, RuntimeError) as error:
        reason = getattr(error, "strerror", None) or str(error).removeprefix("Error: ").strip()
        raise _Stop(FAILED, f"cannot write {_flag(option)} {paths[option]}: {reason}") from None


def _check_save(path, args):
    """Refuse to overwrite a scene from a newer Blender (whose data this one may not
    keep) unless --overwrite-newer says so."""
    loaded = tuple(bpy.data.version)
    if loaded > tuple(bpy.app.version) and not args.overwrite_newer and (
            path.exists() or Path(bpy.data.filepath) == path):
        raise _Stop(BAD_INPUT, f"the scene comes from Blender {'.'.join(map(str, loaded))}, newer than this "
                    f"{bpy.app.version_string}: saving over {path} could lose what this version does not know; "
                    "save elsewhere, or pass --overwrite-newer")


def _chosen_objects(args):
    """The objects --objects names (checked to exist), or None when not given."""
    names = getattr(args, "objects", None)
    if names is None:
        return None
    missing = [name for name in names if name not in bpy.data.objects]
    if missing:
        raise _Stop(BAD_INPUT, f"--objects: no object named {', '.join(repr(m) for m in missing)}: check the spelling")
    return [bpy.data.objects[name] for name in names]


def _select(objects):
    """Make ``objects`` the selection (the first one active), as a person would before clicking."""
    view_layer = bpy.context.view_layer
    for obj in objects:
        if obj.name not in view_layer.objects:
            raise _Stop(BAD_INPUT, f"--objects: '{obj.name}' is not in the scene's view layer, so it cannot be selected")
    for obj in view_layer.objects:
        obj.select_set(False)
    for obj in objects:
        obj.select_set(True)
    view_layer.objects.active = objects[0]


def _write_csv(path, summary):
    from ..operators.measure import write_measurement

    for written in write_measurement(path, summary):
        print(f"wrote {written}")


def _write_frame_distances(path):
    from ..operators.measure import write_frame_distances

    print(f"wrote {write_frame_distances(path)}")


def _write_report(path, record, args):
    inputs = {"command": " ".join([COMMAND_ID, *args.argv])}
    for option in ("target", "target_file", "source", "source_file", "signed", "winding_number", "max_distance",
                   "bands", "worst", "fail_above", "fail_below", "fail_fraction"):
        given = getattr(args, option, None)
        if given not in (None, "", [], False, 0):
            inputs[option.replace("_", "-")] = given
    try:
        report.write_report(path, record, inputs)
    except Exception as error:  # noqa: BLE001 - no GPU: say so and fail
        if isinstance(error, OSError):
            raise
        raise _Stop(FAILED, f"cannot draw --report without (software) OpenGL: {error}") from None


def _write_legend(path):
    from . import legend
    from .offscreen import enable_gpu

    try:
        enable_gpu(bpy.context.scene)
        pixels = legend.render_offscreen(legend.current())
    except Exception as error:  # noqa: BLE001 - no GPU: say so and fail
        raise _Stop(FAILED, f"cannot draw --legend without (software) OpenGL: {error}") from None
    image = bpy.data.images.new("closest_surface_legend", pixels.shape[1], pixels.shape[0], alpha=True)

    def save(temporary):
        image.filepath_raw = temporary
        image.file_format = 'PNG'
        image.save()

    try:
        image.pixels.foreach_set(pixels.ravel())
        output_files.write_whole(path, save)
    finally:
        bpy.data.images.remove(image)
    print(f"wrote {path}")


def register():
    global _handle
    _handle = bpy.utils.register_cli_command(COMMAND_ID, run)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
