"""``python -m ground schedule``: schedule a scenario's tasks, print the front and the choice.

    python -m ground schedule --scenario warehouse --algorithm mopfoa --plot front.png \
        --missions missions.json [--weights 1,0,1,0]

Without ``--weights`` the knee point is chosen.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from models import cli_args, logs
from models.scenario import load_scenario

from ground.scheduling.algorithms import ALGORITHMS, DEFAULT_BUDGET, DEFAULT_POPULATION
from ground.scheduling.decoder import OBJECTIVES, schedule_of
from ground.scheduling.energy import EnergyModel
from ground.scheduling.errors import SchedulingError
from ground.scheduling.instance import Instance
from ground.scheduling.missions import mission_items
from ground.scheduling.mopfoa import initial_population
from ground.scheduling.problem import Evaluator
from ground.scheduling.recharge import RechargePolicy
from ground.scheduling.selection import by_weights, knee


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m ground schedule", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="warehouse", help="shipped name, path or random:<seed>[:<robots>]")
    parser.add_argument("--robots", type=int, help="use only the scenario's first N robots")
    parser.add_argument("--algorithm", default="mopfoa", choices=sorted(ALGORITHMS),
                        help="MOPFOA or a baseline (default %(default)s)")
    parser.add_argument("--budget", type=int, default=DEFAULT_BUDGET, help="evaluations (default %(default)s)")
    parser.add_argument("--population", type=int, default=DEFAULT_POPULATION,
                        help="size of the initial population (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial population and the search (default %(default)s)")
    parser.add_argument("--weights", help="four weights for makespan,path,energy,idle (default: knee point)")
    parser.add_argument("--energy-model", type=Path, help="JSON from `python -m ground calibrate-energy`")
    parser.add_argument("--reserve-frac", type=float, default=RechargePolicy().reserve_frac,
                        help="reserve state of charge, 0..1 (default %(default)s)")
    parser.add_argument("--plot", type=Path, help="write the front as a PNG here")
    parser.add_argument("--missions", type=Path, help="write the chosen schedule's mission items as JSON here")
    logs.add_argument(parser)
    cli_args.old_spelling(parser, "--reserve", "--reserve-frac")
    args = parser.parse_args(argv)
    logs.setup(args.log_level)

    scenario = load_scenario(args.scenario)
    if args.robots:
        scenario = scenario.with_robots(args.robots)
    energy = EnergyModel.load(args.energy_model) if args.energy_model else EnergyModel.from_constants()
    policy = RechargePolicy(reserve_frac=args.reserve_frac)
    inst = Instance.from_scenario(scenario, energy)
    X0 = initial_population(inst.n_var, args.population, args.seed)
    result = ALGORITHMS[args.algorithm](Evaluator(inst, policy, budget=args.budget), X0, args.budget, args.seed)
    feasible = result.CV <= 1e-9
    F, X = (result.F[feasible], result.X[feasible]) if feasible.any() else (result.F, result.X)
    if args.weights:
        try:
            weights = [float(w) for w in args.weights.split(",")]
        except ValueError:
            raise SchedulingError(f"--weights: expected four numbers separated by commas, got {args.weights!r}") from None
        chosen = by_weights(F, weights)
    else:
        chosen = knee(F)
    print(f"{args.algorithm} on {scenario.name}: {inst.n_tasks} tasks, {inst.n_robots} robots, "
          f"{result.n_eval} evaluations in {result.time_s:.2f} s; front of {len(F)}"
          + ("" if feasible.any() else " (no feasible schedule: showing the least infeasible)"))
    print("  " + "  ".join(f"{name:>12}" for name in OBJECTIVES))
    for i, f in enumerate(F):
        mark = "  <- chosen" if i == chosen else ""
        print("  " + "  ".join(f"{v:12.1f}" for v in f) + mark)
    schedule = schedule_of(inst, X[chosen], policy)
    items = mission_items(inst, schedule)
    for plan in schedule.plans:
        robot = scenario.robots[plan.robot]
        tasks = [scenario.tasks[k].id for k in plan.jobs]
        print(f"robot {robot.id}: {len(tasks)} tasks {tasks}, {len(plan.charge_stops)} charging stops, "
              f"done at {plan.finish_s:.0f} s, lowest charge {plan.min_energy_j / inst.robot_capacity_j[plan.robot]:.1%}, "
              f"{len(items[robot.id])} mission items")
    if args.plot:
        from ground.scheduling.plotting import plot_front

        print(f"front plot written to {plot_front(F, chosen, args.plot, title=f'{args.algorithm} on {scenario.name}')}")
    if args.missions:
        args.missions.parent.mkdir(parents=True, exist_ok=True)
        doc = {str(rid): [asdict(item) | {"name": item.name} for item in its] for rid, its in items.items()}
        args.missions.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"mission items written to {args.missions}")
    return 0
