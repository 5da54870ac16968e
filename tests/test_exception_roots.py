"""Every exception a package defines derives from that package's root (``models.errors``' convention)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_ROOTS = {"models": "ModelsError", "twin": "TwinError", "agent": "AgentError", "ground": "GroundError"}
PROJECT_ROOT = "EpuckFleetError"


def _classes(package: str) -> dict[str, tuple[str, list[str], int]]:
    """name -> (file, base names, line) of every class defined in ``package``."""
    found = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ClassDef):
                bases = [b.id if isinstance(b, ast.Name) else b.attr if isinstance(b, ast.Attribute) else "" for b in node.bases]
                found[node.name] = (str(path.relative_to(ROOT)), bases, node.lineno)
    return found


@pytest.mark.parametrize("package", sorted(PACKAGE_ROOTS))
def test_every_exception_of_a_package_derives_from_its_root(package):
    classes = _classes(package)
    root = PACKAGE_ROOTS[package]
    assert root in classes and classes[root][1] == [PROJECT_ROOT], f"{package} needs {root}({PROJECT_ROOT})"

    def reaches_root(name: str, seen=()) -> bool:
        if name == root:
            return True
        if name not in classes or name in seen:
            return False
        return any(reaches_root(base, seen + (name,)) for base in classes[name][1])

    def is_exception(name: str, seen=()) -> bool:
        if name in ("Exception", "ValueError", "AssertionError", "RuntimeError", PROJECT_ROOT) or name.endswith("Error"):
            return True
        return name in classes and name not in seen and any(is_exception(b, seen + (name,)) for b in classes[name][1])

    strays = [f"{file}:{line} {name}({', '.join(bases)})" for name, (file, bases, line) in classes.items()
              if name not in (root, PROJECT_ROOT) and any(is_exception(b) for b in bases) and not reaches_root(name)]
    assert not strays, f"exceptions of {package} outside {root}: {strays}"
