"""Every relative import in the package names a module and a name that exist, including the imports inside
functions (optional or heavy parts are imported where they are used, which importing the package never runs)."""

import ast
import importlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "mamp_jax"


def _relative_imports():
    """``(file, line, absolute module, imported names)`` of every ``from .x import y`` under the package."""
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        package = parts[:-1]  # a module's package; an __init__'s package is its folder
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                yield path.relative_to(PACKAGE.parent), node.lineno, target, [a.name for a in node.names]


def test_every_relative_import_names_a_module_and_a_name_that_exist():
    imports = list(_relative_imports())
    assert len(imports) > 300  # not vacuous: the package's own imports were found
    missing = []
    for path, line, target, names in imports:
        try:
            module = importlib.import_module(target)
        except ModuleNotFoundError as error:
            missing.append(f"{path}:{line}: {target} ({error})")
            continue
        for name in names:
            if not hasattr(module, name):
                try:
                    importlib.import_module(f"{target}.{name}")  # "from . import submodule"
                except ModuleNotFoundError:
                    missing.append(f"{path}:{line}: {target}.{name}")
    assert not missing, missing
