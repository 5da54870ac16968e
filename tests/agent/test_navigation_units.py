"""The navigator's shielded PDQN rollout and the evasion watch, on the shipped model and real maps."""

from __future__ import annotations

import math

import numpy as np

from agent.evasion import Evasion
from agent.navigator import Navigator
from models.learned_planner import LearnedPlanner
from models.scenario import load_scenario


def test_the_shield_keeps_the_policy_off_detected_cells_and_counts_its_overrides():
    scenario = load_scenario("warehouse")
    grid, planner = scenario.grid, LearnedPlanner()
    start, goal = (0.9, 0.3), (1.6, 1.0)  # round shelf-a's east end into the middle aisle
    free = np.zeros(grid.shape, dtype=bool)
    path, _ = Navigator(grid, planner)._plan_cells(start, goal, free)
    raw_fallbacks = 0
    for i in (6, 9, 12, 15):  # a person-sized block of detections on the way, at four places
        blocked = free.copy()
        r, c = path[i]
        blocked[r - 2:r + 3, c - 2:c + 3] = True
        shielded = Navigator(grid, planner)
        cells, used = shielded._plan_cells(start, goal, blocked)
        assert used == "pdqn" and cells[-1] == grid.cell_of(*goal) and shielded.stats.fallbacks == 0
        assert not any(blocked[cell] for cell in cells)
        assert len(set(cells)) == len(cells)  # never a cell twice
        assert 0 < shielded.stats.shielded < shielded.stats.moves  # overridden, and counted
        raw = Navigator(grid, planner, shield=False)
        cells_raw, used_raw = raw._plan_cells(start, goal, blocked)
        assert not any(blocked[cell] for cell in cells_raw) and raw.stats.shielded == 0
        raw_fallbacks += raw.stats.fallbacks
        assert (used_raw == "astar") == (raw.stats.fallbacks == 1)
    assert raw_fallbacks >= 2  # the unshielded greedy policy walks into detections


def test_no_way_past_the_detections_is_a_wait_not_a_fallback():
    scenario = load_scenario("warehouse")
    nav = Navigator(scenario.grid, LearnedPlanner())
    blocked = np.zeros(scenario.grid.shape, dtype=bool)
    _, c = scenario.grid.cell_of(1.6, 0.3)
    blocked[:, c - 1:c + 2] = True  # a wall of detections across the whole arena
    cells, planner = nav._plan_cells((1.0, 0.3), (2.2, 0.3), blocked)
    assert planner == "pdqn-static" and nav.stats.fallbacks == 0
    nav.start_leg((1.0, 0.3), (2.2, 0.3), blocked, 0.0)
    # following that plan toward the wall: the robot stops short of the detections
    assert nav.follow(1.5, 0.3, 0.0, 1.0, blocked) == (0.0, 0.0, False)


def test_a_robot_pushed_into_an_obstacles_margin_plans_from_the_nearest_free_cell():
    scenario = load_scenario("warehouse")
    grid = scenario.grid
    inside = (1.0, 0.74)  # 3 cm from shelf-a: in its inflated margin
    assert not grid.is_free_xy(*inside)
    nav = Navigator(grid, LearnedPlanner())
    cells, planner = nav._plan_cells(inside, (1.6, 1.0), np.zeros(grid.shape, dtype=bool))
    assert planner == "pdqn" and nav.stats.fallbacks == 0
    assert cells[0] == grid.cell_of(*inside) and grid.is_free(cells[1])
    first = nav._waypoints(cells, (1.6, 1.0))[0]
    assert first == grid.center_of(cells[1])  # out of the margin first


def _watch(evasion: Evasion, hits_at, seconds: float, x=1.6, y=1.0, yaw=0.0, speed=0.0, blocked=None):
    """Feed ``hits_at(t)`` (a list of world points) at 20 Hz; the first wheel command, or None."""
    blocked = np.zeros(load_scenario("warehouse").grid.shape, dtype=bool) if blocked is None else blocked
    ir = (math.inf,) * 8
    for k in range(int(seconds * 20)):
        t = k * 0.05
        wheels = evasion.step(t, x, y, yaw, hits_at(t), ir, speed, lambda: blocked, True)
        if wheels is not None:
            return t, wheels
    return None


def test_something_walking_at_a_still_robot_sends_it_aside_and_a_standing_one_does_not():
    grid = load_scenario("warehouse").grid  # (1.6, 1.0) is the middle aisle
    coming = Evasion(grid)
    # a person closing in from straight ahead at 5 cm/s: IR hits on its near side
    started = _watch(coming, lambda t: [(1.6 + 0.0355 + 0.065 - 0.05 * t, 1.0)] if t > 0.3 else [], 2.0)
    assert started is not None
    t, wheels = started
    assert t < 1.0 and coming.count == 1
    tx, ty = coming.target
    assert tx < 1.6 + 0.02  # not toward it
    assert abs(ty - 1.0) > 0.05 or tx < 1.5  # aside, or straight away from it

    standing = Evasion(grid)
    assert _watch(standing, lambda t: [(1.6 + 0.0355 + 0.03, 1.0)], 3.0) is None
    driving = Evasion(grid)  # the robot itself driving toward a wall closes the gap: not a threat
    assert _watch(driving, lambda t: [(1.6 + 0.0355 + 0.065 - 0.05 * t, 1.0)], 1.0, speed=0.05) is None


def test_evasion_never_picks_a_point_inside_an_obstacle():
    grid = load_scenario("warehouse").grid
    evasion = Evasion(grid)
    # the robot in the south corridor against shelf-a's south face, a person coming from the east
    x, y = 1.0, 0.52
    started = _watch(evasion, lambda t: [(x + 0.0355 + 0.065 - 0.05 * t, y)] if t > 0.3 else [], 2.0, x=x, y=y)
    assert started is not None
    tx, ty = evasion.target
    assert grid.is_free_xy(tx, ty)
    assert all(grid.is_free_xy(x + (tx - x) * k / 10, y + (ty - y) * k / 10) for k in range(11))
