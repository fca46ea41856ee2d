"""The house rules, read from the imports: rclpy only in node modules; no package reaches into
another package's node module or private names; test modules do not import each other."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fluidfish", "fluid_sim_node", "controller_node", "evolution_node")


def modules():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield package, path


def imports(path: Path):
    """(module imported, names imported from it) for every import statement of `path`, with
    relative imports made absolute."""
    tree = ast.parse(path.read_text())
    parts = path.relative_to(ROOT).with_suffix("").parts
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                package = parts[:-1]                     # a module's (or __init__'s) own package
                base = package[:len(package) - (node.level - 1)]
                module = ".".join(base + ((node.module,) if node.module else ()))
            else:
                module = node.module or ""
            yield module, [a.name for a in node.names]


@pytest.mark.parametrize("package, path", list(modules()), ids=lambda v: str(v).replace(str(ROOT) + "/", ""))
def test_import_rules(package, path):
    for module, names in imports(path):
        top = module.split(".")[0]
        if top == "rclpy":
            assert path.name == "node.py", f"{path.relative_to(ROOT)} imports rclpy outside a node module"
        # fluidfish/entry.py is the console scripts' launcher: it starts each node's main (after
        # holding signals), the one place allowed to name another package's node module.
        if top in PACKAGES and top != package and path != ROOT / "fluidfish" / "entry.py":
            assert not (module.endswith(".node") and top != "fluidfish"), \
                f"{path.relative_to(ROOT)} imports another package's node module {module}"
            private = [n for n in names if n.startswith("_")]
            assert not private, f"{path.relative_to(ROOT)} imports private {private} from {module}"


def test_test_modules_do_not_import_each_other():
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        for module, _ in imports(path):
            assert not module.startswith("tests.test_"), f"{path.name} imports {module}"
