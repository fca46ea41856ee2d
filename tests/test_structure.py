"""The house, read from the imports and held against layers.toml: every module
belongs to one row, imports (inside functions too, and the names a package's lazy `__init__`
hands out) go only where its row may import, no import cycle at module or folder level, rclpy
only in node modules, no package reaching into another's node module or private names, an
engine imported only when a world of it is opened, and test modules that do not import each
other."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from fnmatch import fnmatch
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fluidfish", "fluid_sim_node", "controller_node", "evolution_node", "fluidfish_lab")


def module_paths() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the five packages."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = module_paths()


def imports(path: Path):
    """(module imported, names imported from it) for every import statement of `path`, inside
    functions too, with relative imports made absolute."""
    tree = ast.parse(path.read_text())
    parts = path.relative_to(ROOT).with_suffix("").parts
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                package = parts[:-1]  # a module's (or __init__'s) own package
                base = package[: len(package) - (node.level - 1)]
                module = ".".join(base + ((node.module,) if node.module else ()))
            else:
                module = node.module or ""
            yield module, [a.name for a in node.names]


def lazy_names(package: str) -> dict[str, str]:
    """A lazy package `__init__`'s names -> the module that defines each (fluidfish.lazy)."""
    where = getattr(importlib.import_module(package), "_WHERE", {})
    return {name: importlib.util.resolve_name(rel, package) for name, rel in where.items()}


def edges(name: str) -> set[str]:
    """The repository modules module `name` imports: `from P import m` of a submodule m counts as
    an import of P.m (not of P's __init__), a name a lazy package hands out as an import of the
    module that defines it."""
    out = set()
    for module, names in imports(MODULES[name]):
        if module.split(".")[0] not in PACKAGES:
            continue
        lazy = lazy_names(module) if module in PACKAGES else {}
        rest = []
        for n in names:
            if f"{module}.{n}" in MODULES:
                out.add(f"{module}.{n}")
            elif n in lazy:
                out.add(lazy[n])
            else:
                rest.append(n)
        if rest or not names:
            target = module
            while target not in MODULES:
                target = target.rpartition(".")[0]
            out.add(target)
    out.discard(name)
    return out


GRAPH = {name: edges(name) for name in MODULES}


def layout() -> list[tuple[list[str], list[str]]]:
    """layers.toml: (the layer's paths, the layers it may import), floor by floor."""
    with open(ROOT / "layers.toml", "rb") as fh:
        return [(r["paths"], r["may_import"]) for r in tomllib.load(fh)["layer"]]


LAYOUT = layout()
ROW_NAMES = [paths[0] for paths, _ in LAYOUT]


def row_of(module: str) -> str:
    """The row of a module: a file pattern of the table first (`*/node.py`), else the deepest
    folder that holds it."""
    rel = str(MODULES[module].relative_to(ROOT))
    for paths, _ in LAYOUT:
        if any(not p.endswith("/") and fnmatch(rel, p) for p in paths):
            return paths[0]
    best = None
    for paths, _ in LAYOUT:
        for p in paths:
            if p.endswith("/") and rel.startswith(p) and (best is None or len(p) > len(best[1])):
                best = (paths[0], p)
    assert best is not None, f"{rel} is in no layer of layers.toml"
    return best[0]


def test_the_layout_table_is_well_formed():
    """Floors: a layer may import only layers listed before it, so the house has no way back up."""
    assert len(LAYOUT) >= 8, LAYOUT
    for k, (paths, allowed) in enumerate(LAYOUT):
        below = [p[0] for p, _ in LAYOUT[:k]]
        for a in allowed:
            assert a in below, f"{paths[0]} may import {a}, which is not a layer below it"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_every_import_goes_where_its_row_may_import(module):
    row = row_of(module)
    allowed = set(dict((p[0], a) for p, a in LAYOUT)[row])
    for target in sorted(GRAPH[module]):
        other = row_of(target)
        assert other == row or other in allowed, (
            f"{module} ({row}) imports {target} ({other}); layers.toml lets {row} "
            f"import {sorted(allowed)}"
        )


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_between_modules_or_between_rows():
    assert _cycles(GRAPH) == []
    rows: dict[str, set[str]] = {}
    for module, targets in GRAPH.items():
        rows.setdefault(row_of(module), set()).update(
            row_of(t) for t in targets if row_of(t) != row_of(module)
        )
    assert _cycles(rows) == []


def test_the_cycle_check_can_fail():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("path", sorted(MODULES.values()), ids=lambda p: str(p.relative_to(ROOT)))
def test_rclpy_only_in_node_modules_and_no_reaching_into_another_package(path):
    package = path.relative_to(ROOT).parts[0]
    for module, names in imports(path):
        top = module.split(".")[0]
        if top == "rclpy":
            assert path.name == "node.py", (
                f"{path.relative_to(ROOT)} imports rclpy outside a node module"
            )
        if top in PACKAGES and top != package:
            assert not (module.endswith(".node") and top != "fluidfish"), (
                f"{path.relative_to(ROOT)} imports another package's node module {module}"
            )
            private = [n for n in names if n.startswith("_")]
            assert not private, f"{path.relative_to(ROOT)} imports private {private} from {module}"


@pytest.mark.parametrize(
    "what, engines",
    [
        ("import fluid_sim_node", ()),
        ("import fluid_sim_node.node", ()),
        ("import controller_node, evolution_node, fluidfish", ()),
        (
            "from fluid_sim_node import SimConfig, open_world\n"
            "open_world(SimConfig(engine='mujoco')).close()",
            ("mujoco",),
        ),
        (
            "from fluid_sim_node import SimConfig, open_world\nopen_world(SimConfig()).close()",
            ("pybullet",),
        ),
    ],
)
def test_an_engine_is_imported_only_when_a_world_of_it_is_opened(what, engines):
    code = (
        what
        + "\nimport sys\nprint(','.join(m for m in ('pybullet', 'mujoco') if m in sys.modules))"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert p.returncode == 0, p.stderr
    assert tuple(filter(None, p.stdout.strip().split(","))) == engines


def test_test_modules_do_not_import_each_other():
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        for module, _ in imports(path):
            assert not module.startswith("tests.test_"), f"{path.name} imports {module}"


def test_the_docs_picture_and_table_of_the_house_are_drawn_from_layers_toml():
    p = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "layers.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, p.stdout + p.stderr


NODE_PACKAGES = ("fluidfish", "fluid_sim_node", "controller_node", "evolution_node")


@pytest.mark.parametrize(
    "path",
    sorted(p for m, p in MODULES.items() if m.split(".")[0] in NODE_PACKAGES),
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_no_node_package_imports_the_application(path):
    """The nodes stand without the lab: `ros2 run` of a node never loads fluidfish_lab (a colcon
    workspace could ship the node packages alone)."""
    for module, _ in imports(path):
        assert module.split(".")[0] != "fluidfish_lab", (
            f"{path.relative_to(ROOT)} imports the application's {module}"
        )
