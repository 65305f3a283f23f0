"""The add-on's layers import one way (ui -> operators -> scene -> state -> common and
drawing -> core), and no module of the add-on or the core imports itself in a circle."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Rank of each top-level part: a module imports only parts of its own rank or lower.
RANKS = {"ui": 4, "operators": 3, "scene": 2, "state": 1, "common": 0, "drawing": 0}


def _imports(package):
    """{module: set of modules it imports}, dotted from the repository root, for every
    relative import in the package's files (at any depth: lazy imports count)."""
    graph = {}
    for path in (ROOT / package).rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        here = list(parts[:-1])
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = here[:len(here) - node.level + 1]
                if node.module:
                    found.add(".".join(base + node.module.split(".")))
                else:
                    found.update(".".join(base + [alias.name]) for alias in node.names)
        graph[module] = found
    return graph


def _part(module):
    return module.split(".")[1] if module.startswith("addon.") and "." in module else None


def test_addon_imports_run_one_way():
    wrong = []
    for module, targets in _imports("addon").items():
        for target in targets:
            if target.startswith("addon.") and _part(module) in RANKS and _part(target) in RANKS:
                if RANKS[_part(target)] > RANKS[_part(module)]:
                    wrong.append(f"{module} imports {target}")
    assert not wrong, wrong


def test_core_never_imports_the_addon_or_blender():
    for path in (ROOT / "core").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            assert not any(n.split(".")[0] in {"bpy", "bmesh", "mathutils", "gpu", "addon"} for n in names), path


def _cycles(graph):
    """Modules on a circle of imports (a module's package counts as imported with it)."""
    known = set(graph)

    def targets(module):
        for target in graph[module]:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != module and not module.startswith(target + "."):
                yield target

    state, on_cycle = {}, set()

    def visit(module, path):
        state[module] = "open"
        for target in targets(module):
            if state.get(target) == "open":
                on_cycle.update(path[path.index(target):])
            elif target not in state:
                visit(target, path + [target])
        state[module] = "done"

    for module in graph:
        if module not in state:
            visit(module, [module])
    return on_cycle


def test_no_import_circles():
    for package in ("addon", "core"):
        assert not _cycles(_imports(package)), package
