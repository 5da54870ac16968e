"""Project-wide rules: the import layering, and that every entry point explains itself."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("models", "twin", "agent", "ground")
# package -> top-level modules it must never import
FORBIDDEN = {
    "models": {"twin", "agent", "ground", "pybullet", "gymnasium", "pettingzoo", "pymoo", "mcap", "cv2", "matplotlib"},
    "twin": {"agent", "ground", "torch"},
    "agent": {"torch", "twin", "ground", "pybullet", "gymnasium", "pettingzoo", "pymoo"},
    "ground": {"agent"},
}
TORCH_ALLOWED_IN_MODELS = {"networks.py", "networks_marl.py", "networks_vision.py"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", PACKAGES)
def test_import_rule(package):
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = _imports(path) & FORBIDDEN[package]
        if package == "models" and "torch" in _imports(path) and path.name not in TORCH_ALLOWED_IN_MODELS:
            bad.add("torch")
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {', '.join(sorted(bad))}")
    assert not offenders, "\n".join(offenders)


def test_nothing_outside_tests_imports_agent():
    for package in ("models", "twin", "ground"):
        for path in (ROOT / package).rglob("*.py"):
            assert "agent" not in _imports(path), path


@pytest.mark.parametrize("package", ["twin", "agent", "ground"])
def test_every_entry_point_has_real_help(package):
    result = subprocess.run([sys.executable, "-m", package, "--help"], cwd=ROOT, capture_output=True, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert result.returncode == 0, result.stderr
    assert "usage: python -m " + package in result.stdout
    assert len(result.stdout.splitlines()) > 5


def test_the_agent_loads_neither_torch_nor_pybullet():
    code = ("import sys, agent.__main__, models.bridge, models.scenario; "
            "bad = [m for m in ('torch', 'pybullet', 'twin', 'ground') if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
