"""The grid's move rule has one home (``models.grid_moves``), and the callers really use it."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from models import grid_moves as gm
from models.errors import NoPathError
from models.scenario import Obstacle, load_scenario, segment_blocker

ROOT = Path(__file__).resolve().parents[2]
ALL_MOVES = gm.COMPASS_8 + (gm.STAY,)


def _grid(rows: int, cols: int, blocked: list[tuple[int, int]]) -> np.ndarray:
    occ = np.zeros((rows, cols), dtype=bool)
    for cell in blocked:
        occ[cell] = True
    return occ


def _all_forms(occ: np.ndarray, cell: tuple[int, int], move: tuple[int, int]) -> list[bool]:
    """The rule's answer from each of its shapes: one cell, a batch on one grid, a batch of grids, whole grid."""
    return [
        gm.move_allowed(occ, cell, move),
        bool(gm.moves_allowed(occ, np.array([cell]), move)[0]),
        bool(gm.moves_allowed(occ[None], np.array([cell]), np.array([move]))[0]),
        bool(gm.allowed_mask(occ, move)[cell]),
    ]


def test_a_diagonal_never_cuts_a_blocked_corner():
    occ = _grid(3, 3, [(2, 1)])  # the cell north of the centre
    assert _all_forms(occ, (1, 1), gm.NE) == [False] * 4  # its north side is blocked
    assert _all_forms(occ, (1, 1), gm.NW) == [False] * 4
    occ = _grid(3, 3, [(1, 2)])  # the cell east of the centre
    assert _all_forms(occ, (1, 1), gm.NE) == [False] * 4
    assert _all_forms(occ, (1, 1), gm.SE) == [False] * 4


def test_a_diagonal_is_allowed_when_both_sides_are_free():
    occ = _grid(3, 3, [(0, 0), (2, 0)])  # blocked cells that touch neither side of NE or SE
    for move in (gm.NE, gm.SE):
        assert _all_forms(occ, (1, 1), move) == [True] * 4
    assert math.isclose(dict(gm.moves(occ, (1, 1)))[(2, 2)], math.sqrt(2.0))
    assert dict(gm.moves(occ, (1, 1)))[(1, 2)] == 1.0


def test_the_target_must_be_free_and_the_origin_is_not_checked():
    occ = _grid(3, 3, [(1, 1), (2, 2)])
    assert _all_forms(occ, (1, 1), gm.N) == [True] * 4  # out of a blocked cell: allowed
    assert _all_forms(occ, (1, 2), gm.N) == [False] * 4  # into one: refused
    assert _all_forms(occ, (1, 1), gm.STAY) == [False] * 4  # "stay" enters its own cell


@pytest.mark.parametrize("cell", [(0, 0), (0, 3), (2, 0), (2, 3)])
def test_moves_off_the_grid_are_refused(cell):
    occ = np.zeros((3, 4), dtype=bool)
    for move in gm.COMPASS_8:
        off = not (0 <= cell[0] + move[0] < 3 and 0 <= cell[1] + move[1] < 4)
        assert _all_forms(occ, cell, move) == [not off] * 4, move
    assert len(gm.moves(occ, cell)) == 3  # a corner cell has three neighbours


def test_the_four_shapes_of_the_rule_agree_on_random_grids():
    rng = np.random.default_rng(5)
    occ = rng.random((4, 9, 11)) < 0.3
    cells = np.argwhere(np.ones((9, 11), dtype=bool))
    for move in ALL_MOVES:
        masks = gm.allowed_mask(occ, move)  # [4, 9, 11]
        for k in range(len(occ)):
            batch = gm.moves_allowed(occ[k], cells, move)
            assert np.array_equal(batch, masks[k][cells[:, 0], cells[:, 1]])
            one = [gm.move_allowed(occ[k], (int(r), int(c)), move) for r, c in cells]
            assert np.array_equal(batch, one)
        picks = cells[rng.integers(len(cells), size=len(occ))]  # one cell on each grid of the batch
        per_grid = gm.moves_allowed(occ, picks, move)
        assert np.array_equal(per_grid, [masks[k][tuple(picks[k])] for k in range(len(occ))])


def test_every_move_order_is_a_permutation_of_the_same_moves():
    assert set(gm.SCAN_8) == set(gm.COMPASS_8) == set(gm.RASTER_8) == set(gm.AXES_THEN_DIAGONALS_8)
    assert set(gm.COMPASS_4) == set(gm.PAPER2_4) == {m for m in gm.COMPASS_8 if not (m[0] and m[1])}
    assert len(set(gm.SCAN_8)) == 8


def test_distance_field_cost_to_go_and_astar_agree():
    scenario = load_scenario("warehouse")
    grid = scenario.grid
    free = np.argwhere(~grid.occupied)
    rng = np.random.default_rng(1)
    for _ in range(5):
        start, goal = (tuple(int(v) for v in free[rng.integers(len(free))]) for _ in range(2))
        field = gm.distance_field(grid.occupied, goal, grid.cell_m)
        ctg = gm.cost_to_go_m(grid.occupied, np.array(goal), grid.cell_m)
        assert np.array_equal(np.isinf(field), np.isinf(ctg))
        finite = np.isfinite(field)
        np.testing.assert_allclose(field[finite], ctg[finite], rtol=1e-12, atol=1e-12)
        path = gm.astar(grid.occupied, start, goal)
        assert path[0] == start and path[-1] == goal
        length = sum(gm.step_cost_cells((b[0] - a[0], b[1] - a[1])) for a, b in zip(path, path[1:])) * grid.cell_m
        assert math.isclose(length, field[start], rel_tol=1e-9)
        assert all(gm.move_allowed(grid.occupied, a, (b[0] - a[0], b[1] - a[1])) for a, b in zip(path, path[1:]))


def test_astar_raises_rather_than_returning_a_partial_path():
    occ = _grid(3, 3, [(0, 1), (1, 1), (2, 1)])  # a wall down the middle
    with pytest.raises(NoPathError):
        gm.astar(occ, (0, 0), (0, 2))
    with pytest.raises(NoPathError):
        gm.astar(occ, (0, 0), (1, 1))  # a blocked goal


def test_the_person_path_check_keeps_both_variants():
    # a box whose nearest side is exactly 0.5 m from the walk: touching
    box = Obstacle("box", "box", 0.0, 0.0, 0.1, size_x_m=1.0, size_y_m=0.5)
    walk = ((-0.5, 0.75), (0.5, 0.75))
    assert segment_blocker((box,), *walk, 0.5) is None  # the validation lets a touching walk pass
    assert segment_blocker((box,), *walk, 0.5, end_sample=False, interpolation="linspace",
                           touching_blocks=True) is not None  # a random-walk person does not take it
    x, y, what = segment_blocker((box,), *walk, 0.6)
    assert what == "obstacle 'box'" and (x, y) == walk[0]


# ----------------------------------------------------------------------------- the callers


def _move_literals(source: str) -> list[int]:
    """Lines of list/tuple literals of four or more (d_row, d_col[, ...]) tuples of -1/0/1."""

    def small_int(node: ast.AST) -> bool:
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            node = node.operand
        return isinstance(node, ast.Constant) and type(node.value) is int and node.value in (0, 1)

    def is_move(node: ast.AST) -> bool:
        return isinstance(node, ast.Tuple) and len(node.elts) >= 2 and small_int(node.elts[0]) and small_int(node.elts[1])

    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.List, ast.Tuple)) and len(node.elts) >= 4 and all(is_move(e) for e in node.elts):
            lines.append(node.lineno)
    return lines


def test_no_module_but_grid_moves_writes_its_own_move_list():
    home = ROOT / "models" / "grid_moves.py"
    # the detector sees the copies this test replaced (as they were written)
    assert _move_literals("_MOVES = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),\n"
                          "          (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2)]")
    assert _move_literals("D = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)])")
    offenders = {}
    for package in ("models", "twin", "agent", "ground"):
        for path in (ROOT / package).rglob("*.py"):
            found = _move_literals(path.read_text()) if path != home else []
            if found:
                offenders[str(path.relative_to(ROOT))] = found
    assert not offenders, f"write these with models.grid_moves' move orders: {offenders}"


def _imports_from(path: Path) -> set[tuple[str, str]]:
    tree = ast.parse(path.read_text())
    return {(node.module or "", alias.name) for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
            for alias in node.names} | {(alias.name, "") for node in ast.walk(tree) if isinstance(node, ast.Import)
                                         for alias in node.names}


def test_the_callers_use_the_shared_homes():
    assert not (ROOT / "agent" / "astar.py").exists()  # the agent's own A* is gone
    navigator = _imports_from(ROOT / "agent" / "navigator.py")
    assert ("models.grid_moves", "astar") in navigator and ("models.learned_planner", "rollout") in navigator
    assert ("models.scenario", "segment_blocker") in _imports_from(ROOT / "twin" / "people.py")
    for module in ("models/grid.py", "models/observation.py", "models/learned_planner.py", "twin/gridenv.py",
                   "ground/planners/base.py", "ground/scheduling/instance.py"):
        names = {m for m, _ in _imports_from(ROOT / module)} | {n for m, n in _imports_from(ROOT / module) if m == "models"}
        assert "grid_moves" in names or "models.grid_moves" in names, module
    # no second Dijkstra or Bellman-Ford: the fields are computed in grid_moves only
    for module in ("models/grid.py", "models/observation.py", "ground/scheduling/instance.py"):
        assert "heapq" not in (ROOT / module).read_text(), module
