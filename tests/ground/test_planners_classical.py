"""The classical planners share one interface, find valid paths, and refuse unreachable goals."""

import numpy as np
import pytest

from ground.planners import PLANNERS
from models.errors import NoPathError
from models.observation import cost_to_go_m
from models.scenario import load_scenario


def _valid(grid, cells, start, goal):
    assert cells[0] == start and cells[-1] == goal
    for a, b in zip(cells, cells[1:]):
        assert max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 and not grid.occupied[b]


@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_planner_finds_a_valid_path_on_the_greenhouse(name):
    scenario = load_scenario("greenhouse")
    grid = scenario.grid
    start, goal = grid.cell_of(0.06, 0.06), grid.cell_of(*scenario.chargers[0].pose.xy)
    result = PLANNERS[name](grid, start, goal, connectivity=4, rng=np.random.default_rng(0))
    _valid(grid, result.cells, start, goal)
    assert result.expanded >= 1 and result.length_m > 0


@pytest.mark.parametrize("name", ["BFS", "Dijkstra", "A*"])
def test_optimal_planners_match_the_distance_field(name):
    scenario = load_scenario("random:11")
    grid = scenario.grid
    start, goal = grid.cell_of(*scenario.robots[0].start.xy), grid.cell_of(*scenario.chargers[0].pose.xy)
    four = PLANNERS[name](grid, start, goal, connectivity=4)
    assert four.moves == round(cost_to_go_m(grid.occupied, np.array(goal), 1.0, moves=4)[start])
    if name != "BFS":  # BFS minimises moves, not metres, on an 8-connected grid
        eight = PLANNERS[name](grid, start, goal, connectivity=8)
        assert eight.length_m == pytest.approx(grid.distance_field(scenario.chargers[0].pose.xy)[start])


@pytest.mark.parametrize("name", list(PLANNERS))
def test_unreachable_goal_raises_no_path(name):
    class Grid:
        occupied = np.zeros((6, 6), dtype=bool)
        cell_m = 0.1

    Grid.occupied[:, 3] = True  # a wall splits the map
    with pytest.raises(NoPathError):
        kwargs = {"max_iterations": 300} if name in ("RRT", "RRT-Connect") else {}
        if name == "RRT*":
            kwargs = {"iterations": 300}
        PLANNERS[name](Grid, (0, 0), (5, 5), 4, np.random.default_rng(0), **kwargs)
