"""The observation specs and builders in models/observation.py."""

import numpy as np
import pytest

from models.observation import (
    EGOCENTRIC_V1, PAPER2_V1, EgocentricObserver, ObservationError, build_paper2, cost_to_go_m, egocentric_spec,
)
from models.scenario import load_scenario


def test_spec_hash_is_stable_and_tracks_the_layout():
    assert EGOCENTRIC_V1.hash == egocentric_spec(3, 8).hash
    assert EGOCENTRIC_V1.hash != egocentric_spec(4, 8).hash
    assert EGOCENTRIC_V1.hash != egocentric_spec(3, 4).hash
    assert EGOCENTRIC_V1.size == 4 * 49 + 2 + 1 + 9
    assert PAPER2_V1.size == 2
    assert EGOCENTRIC_V1.slice_of("cost_to_go") == slice(147, 196)
    with pytest.raises(ObservationError, match="no field"):
        EGOCENTRIC_V1.slice_of("nope")


@pytest.mark.parametrize("name", ["greenhouse", "warehouse", "random:5"])
def test_cost_to_go_equals_the_grid_distance_field(name):
    scenario = load_scenario(name)
    grid = scenario.grid
    goal_xy = scenario.chargers[0].pose.xy
    field = grid.distance_field(goal_xy)
    ours = cost_to_go_m(grid.occupied, np.array(grid.cell_of(*goal_xy)), grid.cell_m)
    assert np.array_equal(np.isfinite(field), np.isfinite(ours))
    finite = np.isfinite(field)
    np.testing.assert_allclose(ours[finite], field[finite], atol=1e-9)


def test_four_connected_cost_is_manhattan_on_an_empty_grid():
    cost = cost_to_go_m(np.zeros((5, 6), dtype=bool), np.array([0, 0]), 0.1, moves=4)
    rows, cols = np.mgrid[0:5, 0:6]
    np.testing.assert_allclose(cost, 0.1 * (rows + cols))


def test_egocentric_patch_on_a_crafted_map():
    occ = np.zeros((7, 7), dtype=bool)
    occ[3, 4] = True  # a wall cell just east of the robot
    observer = EgocentricObserver(EGOCENTRIC_V1, occ, 0.1, (3, 6))
    moving = np.zeros_like(occ)
    moving[4, 3] = True  # a person just north of the robot
    obs = observer.observe((3, 3), moving_now=moving)
    static = obs[EGOCENTRIC_V1.slice_of("static_occupancy")].reshape(7, 7)
    now = obs[EGOCENTRIC_V1.slice_of("moving_now")].reshape(7, 7)
    cost = obs[EGOCENTRIC_V1.slice_of("cost_to_go")].reshape(7, 7)
    assert static[3, 4] == 1 and static[3, 3] == 0  # patch row 3 = robot row, col 3 = robot col
    assert static[:, :].sum() == 1  # the map fills the patch exactly
    assert now[4, 3] == 1 and now.sum() == 1
    assert cost[3, 3] == 0 and cost[3, 4] == 2.0  # blocked cell reads "unreachable"
    assert cost[3, 2] > 0 > cost[4, 4]  # west is uphill, north-east is downhill
    np.testing.assert_allclose(obs[EGOCENTRIC_V1.slice_of("goal_direction")], [1.0, 0.0])
    assert obs[EGOCENTRIC_V1.slice_of("previous_move")][-1] == 1  # start = stay
    edge = observer.observe((0, 0))
    assert edge[EGOCENTRIC_V1.slice_of("static_occupancy")].reshape(7, 7)[:3, :].all()  # off-map south = blocked


def test_paper2_observation_scales_cells_to_unit_range():
    obs = build_paper2(PAPER2_V1, np.array([[0, 0], [9, 9], [3, 6]]))  # (row, col) in, (x, y) out
    np.testing.assert_allclose(obs, [[0, 0], [1, 1], [6 / 9, 3 / 9]], rtol=1e-6)
