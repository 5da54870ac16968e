"""The agent's torch-free path: the shipped PDQN through onnxruntime, and the import rule."""

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from models.cards import ModelCard, sha256_file
from models.learned_planner import LearnedPlanner
from models.observation import EGOCENTRIC_V1, PAPER2_V1
from models.onnx_policy import OnnxQPolicy, shipped_model
from models.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ["pdqn_general", "dqn_greenhouse", "fedavg_dqn_greenhouse"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_models_match_their_cards(name):
    path = shipped_model(name)
    card = ModelCard.read(path.with_suffix(".json"))
    assert card.sha256 == sha256_file(path)
    spec = EGOCENTRIC_V1 if name == "pdqn_general" else PAPER2_V1
    policy = OnnxQPolicy.load(path, expected_spec=spec)
    assert policy.verify_reference() <= 1e-5
    assert card.training["command"].startswith("python -m ground") and card.training["seed"] is not None


def test_shipped_planner_models_are_small():
    files = [shipped_model(n).with_suffix(s) for n in SHIPPED for s in (".onnx", ".json")]
    assert sum(p.stat().st_size for p in files) < 1_000_000


@pytest.mark.parametrize("scenario_name", ["greenhouse", "warehouse", "random:424242"])
def test_learned_planner_reaches_the_charger_on_maps_it_never_saw(scenario_name):
    scenario = load_scenario(scenario_name)
    grid = scenario.grid
    start, goal = scenario.robots[0].start.xy, scenario.chargers[0].pose.xy
    cells = LearnedPlanner().plan(grid, start, goal)
    assert cells[0] == grid.cell_of(*start) and cells[-1] == grid.cell_of(*goal)
    assert all(not grid.occupied[c] for c in cells)
    length = sum(math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(cells, cells[1:])) * grid.cell_m
    assert length <= 1.1 * grid.path_length_m(start, goal)


def test_learned_planner_waits_for_a_person_in_a_corridor():
    occ = np.ones((3, 10), dtype=bool)
    occ[1, :] = False

    class Grid:
        occupied = occ
        cell_m = 0.1

        @staticmethod
        def cell_of(x, y):
            return (int(y / 0.1), int(x / 0.1))

    session = LearnedPlanner().session(Grid, (0.95, 0.15))
    person = np.zeros_like(occ)
    person[1, 2] = True  # right in front of the robot at (1, 1)
    move, nxt = session.decide((1, 1), moving_now=person, moving_prev=person)
    assert nxt != (1, 2)  # it does not walk into the person


def test_models_runtime_never_imports_torch():
    for name in ("observation", "cards", "onnx_policy", "learned_planner"):
        tree = ast.parse((ROOT / "models" / f"{name}.py").read_text())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not imported & {"torch", "twin", "ground", "agent"}, (name, imported)
    code = ("import sys; from models.learned_planner import LearnedPlanner; LearnedPlanner(); "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={"PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
