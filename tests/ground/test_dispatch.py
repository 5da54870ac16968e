"""plan_fleet: the default scheduler, its plan, and how it compares with the paper's MOPFOA."""

from __future__ import annotations

from ground.scheduling.decoder import OBJECTIVES
from ground.station.dispatch import PAPER, plan_fleet
from models.scenario import load_scenario


def test_the_default_plan_reports_its_hypervolume_against_the_papers_mopfoa():
    scenario = load_scenario("warehouse")
    plan = plan_fleet(scenario, budget=440, seed=3)
    assert plan.algorithm == "mopfoa" and plan.evaluations == 440
    assert 0.0 <= plan.paper_hv <= plan.hv <= 1.0
    assert plan.hv > plan.paper_hv  # on the 9-task warehouse the route-based MOPFOA finds a better front
    text = "\n".join(plan.describe(scenario))
    assert f"hypervolume {plan.hv:.3f} against {plan.paper_hv:.3f} for the paper's MOPFOA ({PAPER})" in text
    planned = {tag for tags in plan.tags.values() for tag in tags if tag is not None}
    assert planned == {task.id for task in scenario.tasks}
    assert len(plan.front[plan.chosen]) == len(OBJECTIVES)


def test_the_papers_mopfoa_is_not_compared_with_itself_and_comparing_can_be_turned_off():
    scenario = load_scenario("warehouse")
    paper = plan_fleet(scenario, algorithm=PAPER, budget=120, seed=1)
    assert paper.hv is None and paper.paper_hv is None
    quiet = plan_fleet(scenario, budget=120, seed=1, compare=False)
    assert quiet.hv is None and "hypervolume" not in "\n".join(quiet.describe(scenario))
