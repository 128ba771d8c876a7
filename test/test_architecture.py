"""The layering of docs/ARCHITECTURE.md, checked on the source: who may import whom, and no cycles.

Imports are read with ``ast`` from every module of ``shear_cell`` (module
level and function-local alike: a local import is still a dependency).
``from pkg import name`` depends on ``pkg.name`` when that is a module, else
on ``pkg`` itself; the implicit import of parent packages is not counted
(``__init__`` files only re-export).
"""
from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "shear_cell"

#: package (first component below shear_cell) -> the packages it may import.
#: The data flow: scenes -> motor -> plate -> encoder -> estimator -> statistics -> recording
#: -> offline / analysis -> sweep -> nodes / cli. Nothing below nodes imports rclpy.
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "jit": set(),
    "seeds": {"errors"},
    "stamps": {"errors"},
    "share": {"errors"},
    "scenes": {"errors", "seeds"},
    "motor": {"errors", "jit", "scenes"},
    "plate": {"errors", "jit", "seeds", "stamps", "scenes", "motor"},
    "encoder": {"errors", "scenes"},
    "estimator": {"errors"},
    "statistics": {"errors", "estimator"},
    "progress": {"errors"},
    "recording": {"errors", "version", "share", "scenes"},
    "offline": {"errors", "version", "seeds", "progress", "scenes", "plate", "encoder", "recording"},
    "analysis": {"errors", "seeds", "scenes", "estimator", "statistics", "recording"},
    "sweep": {"errors", "seeds", "scenes", "offline", "analysis"},
    "graph": {"errors", "recording"},
    "nodes": {"errors", "seeds", "stamps", "share", "scenes", "motor", "plate", "encoder", "estimator",
              "statistics", "recording", "graph"},
    "cli": {"errors", "seeds", "share", "progress", "scenes", "plate", "encoder", "estimator", "statistics",
            "recording", "offline", "analysis", "sweep", "graph", "nodes"},
    "__main__": {"cli"},
}
ROS_PACKAGES = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "rosgraph_msgs", "diagnostic_msgs",
                "rcl_interfaces", "builtin_interfaces", "launch", "launch_ros")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(path: Path) -> Iterator[str]:
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                yield sub if sub in MODULES else node.module


def _named_modules(path: Path) -> Iterator[str]:
    """Modules of the package named by a string (``importlib.import_module("shear_cell.x")``): a dependency too."""
    tree = ast.parse(path.read_text(), str(path))
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings \
                and "." in node.value and node.value in MODULES:
            yield node.value


#: Run-time lookups by name that the layering allows, each with its reason (docs/ARCHITECTURE.md).
LATE_BOUND: dict[tuple[str, str], str] = {
    ("shear_cell.scenes.schema", "shear_cell.plate.simulator"):
        "validate_scene applies the model's own dt rule (check_integrable) when the model package is there",
    ("shear_cell.scenes.schema", "shear_cell.plate"): "the same lookup, the package's re-export",
}


def _package(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1:
        return "version"          # `from shear_cell import __version__`
    return parts[1]


GRAPH = {m: {t for t in _imports(p) if t in MODULES and t != m} for m, p in MODULES.items()}


def test_every_package_is_placed_in_a_layer() -> None:
    assert {_package(m) for m in MODULES} - {"version"} <= set(ALLOWED)


def test_packages_import_only_their_lower_layers() -> None:
    bad = sorted(f"{m} imports {t}" for m, ts in GRAPH.items() for t in ts
                 if _package(t) != _package(m) and _package(t) not in ALLOWED[_package(m)])
    assert not bad, "layering violations:\n" + "\n".join(bad)


def test_no_module_looked_up_by_name_against_the_layering() -> None:
    """A module imported by its name at run time is a dependency the import statements do not show."""
    bad = sorted(f"{m} names {t}" for m, p in MODULES.items() for t in _named_modules(p)
                 if _package(t) != _package(m) and _package(t) not in ALLOWED[_package(m)]
                 and (m, t) not in LATE_BOUND)
    assert not bad, "run-time imports against the layering:\n" + "\n".join(bad)
    found = {(m, t) for m, p in MODULES.items() for t in _named_modules(p)}
    assert set(LATE_BOUND) <= found, f"stale LATE_BOUND entries: {set(LATE_BOUND) - found}"


def test_rclpy_only_in_nodes() -> None:
    bad = sorted(f"{m} imports {t}" for m, p in MODULES.items() for t in _imports(p)
                 if t.split(".")[0] in ROS_PACKAGES and _package(m) != "nodes")
    assert not bad, "ROS imports outside shear_cell/nodes:\n" + "\n".join(bad)


def test_no_import_cycles() -> None:
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(GRAPH[m]):
            if state.get(t) == 1:
                cycles.append([*stack[stack.index(t):], t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_package_inits_only_re_export() -> None:
    """An ``__init__`` holds imports, ``__all__`` and a docstring, nothing that computes."""
    bad = []
    for m, p in MODULES.items():
        if p.name != "__init__.py":
            continue
        for node in ast.parse(p.read_text()).body:
            ok = isinstance(node, (ast.Import, ast.ImportFrom)) or (
                isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)) or (
                isinstance(node, (ast.Assign, ast.AnnAssign)) and all(
                    isinstance(t, ast.Name) and t.id in ("__all__", "__version__")
                    for t in (node.targets if isinstance(node, ast.Assign) else [node.target])))
            if not ok:
                bad.append(f"{m}: line {node.lineno}")
    assert not bad, "package __init__ files with code:\n" + "\n".join(bad)


def _documented_layering() -> dict[str, set[str]]:
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
    table = text.split("<!-- layering:begin -->", 1)[1].split("<!-- layering:end -->", 1)[0]
    rows: dict[str, set[str]] = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or cells[0] in ("package", "") or set(cells[0]) <= {"-"}:
            continue
        rows[cells[0].replace("\\_", "_")] = set() if cells[1] == "—" else {c.strip() for c in cells[1].split(",")}
    return rows


def test_the_documented_layering_is_the_checked_one() -> None:
    """docs/ARCHITECTURE.md's table of who may import whom is the ``ALLOWED`` this module checks."""
    assert _documented_layering() == ALLOWED
