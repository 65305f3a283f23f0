"""Mutation testing of the core (and of the add-on) with mutmut: does a test fail when the code is wrong?

mutmut changes one thing at a time in a module (an operator, a constant, a comparison)
and runs the tests that reach the changed function; a mutant is *killed* when a test
fails, *survives* when every test passes. Each module runs in its own scratch copy
under ``--output`` (``core/``, ``tools/`` and the core tests; for the add-on the whole
extension), with the tests that exercise it (``TESTS``), so that its coverage pass
stays short.

Usage::

    python tools/mutate.py                                   # every module, a sample of each
    python tools/mutate.py --modules core/kernels/triangles.py --sample 0   # one module, every mutant
    python tools/mutate.py --sample 25 --seed 3
    python tools/mutate.py --addon --sample 15               # the add-on, with bpy and mutmut installed

Writes ``report.json`` and ``report.md`` to ``--output`` (default ``build/mutation``):
per module the mutants generated, checked, killed, survived, without a test reaching
them and timed out, the score (killed over checked), and each survivor's change as
``mutmut show`` prints it. ``docs/mutation.md`` says how to read it and lists the
survivors that cannot change any answer.
"""

import argparse
import json
import os
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import blender_env  # noqa: E402
# The core tests that exercise each module (the rest of its reach is covered by these
# too); a module not listed takes DEFAULT_TESTS.
FAST = ["tests/core/test_parts.py", "tests/core/test_features.py", "tests/core/test_validation.py",
        "tests/core/test_bounds.py"]
# The whole consistency suite (every structure against the oracles) for the structures'
# own builders; the tree's modules, which every search runs through, take the fast tests
# (exact oracles on adversarial input and hypothesis meshes among them), whose first pass
# takes a minute rather than five.
DEFAULT_TESTS = FAST + ["tests/core/test_consistency.py"]
TESTS = {
    "core/kernels/triangles.py": FAST + ["tests/core/test_signed.py"],
    "core/kernels/spheres.py": FAST,
    "core/kernels/frames.py": FAST,
    "core/kernels/boxes.py": FAST,
    "core/kernels/morton.py": FAST,
    "core/kernels/vectors.py": FAST,
    "core/kernels/rounded_lengths.py": FAST,
    "core/measures/align.py": ["tests/core/test_align.py"],
    "core/measures/signed.py": ["tests/core/test_signed.py", "tests/core/test_features.py"],
    "core/measures/winding.py": ["tests/core/test_signed.py", "tests/core/test_features.py"],
    "core/measures/hausdorff.py": ["tests/core/test_signed.py", "tests/core/test_parts.py"],
    "core/measures/statistics.py": ["tests/core/test_statistics.py", "tests/core/test_parts.py"],
    "core/measures/tables.py": ["tests/core/test_tables.py"],
    "core/validation.py": ["tests/core/test_validation.py", "tests/core/test_bounds.py", "tests/core/test_shapes.py"],
    "core/dask_arrays.py": ["tests/core/test_dask.py"],
    "core/parallel.py": ["tests/core/test_parallel.py"],
    "core/tree/k_nearest.py": ["tests/core/test_k_closest.py"],
    "core/structures/transformed.py": ["tests/core/test_transformed.py"],
    "core/measures/frames.py": ["tests/core/test_frame_series.py"],
    **{f"core/tree/{name}.py": FAST for name in ("build", "flat_tree", "items", "nearest", "queries", "traversal",
                                                 "within")},
    **{f"core/structures/{name}.py": FAST + ["tests/core/test_shapes.py", "tests/core/test_k_closest.py"]
       for name in ("results", "search_structure")},
    "core/structures/sphere_access.py": FAST,
    # The add-on (--addon): option handling, write-back, undo and the command line's exit
    # codes, with the Blender tests that walk them.
    "addon/operators/properties.py": ["tests/blender/test_reliability.py", "tests/blender/test_operators.py",
                                      "tests/blender/test_operator_errors_and_undo.py"],
    "addon/operators/operator_base.py": ["tests/blender/test_operator_errors_and_undo.py",
                                         "tests/blender/test_reliability.py", "tests/blender/test_modal.py"],
    "addon/scene/mesh_data.py": ["tests/blender/test_snap.py", "tests/blender/test_operators.py",
                                 "tests/blender/test_reliability.py", "tests/blender/test_curves_sources.py",
                                 "tests/blender/test_point_cloud_sources.py"],
    "addon/scene/sources.py": ["tests/blender/test_snap.py", "tests/blender/test_operators.py",
                               "tests/blender/test_reliability.py", "tests/blender/test_curves_sources.py",
                               "tests/blender/test_point_cloud_sources.py", "tests/blender/test_deviation.py"],
    "addon/state/undo_state.py": ["tests/blender/test_operator_errors_and_undo.py",
                                  "tests/blender/test_reliability.py"],
    "addon/ui/command_line.py": ["tests/blender/test_command_line.py"],
}
ADDON_MODULES = [module for module in TESTS if module.startswith("addon/")]
# Tests left out: the one that counts the page faults of a child process (the allocator's
# behaviour, not an answer) sees none under mutmut's trampolines.
DESELECT = "tests/core/test_parts.py::test_searches_and_builds_reuse_heap_pages_instead_of_faulting_them_in"
# Modules whose changes cannot alter an answer, only the speed: not mutated.
SPEED_ONLY = {"core/memory.py"}
# Status of a mutant by mutmut's exit code for it (mutmut.stats.status_by_exit_code).
STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 34: "skipped", 36: "timeout",
          -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", -11: "segfault", -9: "segfault", None: "not checked"}


def modules():
    """Every core module with code to mutate."""
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / "core").rglob("*.py")
                  if p.name not in {"__init__.py", "version.py"} and str(p.relative_to(ROOT)) not in SPEED_ONLY)


def scratch(module, output):
    """A copy of the core, the tools and the tests for ``module``, with its mutmut
    configuration; returns its folder.

    mutmut names a mutant by its file's path, and its trampolines switch a function only
    when that name is the function's module's own. So the core is copied as
    ``closest_surface/`` (the tests import it so, as installed), and the add-on where
    Blender imports it from, under ``bl_ext/<repository>/<extension>/``."""
    folder = output / module.replace("/", "_").removesuffix(".py")
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", ".hypothesis")
    if module.startswith("addon/"):
        prefix = copied_at(module).removesuffix(module)
        for part in ("core", "tools", "addon", "tests"):
            shutil.copytree(ROOT / part, folder / prefix / part, ignore=ignore)
        for name in ("__init__.py", "blender_manifest.toml"):
            shutil.copy(ROOT / name, folder / prefix / name)
        _keep_callbacks(folder / copied_at(module))
        also_copy = ["bl_ext/"]
    else:
        prefix = ""
        shutil.copytree(ROOT / "core", folder / "closest_surface", ignore=ignore)
        for part in ("tools", "tests/core"):
            shutil.copytree(ROOT / part, folder / part, ignore=ignore)
        for name in ("conftest.py", "core_package.py", "oracle.py", "meshes.py", "dask_worker_setup.py"):
            shutil.copy(ROOT / "tests" / name, folder / "tests" / name)
        also_copy = ["closest_surface/", "tools/", "tests/"]
    # One value a line: mutmut passes each line to pytest as one argument.
    # In the add-on's tests, mutate_children.py counts what Blender processes they launch reach.
    plugins = ["-p", "mutate_children"] if prefix else []
    lines = {"source_paths": [copied_at(module)],
             "pytest_add_cli_args_test_selection": [prefix + test for test in TESTS.get(module, DEFAULT_TESTS)],
             "pytest_add_cli_args": ["-p", "no:cacheprovider", *plugins, "-x", "-q", f"--deselect={prefix}{DESELECT}"],
             "also_copy": also_copy,
             # The Blender tests launch Blender processes: allow for a machine busy with them.
             "timeout_multiplier": ["40" if prefix else "15"]}
    (folder / "setup.cfg").write_text("[mutmut]\n" + "".join(
        f"{key} =\n" + "".join(f"    {value}\n" for value in values) for key, values in lines.items()))
    return folder


# Methods Blender calls on registered classes: it checks their argument count, which
# mutmut's trampolines (``*args, **kwargs``) would change, so a class would not register.
_CALLBACK = re.compile(r"^(\s*def (execute|invoke|modal|poll|draw|draw_header|cancel|check|description)\(.*\):)\s*$")


def _keep_callbacks(path):
    """Mark the Blender callbacks in ``path`` so that mutmut leaves them whole."""
    lines = path.read_text().splitlines()
    path.write_text("\n".join(_CALLBACK.sub(r"\1  # pragma: no mutate block", line) for line in lines) + "\n")


def copied_at(module):
    """Where ``module`` lies in its scratch folder."""
    if module.startswith("addon/"):
        return f"bl_ext/{blender_env.REPO_MODULE}/{blender_env.EXTENSION_ID}/{module}"
    return "closest_surface/" + module.removeprefix("core/")


def mutmut(folder, *args):
    if (folder / "closest_surface").is_dir():
        # The core tests import closest_surface from the path: the scratch copy's.
        env = {**os.environ, "CLOSEST_SURFACE_INSTALLED": "1"}
    else:
        # The add-on's tests load the plugin in tools/ (of the copy mutmut runs in).
        tools = folder / "mutants" / "bl_ext" / blender_env.REPO_MODULE / blender_env.EXTENSION_ID / "tools"
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tools), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=folder, capture_output=True, text=True, env=env)


def exit_codes(folder, module):
    meta = folder / "mutants" / (copied_at(module) + ".meta")
    return json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}


def run_module(module, output, sample, rng):
    """Mutate ``module``: every mutant, or ``sample`` of them chosen by ``rng``."""
    folder = scratch(module, output)
    start = time.perf_counter()
    if sample:
        # A run for a name that matches nothing makes the mutants and the coverage
        # pass, then stops: the names to sample from.
        mutmut(folder, "run", "no mutant has this name")
        names = sorted(exit_codes(folder, module))
        chosen = sorted(rng.sample(names, min(sample, len(names))))
        if chosen:
            mutmut(folder, "run", *chosen)
    else:
        mutmut(folder, "run")
        chosen = sorted(exit_codes(folder, module))
    codes = exit_codes(folder, module)
    statuses = {name: STATUS.get(codes.get(name), "suspicious") for name in chosen}
    counts = {status: sum(1 for s in statuses.values() if s == status) for status in set(STATUS.values())}
    checked = sum(counts[s] for s in ("killed", "survived", "no tests", "timeout"))
    survivors = [name for name, s in statuses.items() if s in ("survived", "no tests")]
    return {
        "module": module, "generated": len(codes), "checked": checked, "killed": counts["killed"],
        "survived": counts["survived"], "no_tests": counts["no tests"], "timeout": counts["timeout"],
        "score": counts["killed"] / checked if checked else None, "seconds": round(time.perf_counter() - start),
        "survivors": {name: mutmut(folder, "show", name).stdout.strip() for name in survivors},
    }


def write_report(rows, output):
    (output / "report.json").write_text(json.dumps(rows, indent=2))
    killed, checked = sum(r["killed"] for r in rows), sum(r["checked"] for r in rows)
    lines = ["# Mutation report", "", f"{killed} of {checked} mutants killed "
             f"({100 * killed / max(checked, 1):.1f}%).", "",
             "| module | generated | checked | killed | survived | no tests | timeout | score | seconds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        score = "-" if r["score"] is None else f"{100 * r['score']:.1f}%"
        lines.append(f"| {r['module']} | {r['generated']} | {r['checked']} | {r['killed']} | {r['survived']} | "
                     f"{r['no_tests']} | {r['timeout']} | {score} | {r['seconds']} |")
    for r in rows:
        for name, diff in r["survivors"].items():
            lines += ["", f"## {name}", "", "```diff", diff, "```"]
    (output / "report.md").write_text("\n".join(lines) + "\n")
    return killed, checked


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modules", nargs="+", default=None, help="modules to mutate (default: all of the core)")
    parser.add_argument("--addon", action="store_true",
                        help="mutate the add-on's modules in ADDON_MODULES instead (run in the bpy environment)")
    parser.add_argument("--sample", type=int, default=10, help="mutants per module, chosen at random (0: all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=ROOT / "build" / "mutation")
    args = parser.parse_args()
    rows = []
    for module in args.modules or (ADDON_MODULES if args.addon else modules()):
        # Seeded by module too: a module's sample is the same whichever others run with it.
        row = run_module(module, args.output, args.sample, random.Random(f"{args.seed}:{module}"))
        rows.append(row)
        score = "-" if row["score"] is None else f"{100 * row['score']:.1f}%"
        print(f"{module}: {row['killed']} of {row['checked']} killed ({score}) in {row['seconds']} s", flush=True)
        write_report(rows, args.output)
    killed, checked = write_report(rows, args.output)
    print(f"{killed} of {checked} mutants killed; report in {args.output / 'report.md'}")


if __name__ == "__main__":
    main()
